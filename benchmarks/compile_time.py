"""First-use time of the compiled (numba) kernels: a fresh process with an empty cache, then warm.

:func:`fig_compile` runs :data:`CHILD_CODE` with ``python -c`` in a fresh process, with
``NUMBA_CACHE_DIR`` pointing at a new, empty directory: it starts its clock, imports the package and
makes the first step of every path the envs use: the linear single env, the nonlinear single env
(encoder and saturation in the loop) and a vector env. It prints one JSON line: the import time and
the time of the first ``reset`` + ``step`` of each path. (Run directly, ``python -m
pdilc_gym.benchmarks.compile_time`` imports the package before any line of this module runs: its
``import_s`` then counts only what is left to import, about nothing.) The first process compiles every kernel and
writes the cache; a second process with the same directory loads it: the difference is the
compile time a fresh clone pays once.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time

__all__ = ["first_use", "fig_compile", "CHILD_CODE"]


#: The child's command line (``python -c``): its clock starts before the package is imported, which
#: ``python -m pdilc_gym.benchmarks.compile_time`` would do before any line of this module runs.
CHILD_CODE = ("import sys, time; t0 = time.perf_counter(); "
              "from pdilc_gym.benchmarks.compile_time import main; sys.exit(main(sys.argv[1:], t0))")


def first_use(duration_s: float = 1.0, t0: float | None = None) -> dict[str, float]:
    """Seconds of the imports (from ``t0``, a ``time.perf_counter()`` taken before the package was
    imported; default: now) and of the first reset + step of each env path, in this process."""
    t = time.perf_counter() if t0 is None else t0
    import gymnasium as gym
    import numpy as np

    import pdilc_gym  # noqa: F401
    from pdilc_gym.contours import make_contour
    from pdilc_gym.laws import paper_gains

    out = dict(import_s=time.perf_counter() - t)
    contour = make_contour("sector", duration_s=duration_s)
    from pdilc_gym.benchmarks.cases import NONLINEAR_KW  # noqa: E402  (after the timed imports on purpose)

    probe = gym.make("PDILCStage-v0", contour=contour)  # no step: compiles nothing
    base = np.asarray(probe.unwrapped.gains_to_action(paper_gains("sector", "pdilc")), dtype=np.float32)
    cases = (("linear_single_s", lambda: gym.make("PDILCStage-v0", contour=contour), None),
             ("nonlinear_single_s", lambda: gym.make("PDILCStage-v0", contour=contour, **NONLINEAR_KW), None),
             ("vector_s", lambda: gym.make_vec("PDILCStage-v0", num_envs=2, contour=contour), 2))
    for key, make, n in cases:
        t = time.perf_counter()
        env = make()
        env.reset(seed=0)
        env.step(base if n is None else np.tile(base, (n, 1)))
        out[key] = time.perf_counter() - t
        env.close()
    out["total_s"] = sum(v for k, v in out.items() if k != "total_s")
    return out


def fig_compile(spec: dict) -> dict:
    """First use with an empty numba cache (``cold``) and again with that cache (``warm``).

    ``spec["compile_cold"]`` False (quick runs) measures only the warm case, with the default
    cache, so that the test suite does not pay the compilation.
    """
    from pdilc_gym.benchmarks.timing import run_python_code

    args = ["--duration-s", str(spec["duration_s"])]
    out: dict = {}
    if spec.get("compile_cold", True):
        with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
            out["cold"] = run_python_code(CHILD_CODE, args, {"NUMBA_CACHE_DIR": cache})
            out["warm"] = run_python_code(CHILD_CODE, args, {"NUMBA_CACHE_DIR": cache})
    else:
        out["warm"] = run_python_code(CHILD_CODE, args)
    rows = []
    for case in ("cold", "warm"):
        if case in out:
            s = out[case]["total_s"]
            what = "empty numba cache" if case == "cold" else "warm numba cache"
            rows.append(dict(key=f"compile_{case}", figure=f"first use in a fresh process, {what}",
                             size="import + first step of linear, nonlinear and vector env", unit="s",
                             stats=dict(median=s, min=s, max=s, n=1), parts=out[case]))
    return dict(rows=rows, compile=out)


def main(argv: list[str] | None = None, t0: float | None = None) -> int:
    from pdilc_gym._argparse import ArgumentParser, finite_float_arg

    parser = ArgumentParser(prog="python -m pdilc_gym.benchmarks.compile_time", description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration-s", type=finite_float_arg, default=1.0, help="contour duration [s] (default 1)")
    args = parser.parse_args(argv)
    if not args.duration_s > 0:
        parser.error(f"--duration-s must be positive, got {args.duration_s}")
    print(json.dumps(first_use(args.duration_s, t0)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
