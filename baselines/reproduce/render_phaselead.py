"""Report text for section 8, beyond the paper: phase-lead learning (PAPER-NOTES D9).
Text only, from :class:`pdilc_gym.baselines.reproduce.phaselead.PhaseLeadResult`."""

from __future__ import annotations

import numpy as np

from pdilc_gym.baselines.reproduce._common import LABEL, s4, table, um
from pdilc_gym.baselines.reproduce.phaselead import CHECK_POINTS, PHASE_TABLE_HZ, Q_ORDER

__all__ = ["section_phaselead"]


def _intro(pl) -> list[str]:
    return ["## 8. Beyond the paper: phase-lead learning", "",
            "The paper's law learns with a lead of λ = 1 sample (D5). Both closed loops lag the reference by a large "
            "phase, so the same PID-type law with a lead λ of tens of samples learns content that the one-sample law "
            "cannot (phase-lead ILC, D9). This section uses P-type learning with kp = "
            f"{pl.kp:g} V/mm on both axes (ki = kd = 0, so L(z) = kp: α = kp, β = 0; PDILC's α_y(k) = kp as well, so the "
            "time-invariant part of PDILC is TDILC's), a zero-phase Butterworth Q of order "
            f"{Q_ORDER} at the given cutoff, {pl.trials} learning trials, the nominal plant and an ideal sensor. Leads "
            f"run from 0 to {pl.max_lead} samples ({pl.max_lead * pl.ts_s:g} s), the range of the environment's "
            "`action_set=\"gains+filter\"`.", ""]


def _phase(pl, figs: dict) -> list[str]:
    L = ["### Phase of the closed loops", "",
         "G_x, G_y: the closed loops from feedforward [V] to position [mm] (PID in the loop). The equivalent delay "
         "at frequency f is −phase / (2π f Ts) samples, the lead that would cancel the loop's phase there.", ""]
    rows = []
    for f in PHASE_TABLE_HZ:
        k = int(np.argmin(np.abs(pl.freq_hz - f)))
        row = [f"{f:g}"]
        for a in (0, 1):
            row += [f"{pl.magnitude[a, k]:.3f}", f"{pl.phase_deg[a, k]:.1f}", f"{pl.delay_samples[a, k]:.1f}",
                    f"{pl.delay_samples[a, k] * pl.ts_s:.3f}"]
        rows.append(row)
    L += table(["f [Hz]", "|G_x| [mm/V]", "phase G_x [°]", "delay x [samples]", "delay x [s]",
                "|G_y| [mm/V]", "phase G_y [°]", "delay y [samples]", "delay y [s]"], rows)
    cross = []
    for a, axis in enumerate("xy"):
        neg = np.flatnonzero(pl.phase_deg[a] < 0)
        cross.append(f"{pl.freq_hz[neg[0]]:.3f} Hz ({axis})" if neg.size else f"never ({axis})")
    k05 = int(np.argmin(np.abs(pl.freq_hz - 0.5)))
    L += ["", "Below " + " and ".join(cross) + " the phase is positive (the PID's integrator puts a zero at DC: "
          "G(1) = 0) and the equivalent delay negative; above, the loops lag more and more: at 0.5 Hz by "
          f"{-pl.phase_deg[0, k05]:.0f}° (x) and {-pl.phase_deg[1, k05]:.0f}° (y), {pl.delay_samples[0, k05]:.0f} and "
          f"{pl.delay_samples[1, k05]:.0f} samples. A lead of one sample compensates 0.9° at 0.5 Hz.", "",
          f"![closed-loop phase](figures/{figs['phase']})", ""]
    return L


