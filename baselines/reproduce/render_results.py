"""Report text for the learning results: section 4 (learning curves), 5 (PDILC versus CCILC),
6 (contour plots and the trial's end) and 7 (differences from the paper, Q-cutoff sweep).
Text only, from :class:`Results`."""

from __future__ import annotations

import numpy as np

from pdilc_gym.baselines.reproduce._common import (
    CHECKPOINTS,
    CONTOURS,
    COUPLING_ABLATION,
    DEFAULT_Q,
    LABEL,
    LAWS,
    PAPER_REDUCTION_PCT,
    REDUCTION_LEVELS,
    TAIL_S,
    pct,
    q_name,
    rms_at,
    table,
    trials_to,
    um,
)
from pdilc_gym.laws import pid_learning_coefficients
from pdilc_gym.normopt import DEFAULT_NORM_OPTIMAL_WEIGHT

__all__ = ["section_contours", "section_learning", "section_versus", "section_why_slow"]


def _learning_rows(res) -> list[list[str]]:
    rows = []
    for cname in CONTOURS:
        for law in LAWS + ("norm-optimal",):
            cur = res.curves.get((cname, law))
            if cur is None:
                continue
            lab = LABEL[law] + (" (model-based reference, outside the action space)" if law == "norm-optimal" else "")
            claim = (f"-{PAPER_REDUCTION_PCT[cname]:.0f} % (PID & PDILC)" if law == "pdilc" else
                     "less than PDILC" if law == "ccilc" else "-")
            rows.append([cname, lab] + [um(rms_at(cur, t)) for t in CHECKPOINTS] + [um(float(cur.contour_rms_um[-1])),
                        pct(cur.reduction_pct())] + [trials_to(cur, p) for p in REDUCTION_LEVELS] + [claim])
    return rows


def section_learning(res, figs: dict) -> list[str]:
    """Section 4, first part: learning curves, norm-optimal and the extended budget."""
    T = res.trials
    L = ["## 4. Learning curves", "",
         f"Contour RMS [µm] versus trial with the Table 1 gains and the default Q ({q_name(DEFAULT_Q)}), "
         f"{T} trials ({'the default budget' if T == 100 else 'the default budget is 100'}; trial 0 = PID only), "
         "like the paper's Figs. 5 and 7. "
         + ("The norm-optimal law (weight "
            f"{DEFAULT_NORM_OPTIMAL_WEIGHT:g}, its default; Q none) is a model-based reference, outside the action "
            "space of the environments." if not res.quick else "Norm-optimal skipped (`--quick`)."), "",
         f"![learning curves](figures/{figs['learning']})", ""]
    hdr = ["contour", "law"] + [f"trial {t}" for t in CHECKPOINTS] + [f"final ({T})", "reduction [%]"] + \
          [f"trials to {p} %" for p in REDUCTION_LEVELS] + ["paper's claim (experiment)"]
    L += table(hdr, _learning_rows(res)) + [""]
    no = [res.curves[(c, "norm-optimal")] for c in CONTOURS if (c, "norm-optimal") in res.curves]
    if no:
        L += [f"Norm-optimal ILC reaches {', '.join(um(float(c.contour_rms_um[-1])) for c in no)} µm (sector, parabola): "
              "far below the paper's 0.5 µm encoder resolution, possible only because the simulated plant is exactly "
              "the model and the sensor is ideal. It shows what the model allows, not what a PID-type law with "
              "Table 1 gains can do.", ""]
    L += ["The paper's claims are experimental (model uncertainty, encoder and noise included); the paper says PID & "
          "CCILC reduces less than PID & PDILC (\"a 5 % reduction in RMS contour error from CCC design to PDC design\") "
          "without a number of trials.", ""]
    if res.extended:
        E = max(len(c.contour_rms_um) - 1 for c in res.extended.values())
        L += [f"Extended budget ({E} trials, same setting) to see where each law ends up:", ""]
        erows = []
        for (cname, law), cur in res.extended.items():
            r = cur.contour_rms_um
            erows.append([cname, LABEL[law], um(float(r[-1])), pct(cur.reduction_pct()), um(float(r.min())),
                          str(int(np.argmin(r)))] + [trials_to(cur, p) for p in REDUCTION_LEVELS] +
                         ["yes" if cur.diverged else "no"])
        L += table(["contour", "law", f"RMS at {E}", "reduction [%]", "min RMS", "at trial"] +
                   [f"trials to {p} %" for p in REDUCTION_LEVELS] + ["diverged"], erows) + [""]
    return L


