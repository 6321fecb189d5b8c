"""Command line: one ILC run, or the lifted sigma_max, as JSON.

``python -m pdilc_gym run --contour sector --law pdilc --gains paper --trials 20 --json``
prints one JSON object with ``contour_rms_um`` (one value per trial, trial 0 the PID-only pass,
first), ``axis_rms_um``, ``max_contour_error_um``, ``reduction_pct``, ``trials_to`` (90/95/99 %),
``sigma_max`` (``x``, ``y``, ``block``, ``stacked``, ``coupled``, ``spectral_radius``) and the
settings. ``python -m pdilc_gym sigma ...`` prints ``sigma_max`` alone (same options).

``--gains`` is ``paper`` (Table 1's gains for the contour and law; for ``tdilc`` the PDILC row's
P, I, D on both axes) or ``kp_x=..,ki_x=..,...`` naming every gain of the law.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from pdilc_gym.contours import CONTOURS, make_contour
from pdilc_gym.ilc import resolve_gains, run_ilc
from pdilc_gym.laws import LAWS, gain_names
from pdilc_gym.lifted import LiftedModel
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, Q_FILTER_KINDS, QFilter
from pdilc_gym.stage import Stage, StageConfig

__all__ = ["main", "parse_gains"]


def parse_gains(text: str, law: str) -> str | dict[str, float]:
    """``"paper"`` or ``"kp_x=0.2,ki_x=0.1,..."`` to a gain dict (every gain of ``law`` named).

    >>> parse_gains("paper", "pdilc")
    'paper'
    >>> parse_gains("kp_x=1,ki_x=0,kd_x=0,kp_y=1,ki_y=0,kd_y=0", "tdilc")["kp_x"]
    1.0
    """
    if text == "paper":
        return text
    gains: dict[str, float] = {}
    for item in text.split(","):
        if "=" not in item:
            raise ValueError(f"--gains item {item!r} is not name=value; valid names for {law}: {', '.join(gain_names(law))}")
        name, value = item.split("=", 1)
        try:
            gains[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--gains value for {name.strip()!r} is not a number: {value!r}") from None
    resolve_gains(gains, "", law)
    return gains


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m pdilc_gym", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, help_text in (("run", "run one ILC run and print its learning curve"), ("sigma", "print sigma_max(M) of the lifted analysis")):
        s = sub.add_parser(name, help=help_text)
        s.add_argument("--contour", default="sector", help=f"contour name ({', '.join(CONTOURS)}) or a CSV file of x,y [mm]")
        s.add_argument("--law", default="pdilc", choices=LAWS)
        s.add_argument("--gains", default="paper", help="'paper' or kp_x=..,ki_x=..,kd_x=..,kp_y=..,ki_y=..,kd_y=..[,kp_c=..,kd_c=..]")
        s.add_argument("--trials", type=int, default=20, help="learning trials after trial 0 (run only)")
        s.add_argument("--q-filter", default="butter", choices=Q_FILTER_KINDS)
        s.add_argument("--q-cutoff-hz", type=float, default=DEFAULT_Q_CUTOFF_HZ)
        s.add_argument("--q-order", type=int, default=3)
        s.add_argument("--lead", type=int, default=1, help="lead lambda [samples]")
        s.add_argument("--encoder-resolution-um", type=float, default=0.0)
        s.add_argument("--noise-std-um", type=float, default=0.0)
        s.add_argument("--saturation-v", type=float, default=None)
        s.add_argument("--plant-perturbation", type=float, default=0.0)
        s.add_argument("--seed", type=int, default=0)
        s.add_argument("--no-sigma", action="store_true", help="skip the lifted analysis (run only)")
        s.add_argument("--json", action="store_true", help="print JSON (the default output is JSON too; kept for scripts)")
    return p


def _contour(text: str, ts_s: float):
    if text.endswith(".csv"):
        from pdilc_gym.contours import from_csv

        return from_csv(text, ts_s=ts_s)
    return make_contour(text, ts_s=ts_s)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        cfg = StageConfig(encoder_resolution_um=args.encoder_resolution_um, noise_std_um=args.noise_std_um,
                          saturation_v=args.saturation_v, plant_perturbation=args.plant_perturbation)
        stage = Stage(cfg)
        contour = _contour(args.contour, stage.ts_s)
        qf = QFilter(args.q_filter, args.q_cutoff_hz, args.q_order)
        gains = resolve_gains(parse_gains(args.gains, args.law), contour.name, args.law)
    except (ValueError, TypeError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out: dict = dict(contour=contour.name, law=args.law, gains=gains, q_filter=qf.label(), lead=args.lead,
                     ts_s=stage.ts_s, n_samples=contour.n_samples)
    if args.command == "run":
        curve = run_ilc(contour, args.law, gains, args.trials, qf, args.lead, stage=stage, seed=args.seed)
        out.update(
            contour_rms_um=curve.contour_rms_um.tolist(),
            axis_rms_um=curve.axis_rms_um.tolist(),
            max_contour_error_um=curve.max_contour_error_um.tolist(),
            reduction_pct=curve.reduction_pct(),
            trials_to={str(p): curve.trials_to_reduction(p) for p in (90, 95, 99)},
            diverged=curve.diverged,
        )
    if args.command == "sigma" or not args.no_sigma:
        sm = LiftedModel(stage, contour, args.law, gains, qf, args.lead).sigma_max()
        out["sigma_max"] = {k: (v if np.isfinite(v) else None) for k, v in sm.as_dict().items()
                            if k in ("x", "y", "block", "stacked", "coupled", "spectral_radius")}
    if args.command == "sigma":
        out = {"sigma_max": out["sigma_max"], **{k: out[k] for k in ("contour", "law", "gains", "q_filter", "lead")}}
    json.dump(out, sys.stdout, allow_nan=False, default=_json_default)
    sys.stdout.write("\n")
    return 0


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
