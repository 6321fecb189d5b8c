"""Command line: one ILC run, or the lifted sigma_max, as JSON; or the list of contours.

``python -m pdilc_gym run --contour sector --law pdilc --gains paper --trials 20 --json``
prints one JSON object with ``contour_rms_um`` (one value per trial, trial 0 the PID-only pass,
first), ``axis_rms_um``, ``max_contour_error_um``, ``reduction_pct``, ``trials_to`` (90/95/99 %),
``sigma_max`` (``x``, ``y``, ``block``, ``stacked``, ``coupled``, ``spectral_radius``) and the
settings. ``python -m pdilc_gym sigma ...`` prints ``sigma_max`` alone (the same options but the run's own:
``--trials``, ``--divergence-factor``, ``--no-sigma``). The lifted analysis takes trials of at most
:data:`MAX_SIGMA_SAMPLES` samples here (its time and memory grow as N squared); ``run --no-sigma`` runs
longer trajectories, and :class:`pdilc_gym.lifted.LiftedModel` analyses them in Python.

``python -m pdilc_gym contours`` prints which contours each learning law accepts (the built-in
contours and the procedural families; ``--json`` for a list of objects). ``--contour`` takes a
built-in name, a fixed procedural contour (``test/smooth/007``), ``random`` or ``random:<family>``
(one procedural train contour drawn from ``--seed``) or a CSV file.

``run`` applies the project's divergence rule (:mod:`pdilc_gym.divergence`, as the envs, the
tuner and the scorer do): the run stops at the first trial whose contour RMS exceeds
``--divergence-factor`` (default 10) times trial 0's, or whose feedforward blows up, and prints
``"diverged": true``; ``--divergence-factor none`` stops only at a numerical blow-up.

``--gains`` is ``paper`` (Table 1's gains for the contour and law; for ``tdilc`` the PDILC row's
P, I, D on both axes; on a contour without a Table 1 row, the sector's, with a note on stderr) or
``kp_x=..,ki_x=..,...`` naming every gain of the law.

Every argument is checked before any trial runs: a bad one prints a single ``error: ...`` line on
stderr (naming the problem and the valid values) and exits with status 2; so does an error the run
itself raises (no traceback).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from pdilc_gym._argparse import ArgumentParser, finite_float_arg, int_arg
from pdilc_gym._checks import float_from_text
from pdilc_gym.contours import CONTOURS, PROCEDURAL_FAMILIES, contour_info, contour_table, make_contour
from pdilc_gym.contours.catalog import FAMILIES, random_family
from pdilc_gym.contours.files import from_csv_command_line
from pdilc_gym.divergence import DIVERGENCE_FACTOR, is_diverged
from pdilc_gym.ilc import PAPER_CONTOURS, ILCBatch, resolve_gains, run_ilc
from pdilc_gym.laws import DEFAULT_LEAD_SAMPLES, LAWS, LearningLaw, gain_names, law_class
from pdilc_gym.lifted import LiftedModel
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, DEFAULT_Q_ORDER, Q_FILTER_KINDS, Q_ORDERS, QFilter
from pdilc_gym.stage import Stage, StageConfig

__all__ = ["main", "parse_gains", "MAX_TRIALS"]

#: Largest ``--trials`` accepted, here and by the scorer (``pdilc_gym.baselines.score.checks``; a run of that many trials
#: takes minutes).
MAX_TRIALS = 100_000
#: Longest trial (samples) whose lifted sigma_max the command line computes: its time and memory grow as N squared
#: (measured here: 2.8 s and 0.7 GB at 2800 samples, 15 s and 2.2 GB at 5600, 160 s and 6.5 GB at 11200).
MAX_SIGMA_SAMPLES = 6000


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
        if name.strip() in gains:
            raise ValueError(f"--gains names {name.strip()!r} twice; give each gain once")
        try:
            gains[name.strip()] = float_from_text(value)
        except ValueError:
            raise ValueError(f"--gains value for {name.strip()!r} is not a number: {value!r}") from None
        if not math.isfinite(gains[name.strip()]):
            raise ValueError(f"--gains value for {name.strip()!r} must be finite, got {value!r}")
    resolve_gains(gains, "", law)
    return gains


def _int_at_least_zero(text: str) -> int:
    try:
        value = int_arg(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _divergence_factor(text: str) -> float | None:
    """``--divergence-factor``: a factor > 1 (:func:`pdilc_gym.divergence.is_diverged` checks it) or ``none``."""
    if text.strip().lower() == "none":
        return None
    try:
        value = float_from_text(text)
        is_diverged(1.0, 1.0, factor=value)  # the rule's own check of the factor
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number > 1 or 'none', got {text!r}") from None
    return value


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog="python -m pdilc_gym", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("contours", help="list the contours and which learning laws accept each")
    c.add_argument("--json", action="store_true", help="print a JSON list of objects instead of a table")
    for name, help_text in (("run", "run one ILC run and print its learning curve"),
                            ("sigma", "print sigma_max(M) of the lifted analysis")):
        s = sub.add_parser(name, help=help_text)
        s.add_argument("--contour", default="sector",
                       help=f"contour name ({', '.join(CONTOURS)}), a fixed procedural contour (test/smooth/007), "
                            f"random or random:<family> (any, {', '.join(PROCEDURAL_FAMILIES)}; drawn from --seed), or "
                            "a CSV file of x,y [mm] (waypoints, or a timed trajectory with a t_s column); "
                            "'python -m pdilc_gym contours' lists them")
        s.add_argument("--law", default="pdilc", choices=LAWS,
                       help="learning law: pdilc (position domain; needs y to be a function of x), ccilc, tdilc")
        s.add_argument("--gains", default="paper",
                       help="'paper' or kp_x=..,ki_x=..,kd_x=..,kp_y=..,ki_y=..,kd_y=..[,kp_c=..,kd_c=..]")
        if name == "run":
            s.add_argument("--trials", type=_int_at_least_zero, default=20,
                           help=f"learning trials after trial 0, 0 to {MAX_TRIALS}")
        s.add_argument("--q-filter", default="butter", choices=Q_FILTER_KINDS, help="Q-filter of the learning update")
        s.add_argument("--q-cutoff-hz", type=finite_float_arg, default=None,
                       help=f"Butterworth cutoff [Hz], above 0 and below the Nyquist rate (100 Hz at Ts = 5 ms); "
                            f"default {DEFAULT_Q_CUTOFF_HZ:g}")
        s.add_argument("--q-order", type=int_arg, default=None,
                       help=f"Butterworth order, {Q_ORDERS[0]} to {Q_ORDERS[-1]}; default {DEFAULT_Q_ORDER}")
        s.add_argument("--lead", type=_int_at_least_zero, default=DEFAULT_LEAD_SAMPLES,
                       help="lead of the learning update [samples], from 0 to N - 1 and at most the core's limit; "
                            f"default {DEFAULT_LEAD_SAMPLES}")
        linear = name == "sigma"  # it analyses the linear, noise-free loop: refused there (with why), not offered
        s.add_argument("--encoder-resolution-um", type=finite_float_arg, default=0.0,
                       help=argparse.SUPPRESS if linear else "encoder step [um]; 0 is ideal")
        s.add_argument("--noise-std-um", type=finite_float_arg, default=0.0,
                       help=argparse.SUPPRESS if linear else "measurement noise std [um]; 0 is none")
        s.add_argument("--saturation-v", type=finite_float_arg, default=None,
                       help=argparse.SUPPRESS if linear else "actuator limit [V]; default none")
        s.add_argument("--plant-perturbation", type=finite_float_arg, default=0.0,
                       help="relative plant spread in [0, 1); 0 is the nominal plant")
        s.add_argument("--seed", type=_int_at_least_zero, default=0, help="seed of the noise and plant draw (>= 0)")
        if name == "run":
            s.add_argument("--divergence-factor", type=_divergence_factor, default=DIVERGENCE_FACTOR, metavar="FACTOR",
                           help=f"the run stops as diverged at the first trial whose contour RMS exceeds FACTOR x "
                                f"trial 0's (default {DIVERGENCE_FACTOR:g}, the envs', tuner's and scorer's rule, "
                                "pdilc_gym.divergence) or whose feedforward blows up; 'none': only a numerical "
                                "blow-up stops it")
            s.add_argument("--no-sigma", action="store_true", help="skip the lifted analysis")
        s.add_argument("--json", action="store_true", help="print JSON (the default output is JSON too; kept for scripts)")
    return p


def _contour(text: str, ts_s: float, seed: int = 0):
    if os.path.isdir(text):
        raise ValueError(f"--contour {text!r} is a directory; give a contour name ({', '.join(CONTOURS)}) or a CSV file")
    if text.lower().endswith(".csv") or os.path.isfile(text):
        try:
            return from_csv_command_line(text, ts_s=ts_s)
        except UnicodeDecodeError as exc:
            raise ValueError(f"{text}: not a UTF-8 text file of x,y values ({exc.reason} at byte {exc.start}); "
                             "save it as UTF-8 CSV") from None
    if random_family(text) is not None:  # one procedural train contour drawn from --seed
        return make_contour(text, ts_s=ts_s, seed=seed)
    return make_contour(text, ts_s=ts_s)


def _usable_by(law: str, contour) -> None:
    """Refuse a contour that ``law`` cannot learn on, naming the built-in contours it accepts."""
    if not law_class(law).uses_position_domain:
        return
    try:
        contour.y_ref_of_x_mm(contour.x_mm)
    except ValueError:
        ok = []
        for name in CONTOURS:
            c = make_contour(name, ts_s=contour.ts_s)
            try:
                c.y_ref_of_x_mm(c.x_mm)
                ok.append(name)
            except ValueError:
                continue
        fams = ", ".join(f"random:{n}" for n, f in FAMILIES.items() if f.function_of_x)
        others = " and ".join(n for n in LAWS if not law_class(n).uses_position_domain)
        raise ValueError(
            f"law {law} cannot use contour {contour.name!r}: y is not a function of x on every segment; {law} "
            f"accepts contours whose y is a function of x (built in: {', '.join(ok)}); {others} accept every "
            f"contour; {law} also accepts every contour of the procedural families {fams}; "
            "'python -m pdilc_gym contours' lists them"
        ) from None


def _validate(args: argparse.Namespace):
    """Everything the run needs, checked before any trial: (stage, contour, q filter, gains)."""
    if args.command == "run" and args.trials > MAX_TRIALS:
        raise ValueError(f"--trials must be from 0 to {MAX_TRIALS}, got {args.trials}")
    cfg = StageConfig(encoder_resolution_um=args.encoder_resolution_um, noise_std_um=args.noise_std_um,
                      saturation_v=args.saturation_v, plant_perturbation=args.plant_perturbation)
    stage = Stage(cfg)
    contour = _contour(args.contour, stage.ts_s, args.seed)
    _usable_by(args.law, contour)
    if (args.command == "sigma" or not args.no_sigma) and contour.n_samples > MAX_SIGMA_SAMPLES:
        raise ValueError(f"contour {contour.name!r} has {contour.n_samples} samples; the lifted analysis takes at most "
                         f"{MAX_SIGMA_SAMPLES} on the command line (its time and memory grow as N squared: 160 s and "
                         "6.5 GB at 11200 samples); " + ("--no-sigma runs the trials without it" if args.command == "run"
                                                          else "pdilc_gym.lifted.LiftedModel analyses it in Python"))
    if args.lead > contour.n_samples - 1:
        raise ValueError(f"--lead must be from 0 to N - 1 = {contour.n_samples - 1} samples for contour "
                         f"{contour.name!r}, got {args.lead}")
    given = [f for f, v in (("--q-cutoff-hz", args.q_cutoff_hz), ("--q-order", args.q_order)) if v is not None]
    if given and args.q_filter != "butter":  # they were dropped without a word
        raise ValueError(f"{' and '.join(given)} {'set' if len(given) > 1 else 'sets'} the Butterworth Q; "
                         f"--q-filter {args.q_filter} has no cutoff or order")
    qf = QFilter(args.q_filter, **{k: v for k, v in (("cutoff_hz", args.q_cutoff_hz), ("order", args.q_order))
                                   if v is not None})  # QFilter's defaults otherwise
    qf.validate(stage.ts_s, n_samples=contour.n_samples)
    gains = resolve_gains(parse_gains(args.gains, args.law), contour.name, args.law)
    if args.gains == "paper" and contour.name not in PAPER_CONTOURS:
        print(f"note: Table 1 has no row for {contour.name!r}; --gains paper uses the sector's "
              f"({', '.join(f'{k}={v:g}' for k, v in gains.items())})", file=sys.stderr)
    if args.command == "sigma":
        dropped = [f for f, v, off in (("--encoder-resolution-um", args.encoder_resolution_um, 0.0),
                                       ("--noise-std-um", args.noise_std_um, 0.0), ("--saturation-v", args.saturation_v, None))
                   if v != off]
        if dropped:  # they were accepted and left out of the analysis without a word
            raise ValueError(f"sigma analyses the linear, noise-free loop: {', '.join(dropped)} would not change it (the "
                             "nonlinear stage is run's); --plant-perturbation and --seed choose the plant it analyses")
    ILCBatch(stage, LearningLaw(args.law), contour, 1, qf, args.lead)  # the core's own checks (e.g. lead)
    return stage, contour, qf, gains


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 done, 2 bad argument)."""
    args = _parser().parse_args(argv)
    if args.command == "contours":
        if args.json:
            json.dump([r.as_dict() for r in contour_info()], sys.stdout, allow_nan=False)
            sys.stdout.write("\n")
        else:
            print(contour_table())
        return 0
    try:
        stage, contour, qf, gains = _validate(args)
        out = _work(args, stage, contour, qf, gains)
    except (ValueError, TypeError, OSError, UnicodeDecodeError, FloatingPointError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    json.dump(out, sys.stdout, allow_nan=False, default=_json_default)
    sys.stdout.write("\n")
    return 0


def _work(args: argparse.Namespace, stage, contour, qf, gains) -> dict:
    """The run and/or the lifted analysis of checked arguments, as the output dict."""
    out: dict = dict(contour=contour.name, law=args.law, gains=gains, q_filter=qf.label(), lead=args.lead,
                     ts_s=stage.ts_s, n_samples=contour.n_samples)
    if args.command == "sigma" or not args.no_sigma:  # first: gains it cannot analyse are refused before the run
        # the plant the run draws (run_ilc: the first draw of default_rng(seed)), or the nominal one
        perturbed = stage.config.plant_perturbation > 0
        plant = stage.draw_plant(np.random.default_rng(args.seed)) if perturbed else None
        try:
            sm = LiftedModel(stage, contour, args.law, gains, qf, args.lead, plant=plant).sigma_max()
        except ValueError as exc:
            raise ValueError(f"{exc}{' (--no-sigma runs the trials without it)' if args.command == 'run' else ''}") from None
        out["sigma_max"] = {k: (v if v is not None and np.isfinite(v) else None) for k, v in sm.as_dict().items()
                            if k in ("x", "y", "block", "stacked", "coupled", "spectral_radius")}
        out["sigma_plant"] = f"the plant drawn with seed {args.seed}" if perturbed else "the nominal plant"
        if sm.spectral_radius is None:  # (a null without a word before)
            out["sigma_max"]["spectral_radius_note"] = ("not computed: ARPACK did not converge on the coupled M "
                                                        "(its eigenvalues cluster)")
    if args.command == "run":
        curve = run_ilc(contour, args.law, gains, args.trials, qf, args.lead, stage=stage, seed=args.seed,
                        divergence_factor=args.divergence_factor)
        out.update(
            divergence_factor=args.divergence_factor,
            contour_rms_um=curve.contour_rms_um.tolist(),
            axis_rms_um=curve.axis_rms_um.tolist(),
            max_contour_error_um=curve.max_contour_error_um.tolist(),
            reduction_pct=curve.reduction_pct(),
            trials_to={str(p): curve.trials_to_reduction(p) for p in (90, 95, 99)},
            diverged=curve.diverged,
        )
    if args.command == "sigma":
        out = {"sigma_max": out["sigma_max"],
               **{k: out[k] for k in ("sigma_plant", "contour", "law", "gains", "q_filter", "lead")}}
    return out


def _json_default(obj):
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