def _extended_text(res) -> str:
    if not res.extended:
        return ""
    es, ep = res.extended[("sector", "pdilc")], res.extended[("parabola", "pdilc")]

    def t_(c, p):
        v = c.trials_to_reduction(p)
        return f"{v} trials" if v is not None else f"not within {len(c.contour_rms_um) - 1} trials"
    tail = res.tails[("sector", "pdilc", "extended")].tail_share
    return (f" With the extended budget PDILC needs {t_(ep, 95)} for 95 % and {t_(ep, 97)} for 97 % on the parabola; "
            f"on the sector it does not reach 95 % ({t_(es, 95)}) and settles at "
            f"{um(float(es.contour_rms_um[-1]))} µm ({pct(es.reduction_pct())} %). That floor is the Q-filter's: "
            f"{100 * tail:.0f} % of its squared error lies in the trial's last {TAIL_S:g} s, where the zero-phase "
            "filter's edge handling re-inserts error every trial (section 6), and the floor falls overall as the cutoff "
            "rises (section 7; not at every step of the sweep).")


def _nonmonotone_text(res) -> str:
    nonmono = []
    for (cname, law), cur in (res.extended.items() if res.extended else res.curves.items()):
        r = cur.contour_rms_um
        if law != "norm-optimal" and r.min() < 0.95 * r[-1]:
            nonmono.append(f"{cname} {LABEL[law]} (best {um(float(r.min()))} µm at trial {int(np.argmin(r))}, "
                           f"{um(float(r[-1]))} µm at trial {len(r) - 1})")
    if not nonmono:
        return ""
    coupled = {(r.contour, r.law): r.coupled for r in res.sigma if r.q == DEFAULT_Q}
    return (" Not every curve is monotone: " + "; ".join(nonmono) + ". σ̄(M) < 1 bounds the feedforward's "
            "distance to its limit, not the contour RMS (a nonlinear function of the position), and the coupled "
            "σ̄ with the default Q is " + ", ".join(f"{v:.4f} ({c} {LABEL[law]})" for (c, law), v in coupled.items()) + ".")


def section_why_slow(res) -> list[str]:
    """Section 4, second part: why the paper's gains learn slowly, and the reductions reached."""
    sl = res.slow
    lf_rows = []
    for f, row in sl["per_freq"]:
        cells = [f"{f:g}"]
        for cname in CONTOURS:
            for axis in (0, 1):
                g_abs, r, n95 = row[(cname, axis)]
                if cname == "sector":
                    cells.append(f"{g_abs:.3f}")
                cells.append(f"{r:.4f} ({'∞' if not np.isfinite(n95) else f'{n95:.0f}'})")
        lf_rows.append(cells)
    L = ["**Why the paper's gains learn slowly.** The closed loop from feedforward to position, G, has the PID's "
         "integrator in its numerator: G(1) = 0, so the learning cannot act at DC and acts weakly at the lowest "
         "frequencies, which is where the PID-only error lives "
         f"({100 * sl['energy_below_0p1']['sector']:.0f} % (sector) and {100 * sl['energy_below_0p1']['parabola']:.0f} % "
         "(parabola) of the contour error's energy lie below 0.1 Hz; a 14 s contour's fundamental is 0.07 Hz). G's peak "
         f"gain is only {sl['g_peak'][0]:.2f} (x) / {sl['g_peak'][1]:.2f} (y) mm/V, so with α = {sl['alpha']['sector']:.3g} "
         f"(sector) or {sl['alpha']['parabola']:.3g} (parabola) one trial removes at most "
         f"{100 * sl['best_removal']['sector']:.1f} % (sector) / {100 * sl['best_removal']['parabola']:.1f} % (parabola) "
         "of any frequency component below 5 Hz. Per frequency (Q none): |G| and |1 − z α G| with, in parentheses, the "
         "trials that this factor needs for a 95 % reduction of that component:", ""]
    L += table(["f [Hz]", "|G_x| [mm/V]", "sector x", "|G_y| [mm/V]", "sector y", "parabola x", "parabola y"], lf_rows)
    T = res.trials
    pd_s, pd_p = res.curves[("sector", "pdilc")], res.curves[("parabola", "pdilc")]
    tt = {c: {p: res.curves[(c, "pdilc")].trials_to_reduction(p) for p in (95, 97)} for c in CONTOURS}
    L += ["", f"So within {T} trials PID+PDILC reaches {pct(pd_s.reduction_pct())} % on the sector "
          f"({'reaches 95 % at trial ' + str(tt['sector'][95]) if tt['sector'][95] is not None else 'not 95 %'}) and "
          f"{pct(pd_p.reduction_pct())} % on the parabola "
          f"({'reaches 97 % at trial ' + str(tt['parabola'][97]) if tt['parabola'][97] is not None else 'not 97 %'})."
          + _extended_text(res) + _nonmonotone_text(res)
          + " The paper's 95 % / 97 % are experimental and the paper does not say after how many trials.", ""]
    return L


