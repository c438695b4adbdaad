"""ETH/UCY Const-Vel table and reader timings.

The code is :mod:`app.bench.ethucy` (``python -m app.bench.ethucy`` is the same;
``--help`` lists the options). ``drogon-sim bench`` runs it as one row of its table.
"""

from __future__ import annotations

from app.bench.ethucy import main

if __name__ == "__main__":
    main()
