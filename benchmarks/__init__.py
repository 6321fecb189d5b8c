"""Benchmarks of pdilc-gym: trial throughput, vector scaling, sigma_max speed (issue 5).

``python -m benchmarks.run --out DIR`` measures everything in one run and writes
``DIR/benchmark.json`` and ``DIR/PERFORMANCE.md``; :mod:`benchmarks.reference` is the
straightforward python-control implementation of one ILC trial that the speeds are compared with.
"""
