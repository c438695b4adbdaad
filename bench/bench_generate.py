"""Generation speed with LiDAR BEV samples, extrapolated to a HID-scale training set.

The code is :mod:`app.bench.generate` (``python -m app.bench.generate`` is the same;
``--help`` lists the options). ``drogon-sim bench`` runs it as one row of its table.
"""

from __future__ import annotations

import sys

from app.bench.generate import main

if __name__ == "__main__":
    sys.exit(main())
