"""The application layer: the ``drogon-sim`` command line (:mod:`app.cli`), the demo
(:mod:`app.demo`) and the benchmarks (:mod:`app.bench`).

It sits on top of ``scenarios``, ``sim``, ``drogon`` and ``envs`` and nothing below
imports it.
"""
