"""Report text for section 7 (what differs from the paper and why, the Q-cutoff sweep) and the
closing line. Text only, from :class:`Results`."""

from __future__ import annotations

import math

import numpy as np

from pdilc_gym.baselines.reproduce._common import DEFAULT_Q, LABEL, LEAD, PAPER_BANDWIDTH_HZ, q_name, rms_at, s4, table, um
from pdilc_gym.qfilters import DEFAULT_Q_CUTOFF_HZ, QFilter

__all__ = ["section_differences", "section_sweep", "section_trailer"]


def _difference_items(res) -> list[str]:
    ts = res.stage.ts_s
    poles = res.eq17_poles
    bws = [p["bandwidth_hz"] for p in res.plants]
    return [
        "- **Plants' units.** Eq. 16 gives no units; we read input volts, output mm (PAPER-NOTES). The -3 dB "
        f"bandwidths of eq. 16 as printed are {bws[0]:.3f} Hz (x) and {bws[1]:.3f} Hz (y), beside the paper's "
        f"{PAPER_BANDWIDTH_HZ[0]:.3f} / {PAPER_BANDWIDTH_HZ[1]:.3f} Hz (sec. 4.1; "
        f"{round(100 * (bws[0] / PAPER_BANDWIDTH_HZ[0] - 1)):+d} % and "
        f"{round(100 * (bws[1] / PAPER_BANDWIDTH_HZ[1] - 1)):+d} %): "
        "the coefficients are used as printed (the paper's x value may be read off its Bode plot or use another "
        "definition). The RHP zeros make the first Markov parameter negative (section 2).",
        "- **Q-filter.** Eq. 17 as printed has no constant term in its numerator, so Q(0) = 0: a high-pass filter, "
        f"which stops learning of the slow content that dominates the error. Its poles are at |s| = "
        f"{', '.join(f'{abs(p):.0f}' for p in poles)} rad/s ({min(abs(poles)) / (2 * np.pi):.0f}-"
        f"{max(abs(poles)) / (2 * np.pi):.0f} Hz), above the "
        f"{0.5 / ts:g} Hz Nyquist rate of Ts = {ts:g} s, and its high-frequency gain is 0.7294. Adding the constant "
        "2.543e8 gives unity DC gain (\"eq. 17 + unity DC\"); what they do with the paper's gains is in the table below. "
        f"We use a zero-phase Butterworth (order 3, {DEFAULT_Q_CUTOFF_HZ:g} Hz, forward-backward with Gustafsson's "
        "edges, the usual ILC practice); σ̄ of that operator itself is "
        f"{s4(res.sigma_q.get(DEFAULT_Q, (float('nan'), ''))[0])} because of the edge correction (section 2): "
        "even Q alone is not a 2-norm contraction.",
        "- **Contours' dimensions** (D3): the paper shows the contours only as figures; radius, angles, parabola "
        "coefficient, x range and the quintic timing are ours.",
        "- **Simulation instead of experiment.** The paper's reductions are measured on a stage with model "
        "uncertainty, a 0.5 µm encoder and noise; here the plant is the model, the sensor ideal and the loop "
        "linear, so the numbers are what the model allows, not what the stage did. The paper's Table 2 is a "
        "computation, directly comparable; its learning results are not. No actuator limit is modelled: the "
        f"learned feedforward reaches {res.max_feedforward_v:.0f} V "
        "(on the parabola most of it is the voltage that holds the 40 mm travel of x at the PID's DC gain, "
        "which the feedforward takes over from the integrator).",
        "- **Stacked versus per-axis σ̄.** Eq. 15 prints M = [M_x; M_y] (2N x N), whose σ̄ is about √2 times a "
        "block's; Table 2 can only be per-block values (section 2). We report all (D8).",
        "- **Time-varying α_y linearised about the reference.** PDILC's α_y(k), β_y(k) depend on the measured master "
        "increment Δx_j(k) and its error on y_ref(x_j(k)); the lifted analysis uses the reference increment and "
        "linearises the position-domain error as e_y − (dy/dx) e_x. The simulation is the nonlinear law. With D = 0 "
        "the difference is small (α_y ≈ kp).",
        f"- **Lead and indexing** (D5): λ = {LEAD} sample, Δk = 1 sample, indices clamped at the trial's end; the paper "
        "writes e(k), e(k − Δk) without a lead. Without a lead the law would not learn at all through a plant with "
        "h₀ = 0. A longer lead is a learning parameter beyond the paper (section 8).",
        "- **CCILC details the paper leaves open**: Koren's tangent coupling gains of the reference, the estimated "
        "(not exact) contour error as its learning signal, the PD coupling law Lc on it (Barton and Alleyne 2008).",
        "- **Contour error** is the exact distance to the curve (D4); the paper does not define its RMS."]


