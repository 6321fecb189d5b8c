"""Benchmarks of pdilc-gym: trial throughput, vector scaling, sigma_max speed, where the time of an
env step goes, and the targets of issues 5 and 13.

``python -m benchmarks.run --out DIR`` measures everything in one run and writes
``DIR/benchmark.json`` and ``DIR/PERFORMANCE.md``. The modules, from the bottom up:

* :mod:`benchmarks.reference`: the straightforward python-control implementation of one ILC trial
  that the speeds are compared with;
* :mod:`benchmarks.timing`: repeats, medians, clocks, memory, load, the machine, subprocesses;
* :mod:`benchmarks.phases`: the per-layer breakdown of a step (compiled kernels against the rest);
* :mod:`benchmarks.cases`, :mod:`benchmarks.ppo`, :mod:`benchmarks.compile_time`: the measured
  figures;
* :mod:`benchmarks.targets`: ratios and the targets, the one place where numbers are computed;
* :mod:`benchmarks.report`: PERFORMANCE.md rendered from them; :mod:`benchmarks.run`: the command.
"""