def _condition(pl, figs: dict) -> list[str]:
    L = ["### Learning condition over lead and cutoff", "",
         "|Q(e^{jω}) (1 − e^{jωλ} L(e^{jω}) G(e^{jω}))| ≤ 1 at every frequency above DC, for both axes "
         "(`pdilc_gym.lifted.frequency_check`; DC is left out, there G(1) = 0 and the magnitude is |Q(1)| = 1). "
         "Without Q, the frequency from which it fails; with Q, the largest cutoff of the grid "
         f"({pl.cond_cutoffs_hz.size} log-spaced cutoffs from {pl.cond_cutoffs_hz[0]:g} to {pl.cond_cutoffs_hz[-1]:g} Hz) "
         "at which it holds:", ""]
    step = max(1, (pl.cond_leads.size - 1) // 10)
    rows = []
    for i in list(range(0, pl.cond_leads.size, step)) + ([pl.cond_leads.size - 1] if (pl.cond_leads.size - 1) % step else []):
        holds = np.flatnonzero(np.isnan(pl.cond_first_exceed_hz[i]))
        x, y = pl.noq_first_exceed_hz[i]
        rows.append([str(int(pl.cond_leads[i])), "never" if np.isnan(x) else f"{x:.3f}",
                     "never" if np.isnan(y) else f"{y:.3f}",
                     f"{pl.cond_cutoffs_hz[holds[-1]]:.2f}" if holds.size else "none"])
    L += table(["lead λ [samples]", "Q none: fails from, x [Hz]", "y [Hz]", "largest cutoff where it holds [Hz]"], rows)
    best_i = int(np.nanargmax(np.nanmin(pl.noq_first_exceed_hz, axis=1)))
    i1 = int(np.argmin(np.abs(pl.cond_leads - 1)))
    L += ["", f"Without Q, with λ = {int(pl.cond_leads[i1])} the condition fails from "
          f"{np.nanmin(pl.noq_first_exceed_hz[i1]):.3f} Hz on; on this grid the lead that moves the first failure "
          f"highest is λ = {int(pl.cond_leads[best_i])}"
          + (" (the grid's largest) " if best_i == pl.cond_leads.size - 1 else " ")
          + f"({np.nanmin(pl.noq_first_exceed_hz[best_i]):.3f} Hz, the lower of the two axes). The y loop lags more "
          "than the x loop (table above), so one lead cannot suit both axes at every frequency.", "",
          f"![learning condition over lead and cutoff](figures/{figs['condition']})", ""]
    return L


def _edge_rows(pl) -> list[list[str]]:
    rows = []
    fail = ~pl.map_cond_holds
    for (cname, law), div in pl.diverged.items():
        grow = ~div & (pl.rms_um[(cname, law)] > pl.rms0_um[(cname, law)])
        first = []
        for i in (0, pl.map_leads.size - 1):
            j = np.flatnonzero(div[i])
            first.append(f"{pl.map_cutoffs_hz[j[0]]:.2f}" if j.size else "none")
        rows.append([cname, LABEL[law], f"{int(div.sum())} of {div.size}", f"{int((div & fail).sum())}",
                     f"{int(fail.sum())}", f"{int((fail & ~div).sum())}", f"{int(grow.sum())}"] + first)
    return rows


def _reference(pl, cname: str, law: str) -> str:
    """RMS at the paper-like point (0.5 Hz, lead 1) from the check points."""
    for c in pl.checks:
        if c["contour"] == cname and c["law"] == law and c["run"] and (c["cutoff_hz"], c["lead"]) == CHECK_POINTS[0]:
            return um(c["rms_um"])
    return "n/a"


def _best_rows(pl) -> list[list[str]]:
    rows = []
    for (cname, law), entry in pl.best.items():
        b, s, sig = entry["best"], entry["best_safe"], entry["sigma"]
        rows.append([cname, LABEL[law],
                     "none" if b is None else f"{b['lead']} ({b['lead'] * pl.ts_s:g} s)",
                     "-" if b is None else f"{b['cutoff_hz']:.2f}", "-" if b is None else um(b["rms_um"]),
                     "-" if b is None else ("yes" if b["cond_holds"] else "no"),
                     "none" if s is None else f"λ {s['lead']}, {s['cutoff_hz']:.2f} Hz: {um(s['rms_um'])}",
                     _reference(pl, cname, law),
                     "n/a" if sig is None else s4(sig.block), "n/a" if sig is None else s4(sig.coupled)])
    return rows


def _checks(pl) -> list[str]:
    L = [f"The points quoted in issue 9 (kp = {pl.kp:g}, {pl.trials} trials; RMS after the last trial):", ""]
    rows = []
    for c in pl.checks:
        if not c["run"]:
            state = f"not run: lead {c['lead']} > {pl.max_lead}, refused by the core"
        else:
            state = um(c["rms_um"]) + (" (diverged)" if c["diverged"] else
                                       " (above the PID-only error, growing)" if c["growing"] else "")
        rows.append([c["contour"], LABEL[c["law"]], f"{c['cutoff_hz']:g}", str(c["lead"]), state])
    L += table(["contour", "law", "Q cutoff [Hz]", "lead [samples]", "RMS [µm]"], rows)
    return L + [""]


def section_phaselead(res, figs: dict) -> list[str]:
    """Section 8: closed-loop phase, the learning condition over (lead, cutoff), the RMS maps, sigma_max."""
    pl = res.phaselead
    if pl is None:
        return ["## 8. Beyond the paper: phase-lead learning", "", "Not computed in this run.", ""]
    L = _intro(pl) + _phase(pl, figs) + _condition(pl, figs)
    L += ["### Final contour RMS over lead and cutoff", "",
          f"Contour RMS after {pl.trials} trials on a grid of {pl.map_leads.size} leads (0 to {pl.max_lead} samples) x "
          f"{pl.map_cutoffs_hz.size} log-spaced cutoffs ({pl.map_cutoffs_hz[0]:g} to {pl.map_cutoffs_hz[-1]:g} Hz), one "
          "`run_ilc` per cell. Hatched: diverged (the project's rule, `pdilc_gym.divergence.is_diverged`: contour RMS "
          "above 10 times the PID-only RMS at any trial, or a non-finite or > 1e6 V feedforward). White line: the "
          "stability edge of the learning condition (it fails to the right of the line).", "",
          f"![contour RMS over lead and cutoff](figures/{figs['leadmap']})", "",
          "Best cells (lowest RMS that does not diverge), the best where the learning condition also holds, the "
          f"paper-like setting (λ = {CHECK_POINTS[0][1]}, {CHECK_POINTS[0][0]:g} Hz) and σ̄ of the lifted M at the best cell "
          "(`pdilc_gym.lifted.sigma_max`, same gains, Q and lead):", ""]
    L += table(["contour", "law", "best lead [samples]", "cutoff [Hz]", "RMS [µm]", "condition holds",
                "best where it holds [µm]",
                f"λ = {CHECK_POINTS[0][1]}, {CHECK_POINTS[0][0]:g} Hz [µm]", "σ̄ block", "σ̄ coupled"], _best_rows(pl))
    edge_lead = [e["best"]["lead"] for e in pl.best.values() if e["best"] is not None]
    L += ["", f"Stability edge: cells that diverge within {pl.trials} trials, how many of them violate the learning "
          "condition, the cells that violate it, those of them that do not (yet) diverge, cells that end above the "
          "PID-only error without meeting the divergence rule, and the lowest diverging cutoff at the smallest and the "
          "largest lead of the grid:", ""]
    L += table(["contour", "law", "diverged cells", "of them condition fails", "condition fails", "fails, not diverged",
                "above PID only, not diverged", f"diverges from [Hz], λ = {int(pl.map_leads[0])}",
                f"λ = {int(pl.map_leads[-1])}"], _edge_rows(pl))
    L.append("")
    if edge_lead and max(edge_lead) == pl.max_lead:
        L.append(f"The best cells lie on the grid's largest lead ({pl.max_lead} samples, the core's bound today): the "
                 "optimum in lead is beyond what the core accepts, so their RMS values are upper bounds on what "
                 "phase-lead learning reaches here.")
    sig = [(k, e["sigma"]) for k, e in pl.best.items() if e["sigma"] is not None]
    if sig:
        above = [f"{c} {LABEL[law]}" for (c, law), s in sig if s.coupled > 1]
        L.append("σ̄ of the coupled M at the best cells is " + ", ".join(
            f"{s.coupled:.4f} ({c} {LABEL[law]})" for (c, law), s in sig) + ": "
            + (("above 1 for " + ", ".join(above) + ", so these runs converge in the trials simulated without a "
                "2-norm monotonic-convergence guarantee.") if above else "below 1, a monotonic-convergence guarantee in the "
               "2-norm."))
    return L + [""] + _checks(pl)