def _verdict(res, vrows, verdict) -> str:
    T = res.trials
    all_wins = {row[4] for row in vrows}
    fin = "; ".join(f"{c}: {w} lower by a factor {r:.2f}" for c, w, r in verdict)
    if all_wins == {"CCILC"}:
        return ("**Verdict (open question of PAPER-NOTES): with the paper's gains CCILC beats PDILC in simulation** on "
                f"both contours at every point of the table ({fin} at trial {T}); the paper's experimental ranking (PDILC "
                "better) is not reproduced.")
    if all_wins == {"PDILC"}:
        return (f"**Verdict: with the paper's gains PDILC beats CCILC in simulation** everywhere in the table ({fin}), as "
                "the paper claims.")
    return f"**Verdict: mixed** — the lower law changes with contour or trial; at trial {T}: {fin}."


def _ablation(res) -> list[str]:
    T, ts = res.trials, res.stage.ts_s
    t_ab = min(20, T)
    L = ["What makes CCILC faster: its cross-coupled law on the estimated contour error, with Table 1's "
         "(kp_c, kd_c) and with parts of it removed ((0, 0) is TDILC); RMS [µm] at trial "
         + (f"{t_ab} and {T}:" if t_ab != T else f"{T}:"), ""]
    arows = []
    for (cname, kp_c, kd_c), cur in res.ablation.items():
        a_c, b_c = pid_learning_coefficients(kp_c, 0.0, kd_c, ts)
        arows.append([cname, f"({kp_c:g}, {kd_c:g})" + (" Table 1" if (kp_c, kd_c) == COUPLING_ABLATION[0] else ""),
                      f"{a_c:g}, {b_c:g}"] + ([um(rms_at(cur, t_ab))] if t_ab != T else [])
                     + [um(float(cur.contour_rms_um[-1]))])
    L += table(["contour", "(kp_c, kd_c)", "α_c, β_c"] + ([f"RMS @{t_ab}"] if t_ab != T else []) + [f"RMS @{T}"], arows)
    sec = {k[1:]: v for k, v in res.ablation.items() if k[0] == "sector"}
    full, no_d, no_p = (rms_at(sec[k], t_ab) for k in ((1.0, 0.5), (1.0, 0.0), (0.0, 0.5)))
    fin = [float(sec[k].contour_rms_um[-1]) for k in ((1.0, 0.5), (1.0, 0.0), (0.0, 0.5))]
    main = "the proportional coupling kp_c" if no_p > no_d else "the derivative coupling kd_c"
    L += ["", f"On the sector at trial {t_ab}: without kd_c {um(no_d)} µm, without kp_c {um(no_p)} µm, against "
          f"{um(full)} µm with both" + (f" (at trial {T}: {um(fin[1])}, {um(fin[2])} and {um(fin[0])} µm)"
                                        if t_ab != T else "")
          + f". The speed comes mostly from {main}: with kp_c = 1 on the contour error "
          "CCILC learns the contour-normal error with a gain five (sector) or three (parabola) times the axis "
          "gain kp, while Table 1 gives PDILC P = 0.2-0.3 and D = 0. It is a difference in learning gain, not a "
          "property of the position domain.", ""]
    return L


def section_versus(res) -> list[str]:
    """Section 5: PDILC versus CCILC, the verdict, the coupling ablation, TDILC versus PDILC."""
    T = res.trials
    L = ["## 5. PDILC versus CCILC in simulation", ""]
    vrows, verdict = [], []
    for cname in CONTOURS:
        pd_, cc = res.curves[(cname, "pdilc")], res.curves[(cname, "ccilc")]
        pts = [(t, f"trial {t}") for t in (20,) if t <= T] + [(T, f"final (trial {T})")]
        if res.extended:
            pts.append(("ext", f"extended (trial {len(res.extended[(cname, 'pdilc')].contour_rms_um) - 1})"))
        for t, lab in pts:
            if t == "ext":
                a = float(res.extended[(cname, "pdilc")].contour_rms_um[-1])
                b = float(res.extended[(cname, "ccilc")].contour_rms_um[-1])
            else:
                a, b = rms_at(pd_, t), rms_at(cc, t)
            win = "PDILC" if a < b else "CCILC"
            ratio = max(a, b) / min(a, b)
            vrows.append([cname, lab, um(a), um(b), win, f"{ratio:.2f}x", f"{100 * abs(a - b) / max(a, b):.0f} %"])
            if t == T:
                verdict.append((cname, win, ratio))
    L += table(["contour", "at", "PID+PDILC RMS [µm]", "PID+CCILC RMS [µm]", "lower", "ratio", "lower by"], vrows)
    L += ["", _verdict(res, vrows, verdict), ""]
    if res.ablation:
        L += _ablation(res)
    cmp_ = []
    for cname in CONTOURS:
        td, pd_ = res.curves[(cname, "tdilc")], res.curves[(cname, "pdilc")]
        for t in (20, T):
            if t <= T:
                cmp_.append(f"{cname} trial {t}: TDILC {um(rms_at(td, t))}, PDILC {um(rms_at(pd_, t))} µm")
    L += ["Position domain versus time domain with the same gains (TDILC is PDILC's law with the y error taken in "
          "time): " + "; ".join(cmp_) + ".", ""]
    return L


