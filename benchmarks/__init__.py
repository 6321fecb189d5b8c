"""Benchmarks of pdilc-gym: trial throughput, vector scaling, sigma_max speed, where the time of an
env step goes, and the targets of issues 5 and 13.

``python -m pdilc_gym.benchmarks.run --out DIR`` measures everything in one run and writes
``DIR/benchmark.json`` and ``DIR/PERFORMANCE.md``. The modules, from the bottom up:

* :mod:`pdilc_gym.benchmarks.reference`: the straightforward python-control implementation of one ILC trial
  that the speeds are compared with;
* :mod:`pdilc_gym.benchmarks.timing`: repeats, medians, clocks, memory, load, the machine, subprocesses;
* :mod:`pdilc_gym.benchmarks.phases`: the per-layer breakdown of a step (compiled kernels against the rest);
* :mod:`pdilc_gym.benchmarks.cases`, :mod:`pdilc_gym.benchmarks.ppo`, :mod:`pdilc_gym.benchmarks.compile_time`: the measured
  figures;
* :mod:`pdilc_gym.benchmarks.targets`: ratios and the targets, the one place where numbers are computed;
* :mod:`pdilc_gym.benchmarks.report`: PERFORMANCE.md rendered from them; :mod:`pdilc_gym.benchmarks.run`: the command.
"""
