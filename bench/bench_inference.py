"""Per-scene DROGON inference latency on CPU: Stage 1 shared by all agents vs a per-agent loop.

The code is :mod:`app.bench.inference` (``python -m app.bench.inference`` is the same;
``--help`` lists the options). ``drogon-sim bench`` runs it as one row of its table.
"""

from __future__ import annotations

from app.bench.inference import main

if __name__ == "__main__":
    main()
