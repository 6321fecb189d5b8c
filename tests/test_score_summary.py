"""The scorer's summaries: independent of the order of the seeds, and ranked by how many runs finished."""

from __future__ import annotations

import pdilc_gym  # noqa: F401
from pdilc_gym.baselines.score import summary as SM
from pdilc_gym.baselines.score.runner import score


def test_summaries_do_not_depend_on_the_order_of_the_seeds_and_rank_by_runs_finished():
    """A benchmark-user trial: mean_curve_um and reduction_pct_mean differed in the last digit between --seeds 0 1 2
    and 2 0 1, and a policy with 5 of 6 runs diverged ranked above one with 4 of 6 (by its survivor's mean)."""
    kw = dict(policies=["tuned-fixed", "tuned-extended"], contours=["test/smooth/000"], laws=["pdilc"], trials=8,
              env_options={"plant_perturbation": 0.3, "divergence_factor": 1.9}, reference=False, progress=False)
    a = score(seeds=[0, 1, 2, 3, 4, 5], **kw)
    b = score(seeds=[5, 3, 1, 0, 2, 4], **kw)
    rows_a, rows_b = SM.summarise(a["records"]), SM.summarise(b["records"])
    key = lambda r: (r["policy"], r["law"])  # noqa: E731
    assert sorted(rows_a, key=key) == sorted(rows_b, key=key)  # every number, the mean curve included
    ranked = sorted(rows_a, key=SM.finished_first)
    lost = [(r["n_diverged"] + r["n_failed"]) for r in ranked]
    assert lost == sorted(lost) and lost[0] < lost[-1]  # (this setting diverges some runs of each: 4 and 5 of 6)
