"""Recording throughput (no LiDAR) and a HID-scale generation run.

The code is :mod:`app.bench.record` (``python -m app.bench.record`` is the same;
``--help`` lists the options). ``drogon-sim bench`` runs it as one row of its table.
"""

from __future__ import annotations

from app.bench.record import main

if __name__ == "__main__":
    main()
