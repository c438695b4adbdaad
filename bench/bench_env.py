"""Closed-loop throughput: simulated seconds per wall second, against highway-env.

The code is :mod:`app.bench.env` (``python -m app.bench.env`` is the same;
``--help`` lists the options). ``drogon-sim bench`` runs it as one row of its table.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one BLAS/OpenMP thread, set before numpy loads

from app.bench.env import main  # noqa: E402

if __name__ == "__main__":
    main()
