"""Build N sampled scenario specs: what built, what was rejected, and how fast.

The code is :mod:`app.bench.builds` (``python -m app.bench.builds`` is the same;
``--help`` lists the options). ``drogon-sim bench`` runs it as one row of its table.
"""

from __future__ import annotations

from app.bench.builds import main

if __name__ == "__main__":
    main()
