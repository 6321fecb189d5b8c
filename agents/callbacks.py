"""What runs during a training: episode statistics, validation evaluations, checkpoints, the budget.

* :class:`EpisodeStats`: the episode ends of the training envs (stochastic actions): return, final
  contour RMS (a diverged episode counts as ``inf``), divergences, per contour family.
* :class:`ValidationEval`: a fixed set of ``n_episodes`` deterministic episodes on the VALIDATION
  split (``contour_split="validation"``, seeds ``seed .. seed + n - 1``, the same each time; the
  training's plant perturbation, sensor and noise settings), observations normalized with the
  training's ``VecNormalize`` statistics in eval mode. Its score is the median final contour RMS
  (diverged = ``inf``), lower is better; the best model is chosen by :func:`validation_key`: the
  fewest diverged episodes first, then the lowest median.
* :func:`make_callback`: the SB3 callback that flushes the statistics every few rollouts (into
  the run log and TensorBoard: ``pdilc/train_final_rms_um_median``,
  ``pdilc/train_diverged_fraction``, ``eval/median_final_rms_um``, ``eval/diverged_fraction``),
  evaluates every ``eval_freq`` steps and keeps the best model, checkpoints every
  ``checkpoint_freq`` steps (both after the update that follows the rollout in which the step
  count crossed the multiple: a checkpoint holds the weights of its step count and, off-policy,
  every transition up to it; the evaluation scores those weights) and stops the training when the wall-clock budget is spent.

The run's files are written through :mod:`pdilc_gym.agents.runs`; what goes into each
``config.json`` comes from the ``snapshot`` function the trainer passes in.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from pdilc_gym.agents.runs import drop_old_replay_buffers, save_bundle
from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv
from pdilc_gym.envs.config import TRAIN_DRAW_OPTIONS

__all__ = ["EpisodeStats", "ValidationEval", "family_of", "make_callback"]


def family_of(contour: str) -> str:
    """The family of a procedural contour name (``"train/arcs/003"`` -> ``"arcs"``), else the name.

    >>> family_of("validation/mixed/012"), family_of("sector")
    ('mixed', 'sector')
    """
    parts = str(contour).split("/")
    return parts[1] if len(parts) == 3 else str(contour)


#: How ``best/`` is chosen, as recorded in the run's ``config.json``.
VALIDATION_METRIC = ("fewest diverged validation episodes, then the lowest median final contour RMS [µm] "
                     "(diverged = inf)")


def validation_key(result: Mapping[str, Any]) -> tuple[float, float]:
    """The order of validation results (lower is better): the diverged fraction, then the median
    final contour RMS [µm]. A model that diverges on fewer validation episodes is preferred
    whatever its median, so the best model is not one that buys a lower median with a divergence.

    >>> validation_key({"diverged_fraction": 0.0, "median_final_rms_um": 0.9}) < validation_key(
    ...     {"diverged_fraction": 0.0125, "median_final_rms_um": 0.5})
    True
    """
    return float(result.get("diverged_fraction") or 0.0), float(result["median_final_rms_um"])


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if len(values) else None


class EpisodeStats:
    """Episode ends of the training envs since the last :meth:`clear`."""

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.returns: list[float] = []
        self.finals: dict[str, list[float]] = {}
        self.diverged = 0
        self.episodes = 0

    def add(self, infos: Sequence[Mapping[str, Any]], dones: Sequence[bool]) -> None:
        for info, done in zip(infos, dones):
            if not done:
                continue
            self.episodes += 1
            ep = info.get("episode")
            if ep is not None:
                self.returns.append(float(ep["r"]))
            diverged = bool(info.get("diverged"))
            self.diverged += diverged
            final = math.inf if diverged else float(info["contour_rms_um"])
            self.finals.setdefault(family_of(info.get("contour", "?")), []).append(final)

    def row(self, timesteps: int, wall_s: float) -> dict[str, Any]:
        every = [v for vs in self.finals.values() for v in vs]
        return {
            "timesteps": int(timesteps),
            "wall_s": round(wall_s, 2),
            "episodes": self.episodes,
            "ep_return_mean": float(np.mean(self.returns)) if self.returns else None,
            "final_rms_um_median": _median(every),
            "final_rms_um_median_by_family": {c: _median(v) for c, v in sorted(self.finals.items())},
            "diverged_fraction": self.diverged / max(self.episodes, 1),
        }


#: Env options of a training run that validation leaves at their defaults (the scorer's rule).
_TRAINING_RULES = ("divergence_factor", "divergence_penalty")


class ValidationEval:
    """``n_episodes`` deterministic validation episodes in one batched env (see the module docstring).

    Parameters
    ----------
    env_kwargs : mapping
        The training env's keywords; a ``"random..."`` contour is drawn from the validation split
        (``contour_split`` is set to ``"validation"``), a named one (``PDILCStage-v0``) is kept; the
        options that reshape the train draws (``TRAIN_DRAW_OPTIONS``: ``focus_axis_ratio``) and the training's own
        divergence rule and penalty (``divergence_factor``, ``divergence_penalty``: validation ends episodes by the
        scorer's rule) are left out.
    n_episodes, seed : int
        The episodes and the first seed (member ``i`` resets with ``seed + i``, every time).
    mixed_contours : sequence of str or None
        ``PDILCStage-v0``'s ``--contour mixed`` (drawn per episode from the seeded generator).
    """

    def __init__(self, env_kwargs: Mapping[str, Any], n_episodes: int = 16, seed: int = 1000,
                 mixed_contours: Sequence[str] | None = None) -> None:
        # validation draws unreshaped, and its episodes end by the scorer's divergence rule (a training run's own
        # divergence_factor judged "fewest diverged validation episodes" by another rule than every score's)
        kw = {k: v for k, v in env_kwargs.items() if k not in TRAIN_DRAW_OPTIONS + _TRAINING_RULES}
        if str(kw.get("contour", "")).startswith("random"):
            kw["contour_split"] = "validation"
        self.env_kwargs = kw
        self.n_episodes, self.seed = int(n_episodes), int(seed)
        self.venv = BatchedPDILCVecEnv(self.n_episodes, seed=self.seed, monitor=False, mixed_contours=mixed_contours,
                                       **kw)

    def run(self, model, vecnorm=None) -> dict[str, Any]:
        """One evaluation: the final contour RMS of every episode (``inf`` if diverged), their
        median (the score), mean, the divergence fraction and the contours drawn."""
        venv = self.venv
        venv.seed(self.seed)
        obs = venv.reset()
        finals: list[float | None] = [None] * self.n_episodes
        contours: list[str] = [""] * self.n_episodes
        while any(f is None for f in finals):
            x = vecnorm.normalize_obs(obs) if vecnorm is not None else obs
            action, _ = model.predict(x, deterministic=True)
            obs, _, dones, infos = venv.step(action)
            for i in np.flatnonzero(dones):
                if finals[i] is None:
                    finals[i] = math.inf if infos[i]["diverged"] else float(infos[i]["contour_rms_um"])
                    contours[i] = str(infos[i]["contour"])
        vals = np.asarray(finals, dtype=float)
        ok = vals[np.isfinite(vals)]
        return {
            "median_final_rms_um": float(np.median(vals)),
            "mean_final_rms_um": float(ok.mean()) if ok.size else None,
            "diverged_fraction": float(np.mean(~np.isfinite(vals))),
            "final_rms_um": vals.tolist(),
            "contours": contours,
        }

    def close(self) -> None:
        self.venv.close()


def _progress_bar(total: int, initial: int, desc: str, enabled: bool):
    """A tqdm bar over the training steps, or None."""
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, initial=initial, desc=desc, unit="step", file=sys.stderr, dynamic_ncols=True,
                disable=None)


def make_callback(opts: Mapping[str, Any], log: dict[str, Any], run_dir: Path, vecnorm,
                  evaluator: ValidationEval | None, snapshot: Callable[[], dict[str, Any]]) -> BaseCallback:
    """The training callback (see the module docstring).

    ``opts``: ``name``, ``n_envs``, ``max_trials``, ``eval_freq``, ``checkpoint_freq``,
    ``time_budget_s``, ``timesteps`` (the total of the run), ``progress``, ``replay_buffer`` (save it
    in checkpoints). ``log`` (``curve``, ``eval_curve``, ``best``, ``checkpoints``, ``episodes``,
    ``stopped_by_budget``) is updated in place; ``snapshot()`` returns the configuration document
    written beside each checkpoint and best model (it reads ``log``).
    """
    return _TrainingCallback(dict(opts), log, Path(run_dir), vecnorm, evaluator, snapshot)


class _TrainingCallback(BaseCallback):
    def __init__(self, opts, log, run_dir, vecnorm, evaluator, snapshot) -> None:
        super().__init__()
        self.opts, self.log, self.run_dir = opts, log, run_dir
        self.vecnorm, self.evaluator, self.snapshot = vecnorm, evaluator, snapshot
        self.every = max(int(opts["n_envs"]) * int(opts["max_trials"]) * 8, 1)
        self._stats = EpisodeStats()
        self.t0 = time.perf_counter()
        self.offset_s = 0.0
        self.bar = None

    @staticmethod
    def _next(step: int, freq: int) -> float:
        return (step // freq + 1) * freq if freq else math.inf

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.offset_s = float(self.log.get("wall_offset_s", 0.0))  # the training time before a resume
        start = int(self.model.num_timesteps)
        self._next_flush = self._next(start, self.every)
        self._next_eval = self._next(start, int(self.opts["eval_freq"])) if self.evaluator is not None else math.inf
        self._next_ckpt = self._next(start, int(self.opts["checkpoint_freq"]))
        self.bar = _progress_bar(int(self.opts["timesteps"]), start, self.opts["name"], bool(self.opts["progress"]))
        self._pending_eval = self._pending_ckpt = False

    def _on_rollout_start(self) -> None:
        """Evaluations and checkpoints that fell due in the last rollout, now that its update is done
        (and, off-policy, its transitions are in the replay buffer)."""
        if self._pending_eval:
            self._pending_eval = False
            self.evaluate()
        if self._pending_ckpt:
            self._pending_ckpt = False
            self.checkpoint()

    def _on_step(self) -> bool:
        if "infos" in self.locals and "dones" in self.locals:  # (ARS calls back from its own evaluation loop)
            self._stats.add(self.locals["infos"], self.locals["dones"])
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        n = self.num_timesteps
        if n >= self._next_flush:
            self._flush()
            self._next_flush = self._next(n, self.every)
        if n >= self._next_eval:  # done after the update that follows this rollout (_on_rollout_start)
            self._pending_eval = True
            self._next_eval = self._next(n, int(self.opts["eval_freq"]))
        if n >= self._next_ckpt:
            self._pending_ckpt = True
            self._next_ckpt = self._next(n, int(self.opts["checkpoint_freq"]))
        if time.perf_counter() - self.t0 > float(self.opts["time_budget_s"]):
            self.log["stopped_by_budget"] = True
            return False
        return True

    def _wall(self) -> float:
        return self.offset_s + time.perf_counter() - self.t0

    def _flush(self) -> None:
        if not self._stats.episodes:
            return
        row = self._stats.row(self.num_timesteps, self._wall())
        self.log["curve"].append(row)
        self.log["episodes"] += self._stats.episodes
        self._stats.clear()
        if row["final_rms_um_median"] is not None and math.isfinite(row["final_rms_um_median"]):
            self.logger.record("pdilc/train_final_rms_um_median", row["final_rms_um_median"])
        self.logger.record("pdilc/train_diverged_fraction", row["diverged_fraction"])

    def evaluate(self) -> dict[str, Any]:
        """One validation evaluation now; saves ``best/`` when it is the best so far."""
        res = self.evaluator.run(self.model, self.vecnorm)
        row = {"timesteps": int(self.model.num_timesteps), "wall_s": round(self._wall(), 2),
               **{k: v for k, v in res.items() if k != "contours"}}
        if not self.log.get("eval_contours"):
            self.log["eval_contours"] = res["contours"]
        self.log["eval_curve"].append(row)
        score = res["median_final_rms_um"]
        best = self.log.get("best")
        if math.isfinite(score) and (best is None or validation_key(res) < validation_key(best)):
            self.log["best"] = {"timesteps": int(self.model.num_timesteps), "median_final_rms_um": score,
                                "diverged_fraction": res["diverged_fraction"]}
            save_bundle(self.run_dir / "best", self.model, self.vecnorm, self.snapshot())
        if math.isfinite(score):
            self.logger.record("eval/median_final_rms_um", score)
        self.logger.record("eval/diverged_fraction", res["diverged_fraction"])
        self.logger.dump(self.model.num_timesteps)
        self._show(row)
        return row

    def _show(self, row: Mapping[str, Any]) -> None:
        text = (f"validation median {row['median_final_rms_um']:.2f} um, "
                f"{100 * row['diverged_fraction']:.0f}% diverged")
        if self.bar is not None and not self.bar.disable:
            self.bar.set_postfix_str(text, refresh=False)
        elif self.opts["progress"]:
            print(f"[{self.opts['name']}] {row['timesteps']} steps: {text}", file=sys.stderr, flush=True)

    def checkpoint(self) -> Path:
        """Save ``checkpoints/<steps>/`` now (the replay buffer only in the latest)."""
        step = int(self.model.num_timesteps)
        if step not in self.log["checkpoints"]:
            self.log["checkpoints"].append(step)
        folder = save_bundle(self.run_dir / "checkpoints" / str(step), self.model, self.vecnorm, self.snapshot(),
                             replay_buffer=bool(self.opts["replay_buffer"]))
        drop_old_replay_buffers(self.run_dir)
        return folder

    def _on_training_end(self) -> None:
        self._flush()
        self._pending_ckpt = False  # the trainer checkpoints the end itself
        if self.evaluator is not None and int(self.opts["eval_freq"]):
            if not self.log["eval_curve"] or self.log["eval_curve"][-1]["timesteps"] != self.model.num_timesteps:
                self.evaluate()  # the final model, after its last update
        if self.bar is not None:
            self.bar.close()