def _trial_end(res) -> list[str]:
    T = res.trials
    pid, dd = res.tails[("sector", "pid")], {law: res.tails[("sector", law)] for law in ("pdilc", "ccilc")}
    o1 = {law: t for (lab, law), t in res.edge.items() if lab.startswith("butter 1,")}
    L = [f"**The trial's end.** On the sector, after {T} trials with the default Q, the last {TAIL_S:g} s hold "
         f"{100 * dd['pdilc'].tail_share:.0f} % (PDILC) and {100 * dd['ccilc'].tail_share:.0f} % (CCILC) of the squared "
         f"contour error (PID alone: {100 * pid.tail_share:.1f} %), and the error at the last sample is "
         f"{um(dd['pdilc'].last_um)} / {um(dd['ccilc'].last_um)} µm (PID alone: {um(pid.last_um)} µm)"
         + (": the learned trials end worse than the PID alone, the stage runs past the apex"
            if dd["pdilc"].last_um > pid.last_um and dd["ccilc"].last_um > pid.last_um else "")
         + ". The comparison below (same "
         f"cutoff and Gustafsson edges, other orders, and no Q; sector, {T} trials unless noted) separates the "
         "Q-filter's edge handling from the learning laws:", ""]
    erows = [[label, LABEL[law], um(t.rms_um), um(t.last_um), um(t.rms_without_tail_um), f"{100 * t.tail_share:.1f}"]
             for (label, law), t in res.edge.items()]
    L += table(["Q", "law", "RMS [µm]", "error at the last sample [µm]", f"RMS without the last {TAIL_S:g} s [µm]",
                f"share in the last {TAIL_S:g} s [%]"], erows) + [""]
    if o1 and all(dd[law].tail_share > 5 * max(o1[law].tail_share, 1e-3) for law in o1):
        L.append("With order 1 the end of the trial is harmless, with order 3 it dominates: the third-order Gustafsson "
                 "edge correction keeps re-inserting an end-of-trial transient that the learning cannot remove. A core "
                 "follow-up (not changed here): other edge handling for the default Q (e.g. a longer reflected "
                 "extension, or a lower order) would lower the sector's floor.")
    else:
        L.append(f"Within {T} trials the trial's end does not dominate the error with any of these filters.")
    return L + [""]


def section_contours(res, figs: dict) -> list[str]:
    """Section 6: contour plots and the trial's end."""
    T = res.trials
    L = ["## 6. Contour plots", "",
         f"Reference versus measured contour in the xy-plane for the PID alone (trial 0) and the final trial ({T}) of "
         "PID+PDILC and PID+CCILC (inset: zoom where PDILC's final contour error peaks), and the contour error along "
         "the path (log scale; dotted lines: segment boundaries), like the paper's Figs. 6 and 8.", ""]
    for cname in CONTOURS:
        L += [f"![{cname} contour](figures/{figs[f'contour_{cname}']})", ""]
    prow = []
    for cname in CONTOURS:
        for lab, key in (("PID only", "pid"), (f"PID+PDILC, trial {T}", "pdilc"), (f"PID+CCILC, trial {T}", "ccilc")):
            t = res.tails[(cname, key)]
            prow.append([cname, lab, um(t.rms_um), um(t.peak_um), f"{t.peak_t_s:.2f}", um(t.last_um),
                         um(t.rms_without_tail_um), f"{100 * t.tail_share:.1f}"])
    L += table(["contour", "run", "RMS [µm]", "peak [µm]", "peak at t [s]", "error at the last sample [µm]",
                f"RMS without the last {TAIL_S:g} s [µm]", f"share of squared error in the last {TAIL_S:g} s [%]"], prow)
    L.append("")
    if res.edge:
        L += _trial_end(res)
    return L