def section_differences(res) -> list[str]:
    """Section 7: what differs from the paper and why, and the paper's Q variants in simulation."""
    L = ["## 7. What differs from the paper and why", ""] + _difference_items(res)
    L += ["", "The paper's Q variants in simulation (sector, Table 1 gains):", ""]
    prow = []
    for (qk, law), cur in res.paper_q_runs.items():
        r = cur.contour_rms_um
        prow.append([q_name(QFilter(qk)), LABEL[law], um(float(r.min())), str(int(np.argmin(r))),
                     f"diverged (|u| > 1e6 V) after trial {len(r) - 1}" if cur.diverged
                     else f"no, RMS {um(float(r[-1]))} at trial {len(r) - 1}"])
    return L + table(["Q", "law", "best RMS [µm]", "at trial", "diverged"], prow) + [""]


def _sweep_reading(res, sw, n_sw) -> str:
    all_ok = [f"{r['cutoff']:g}" for r in sw if max(r["sx"], r["sy"], r["sc"]) < 1]
    blk_ok = [f"{r['cutoff']:g}" for r in sw if max(r["sx"], r["sy"]) < 1]
    d = next((r for r in sw if math.isclose(r["cutoff"], DEFAULT_Q_CUTOFF_HZ)), None)
    best = min(sw, key=lambda r: float(r["pdilc"].contour_rms_um[-1])) if sw else None
    txt = (f"For PDILC on the sector the per-axis σ̄ are below 1 at {', '.join(blk_ok) or 'no'} Hz, and the per-axis and "
           f"the coupled σ̄ together at {', '.join(all_ok) or 'no'} Hz. ")
    if d is None or best is None:
        return txt
    d_all = max(d["sx"], d["sy"], d["sc"]) < 1
    txt += (f"The default {DEFAULT_Q_CUTOFF_HZ:g} Hz is the conservative choice: "
            + ("every σ̄ of PDILC on the sector below 1" if d_all else "per-axis σ̄ of PDILC on the sector below 1")
            + " (per-axis σ̄ of all four Table 1 settings: section 2). ")
    if best is d:
        return txt + f"It is also the cutoff with the lowest PDILC error after {n_sw} trials in this sweep."
    b_all = max(best["sx"], best["sy"], best["sc"]) < 1
    return txt + (f"It is not the cutoff that learns most: the lowest PDILC error after {n_sw} trials is "
                  f"{um(float(best['pdilc'].contour_rms_um[-1]))} µm at {best['cutoff']:g} Hz against "
                  f"{um(float(d['pdilc'].contour_rms_um[-1]))} µm at the default"
                  + (", bought with a σ̄ above 1 (no monotonic-convergence guarantee and less margin for the model "
                     "uncertainty a Q is meant for)." if not b_all else " (with every σ̄ below 1 there too)."))


def section_sweep(res) -> list[str]:
    """Section 7, Q-cutoff sweep (sector, Table 1 gains)."""
    T = res.trials
    n_sw = max((len(r["pdilc"].contour_rms_um) - 1 for r in res.sweep), default=0)
    L = ["### Q-cutoff sweep", "",
         f"Sector, Table 1 gains, zero-phase Butterworth of order 3 at each cutoff: the lifted σ̄ for PDILC, the "
         f"frequency check, and the contour RMS of PDILC and CCILC after {T} and after {n_sw} trials (the floor).", ""]
    sw = sorted(res.sweep, key=lambda r: r["cutoff"])
    wrows = []
    for r in sw:
        pd_, cc = r["pdilc"], r["ccilc"]
        mark = " (default)" if math.isclose(r["cutoff"], DEFAULT_Q_CUTOFF_HZ) else ""
        cond = ("yes" if r["fx"] is None and r["fy"] is None else
                f"no (from {min(v for v in (r['fx'], r['fy']) if v is not None):.3f} Hz)")
        wrows.append([f"{r['cutoff']:g}{mark}", s4(r["sx"]), s4(r["sy"]), s4(r["sc"]), cond,
                      um(rms_at(pd_, T)), um(float(pd_.contour_rms_um[-1])), um(rms_at(cc, T)),
                      um(float(cc.contour_rms_um[-1])), "yes" if (pd_.diverged or cc.diverged) else "no"])
    L += table(["cutoff [Hz]", "σ̄(M_x)", "σ̄(M_y)", "σ̄ coupled", "|Q(1−zLG)| ≤ 1", f"PDILC RMS @{T} [µm]",
                f"PDILC @{n_sw}", f"CCILC @{T}", f"CCILC @{n_sw}", "diverged"], wrows)
    return L + ["", _sweep_reading(res, sw, n_sw), ""]


def section_trailer(res) -> list[str]:
    """The closing line: the slowest steps of the run."""
    slow = sorted(res.timings.items(), key=lambda kv: -kv[1])[:3]
    return ["---", "", "Slowest steps: " + "; ".join(f"{k} {v:.1f} s" for k, v in slow) + ".", ""]
