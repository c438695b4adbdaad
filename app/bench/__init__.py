"""``drogon-sim bench``: every benchmark of the project, one table.

* :mod:`app.bench.cli`: the ``bench`` command;
* :mod:`app.bench.registry`: the registered benchmarks (name -> rows of the table);
* :mod:`app.bench.table`: rows, goals and the Markdown table; :mod:`app.bench.sizes`:
  full and quick sizes;
* the measuring modules, each also a script (``python -m app.bench.lidar --help``, or
  its thin wrapper ``bench/bench_lidar.py``): :mod:`~app.bench.builds` (scenario
  builds), :mod:`~app.bench.record`, :mod:`~app.bench.generate`,
  :mod:`~app.bench.lidar`, :mod:`~app.bench.inference` (DROGON latency),
  :mod:`~app.bench.env`, :mod:`~app.bench.ethucy`.
"""
