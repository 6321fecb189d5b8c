"""pdilc_gym.agents.evaluate through the scorer's suites: untrained tiny PPO models in the trainer's run layout
(and the older <name>.zip + <name>.json), a 3-contour subset of generalization and robust, the paper suite,
2 trials; the report, the targets' PASS / MISS logic, the README block, the grouping by seeds, the figures,
and bad input refused before any run.

Nothing is trained: the models are freshly initialised policies (a few KB), so the numbers are those of a
random-weight policy; the module runs in about a minute.
"""

import csv
import json
import math
import struct
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytestmark = pytest.mark.rl

sb3 = pytest.importorskip("stable_baselines3")

import pdilc_gym  # noqa: E402,F401
from pdilc_gym.agents import analysis as A  # noqa: E402
from pdilc_gym.agents import evaluate as E  # noqa: E402
from pdilc_gym.agents import report as R  # noqa: E402
from pdilc_gym.agents import trained as RU  # noqa: E402
from pdilc_gym.baselines import score as S  # noqa: E402

BASELINES = ["tuned-robust", "tuned-fixed", "pid-only"]
README_TEXT = "# Title\n\nintro line\n\n<!-- agents-table:start -->\nold table\n<!-- agents-table:end -->\n\ntail µm\n"


def _ppo(action_set="gains+filter", law="pdilc", seed=0):
    env = gym.make("PDILCStage-v0", contour="sector", law=law, max_trials=2, action_set=action_set)
    return sb3.PPO("MlpPolicy", env, n_steps=8, batch_size=8, seed=seed, device="cpu", policy_kwargs={"net_arch": [8]})


def _run_dir(root, name, seed, **extra):
    """A run directory as pdilc_gym.agents.train writes it (the keys its config.json has)."""
    run = root / name
    run.mkdir(parents=True)
    _ppo(seed=seed).save(run / "model.zip")
    cfg = {"schema": "pdilc-gym/agents/train/2", "name": name, "env_id": "PDILCBench-v0", "algo": "ppo",
           "model": "model.zip", "vecnormalize": None,
           "command": f"python -m pdilc_gym.agents.train --algo ppo --seed {seed} --out {root}",
           "config": {"algo": "ppo", "seed": seed, "env": "PDILCBench-v0", "law": "pdilc",
                      "env_kwargs": {"action_set": "gains+filter", "contour_split": "train"}, "hyperparams": {}},
           "hyperparams_file": "ppo.yml",
           "hyperparams": {"n_steps": 8, "batch_size": 8, "learning_rate": 3e-4 * (1 + seed), "n_envs": 2},
           "validation": {"split": "validation", "episodes": 4, "metric": "median final contour RMS [um] (diverged = inf)"},
           "training": {"timesteps_requested": 16, "timesteps_done": 16, "wall_s": 2.0, "steps_per_s": 8.0,
                        "eval_curve": [{"timesteps": 8, "wall_s": 1.0, "median_final_rms_um": 30.0 + seed},
                                       {"timesteps": 16, "wall_s": 2.0, "median_final_rms_um": 20.0 + seed}]},
           "best": {"timesteps": 16, "median_final_rms_um": 20.0 + seed, "path": "best/model.zip"}, **extra}
    (run / "config.json").write_text(json.dumps(cfg))
    return run


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """Two seeds of one agent, scored on 3 contours of generalization and robust and on paper, 2 trials."""
    root = tmp_path_factory.mktemp("evaluate")
    runs = [_run_dir(root / "results" / "agents", f"ppo_s{s}", s) for s in (0, 1)]
    readme = root / "README.md"
    readme.write_text(README_TEXT, encoding="utf-8")
    out, report = root / "eval", root / "docs" / "AGENTS.md"
    (root / "docs" / "figures").mkdir(parents=True)
    (root / "docs" / "figures" / "agents_schedule.png").write_bytes(b"an older report's figure")
    (root / "docs" / "figures" / "scores_rms_sector.png").write_bytes(b"not the report's")
    argv = [str(runs[0] / "model.zip"), str(runs[1]), "--contours-limit", "3", "--trials", "2", "--robust-seeds", "0", "1",
            "--baselines", *BASELINES, "--out", str(out), "--report", str(report), "--readme", str(readme),
            "--no-progress"]
    assert E.main(argv) == 0
    return {"root": root, "runs": runs, "out": out, "report": report, "readme": readme,
            "result": json.loads((out / "agents_eval.json").read_text())}


def test_every_suite_is_scored_with_the_models_action_set(evaluated):
    out, runs = evaluated["out"], evaluated["runs"]
    for suite, n_contours, seeds in (("generalization", 3, [0]), ("robust", 3, [0, 1]), ("paper", 2, [0])):
        doc = json.loads((out / suite / "scores.json").read_text())
        assert doc["config"]["suite"] == suite and len(doc["config"]["contours"]) == n_contours
        assert doc["config"]["seeds"] == seeds
        S.validate_scores(doc)
        models = [r for r in doc["records"] if r["kind"] == "model"]
        assert len(models) == 2 * n_contours * len(seeds) and all(r["status"] == "ok" for r in models)
        assert {r["policy"] for r in models} == {str(run / "model.zip") for run in runs}
        assert all(r["env_spec_kwargs"]["action_set"] == "gains+filter" for r in models)  # 8 actions, PDILC
        tf = [r for r in doc["records"] if r["policy"] == "tuned-fixed"]
        assert tf and all(r["env_spec_kwargs"]["action_set"] == "gains" for r in tf)
        assert all(len(r["contour_rms_um"]) == 3 for r in doc["records"])  # trial 0 .. 2
    gen = json.loads((out / "generalization" / "scores.json").read_text())
    assert all(c.startswith("test/") for c in gen["config"]["contours"])  # the test split only
    assert len({A.family(c) for c in gen["config"]["contours"]}) == 3  # round-robin over the families
    rob = json.loads((out / "robust" / "scores.json").read_text())
    assert rob["config"]["env_options"] == S.ROBUST_OPTIONS and "sector" in rob["config"]["contours"]
    tr = {(r["contour"], r["seed"]): r["contour_rms_um"][0] for r in rob["records"] if r["policy"] == "tuned-robust"}
    assert tr[("sector", 0)] != tr[("sector", 1)]  # another seed, another plant draw


def test_report_numbers_equal_the_scorers(evaluated):
    """The seed rows' median and worst are the scorer's suite summary; the p90 is recomputed from scores.csv;
    the agent's value is the median over its seeds; the report prints them."""
    out, runs = evaluated["out"], evaluated["runs"]
    rows = evaluated["result"]["suites"]["generalization"]["rows"]
    doc = json.loads((out / "generalization" / "scores.json").read_text())
    with open(out / "generalization" / "scores.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    meds = []
    for run in runs:
        path = str(run / "model.zip")
        s = next(x for x in doc["suite_summary"] if x["policy"] == path)
        row = next(r for r in rows if r["kind"] == "seed" and r["path"] == path)
        assert row["median_um"] == s["final_rms_um_median"] and row["worst_um"] == s["final_rms_um_worst"]
        finals = [float(r["final_rms_um"]) for r in csv_rows if r["policy"] == path]
        assert row["median_um"] == pytest.approx(np.median(finals), rel=1e-12)
        assert row["p90_um"] == pytest.approx(np.percentile(finals, 90), rel=1e-12)
        meds.append(row["median_um"])
    agent = next(r for r in rows if r["kind"] == "agent")
    assert agent["median_um"] == pytest.approx(np.median(meds)) and agent["spread"]["median_um"] == [min(meds), max(meds)]
    tr = next(r for r in rows if r["policy"] == "tuned-robust")
    assert agent["vs_tuned_robust"] == pytest.approx(agent["median_um"] / tr["median_um"])
    text = evaluated["report"].read_text()
    assert f"| **PPO** (median of 2 seed(s)) | {S.fmt_value(agent['median_um'])} (" in text
    seed0 = next(r for r in rows if r["kind"] == "seed" and r["seed"] == 0)
    assert f"PPO seed 0 | {S.fmt_value(seed0['median_um'])} | {S.fmt_value(seed0['p90_um'])} |" in text


def test_report_has_every_section(evaluated):
    text = evaluated["report"].read_text()
    lines = text.splitlines()
    assert lines[0].startswith("# Agents") and lines[2].startswith("<!-- Generated file: do not edit by hand")
    assert "python -m pdilc_gym.agents.evaluate" in lines[2] and "--contours-limit 3" in lines[2]
    for heading in ("## How it is scored", "## Targets", "## Suite `generalization`", "## Suite `robust`",
                    "## Suite `paper`", "### Where the agents lose to tuned-robust on `generalization`",
                    "### Where the agents lose to tuned-robust on `robust`", "## Training runs",
                    "## Hyper-parameters", "## Commands"):
        assert heading in lines, heading
    assert 'info["contour_rms_um"]' in text and "deterministic" in text and "test" in text
    assert "| policy | median final RMS [µm] | p90 [µm] | worst [µm] | divergences / episodes |" in text
    assert "| agent | family | contours |" in text and "Mean contour RMS over the suite's episodes" in text
    assert "* PPO: median above tuned-robust's in " in text
    assert "| PPO | ppo_s0 | ppo | 0 | 16 | 2.00 | 8.00 | 20.00 | 16 |" in text  # from config.json
    assert "(gains+filter; " in text and " kB) |" in text  # the model's action set and size
    assert "`learning_rate` | `0.0003` / `0.0006` (differs between seeds)" in text and "| `n_envs` | `2` |" in text
    assert "### PPO (from the training records: `ppo.yml` with the runs' overrides (e.g. --timesteps))" in text
    assert "Best validation metric: median final contour RMS [µm] (diverged = inf)" in text  # a record's [um] too
    for seed in (0, 1):
        assert f"python -m pdilc_gym.agents.train --algo ppo --seed {seed}" in text
    assert "quick run: 3 of the suite's 200 contours" in text
    assert "6 plant draws: every (contour, evaluation seed) resets with its own seed" in text  # 3 contours x 2 seeds
    # the targets are stated and, with 2 trials and 6 episodes, honestly not measured where they cannot be
    targets = evaluated["result"]["targets"]
    assert len(targets) == len(A.TARGETS)
    assert {t["status"] for t in targets if t["key"] == "divergences"} == {"not measured"}
    assert {t["status"] for t in targets if t["suite"] == "paper"} == {"not measured"}
    assert {t["status"] for t in targets if t["key"].startswith("vs_")} == {"not measured"}  # 6 episodes decide nothing
    assert all(t["note"].startswith("only ") and t["note"].endswith(" episodes") and t["value"] is not None
               for t in targets if t["key"].startswith("vs_"))


def _png_dpi(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    i = data.index(b"pHYs")
    ppm_x, ppm_y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert unit == 1  # per metre
    return ppm_x * 0.0254, ppm_y * 0.0254


def test_figures_exist_at_print_resolution(evaluated):
    figdir = evaluated["report"].parent / "figures"
    names = {p.name for p in figdir.glob("agents_*.png")}
    assert "agents_schedule.png" not in names and (figdir / "scores_rms_sector.png").is_file()  # stale one removed
    assert {"agents_curves_generalization.png", "agents_curves_robust.png", "agents_curves_paper.png",
            "agents_families_generalization.png", "agents_families_robust.png", "agents_training.png"} <= names
    text = evaluated["report"].read_text()
    for name in names:
        assert f"figures/{name}" in text
        dpi_x, dpi_y = _png_dpi(figdir / name)
        assert dpi_x >= 150 and dpi_y >= 150


def test_readme_block_rewritten_and_nothing_else(evaluated):
    new = evaluated["readme"].read_text(encoding="utf-8")
    start, end = R.README_START, R.README_END
    assert new.split(start)[0] == README_TEXT.split(start)[0]
    assert new.split(end)[1] == README_TEXT.split(end)[1]
    block = new.split(start)[1].split(end)[0]
    assert "old table" not in block
    rows = evaluated["result"]["suites"]["generalization"]["rows"]
    agent = next(r for r in rows if r["kind"] == "agent")
    assert f"| generalization | PPO: {S.fmt_value(agent['median_um'])} (" in block
    assert "| robust | PPO: " in block and "| paper | PPO: " in block
    assert "From [docs/AGENTS.md](docs/AGENTS.md)" in block  # the report's path relative to the README
    # a quick run's numbers are marked as such (they went into the README unmarked: a new-user trial)
    assert "**Quick run, not the whole suites** (`--contours-limit`): generalization 3 of the suite's 200 contours; " in block
    assert not list(evaluated["readme"].parent.glob(".README.md.*"))  # no temporary left


def test_readme_without_markers_is_refused_before_any_run(evaluated, tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(E, "score_suites", lambda *a, **k: calls.append(1))
    readme = tmp_path / "README.md"
    rep = ["--report", str(tmp_path / "docs" / "AGENTS.md")]
    for text in ("# no markers\n", f"{R.README_START}\nonly the start\n", f"{R.README_END}\n{R.README_START}\n"):
        readme.write_text(text)
        assert E.main([str(evaluated["runs"][0]), "--readme", str(readme), *rep, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "agents-table" in err and len(err.strip().splitlines()) == 1
        assert readme.read_text() == text
    assert E.main([str(evaluated["runs"][0]), "--readme", str(tmp_path / "nope.md"), *rep, "--out",
                   str(tmp_path / "o")]) == 2
    assert "--readme file not found" in capsys.readouterr().err
    with pytest.raises(ValueError, match="agents-table"):
        R.write_readme_block(readme, "| x |")
    # the README's table is every suite's and links the report: --readme needs --report and all suites
    readme.write_text(README_TEXT)
    assert E.main([str(evaluated["runs"][0]), "--readme", str(readme), "--out", str(tmp_path / "o")]) == 2
    assert "--readme needs --report" in capsys.readouterr().err
    assert E.main([str(evaluated["runs"][0]), "--readme", str(readme), *rep, "--suites", "paper",
                   "--out", str(tmp_path / "o")]) == 2
    assert "this run leaves out generalization, robust" in capsys.readouterr().err
    assert readme.read_text() == README_TEXT
    (tmp_path / "taken").write_text("x")  # a folder that is a file: the message names the option that gave it
    assert E.main([str(evaluated["runs"][0]), "--report", str(tmp_path / "taken" / "AGENTS.md"), "--out",
                   str(tmp_path / "o")]) == 2
    assert "is a file; give a directory with --report (its folder)" in capsys.readouterr().err
    (tmp_path / "a_folder").mkdir()  # a --report that is a folder crashed after the whole evaluation
    assert E.main([str(evaluated["runs"][0]), "--report", str(tmp_path / "a_folder"), "--out", str(tmp_path / "o")]) == 2
    assert "--report " in (err := capsys.readouterr().err) and "is a folder; give the path of a file" in err
    assert calls == [] and not (tmp_path / "o").exists()


# ---------------------------------------------------------------------------- bad input, before any run
TUNED_WIDE = str(Path(__file__).resolve().parents[1] / "baselines" / "data" / "tuned_robust_wide.json")


def test_bad_input_is_one_line_and_exit_2_before_any_run(evaluated, tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(E, "score_suites", lambda *a, **k: calls.append(1))
    good = str(evaluated["runs"][0] / "model.zip")
    # a 6-action (gains-only) model whose record says gains+filter; a model observing 5 features
    lying = tmp_path / "lying"
    lying.mkdir()
    _ppo(action_set="gains").save(lying / "model.zip")
    (lying / "config.json").write_text(json.dumps({"config": {"algo": "ppo", "seed": 0, "law": "pdilc",
                                                              "env_kwargs": {"action_set": "gains+filter"}}}))
    odd = tmp_path / "odd"
    odd.mkdir()
    box = gym.spaces.Box(-1, 1, (5,), np.float32)
    sb3.PPO("MlpPolicy", _ObsEnv(box), n_steps=8, batch_size=8, device="cpu").save(odd / "model.zip")
    notzip = tmp_path / "x.zip"
    notzip.write_text("not a zip")
    cases = [
        ([str(tmp_path / "missing" / "model.zip")], "model file not found"),
        ([str(tmp_path)], "model file not found"),  # a directory without model.zip
        ([str(notzip)], "is not a Stable-Baselines3 model .zip"),
        ([str(lying)], "its record says action_set='gains+filter' but its action shape (6,)"),
        ([str(odd)], "observes a space of shape (5,), the environment (law 'pdilc', action_set 'gains+filter') in (27,)"),
        ([good, "--suites", "generalization", "everything"], "unknown suite(s) ['everything']; valid: paper"),
        ([good, "--baselines", "tuned"], "unknown baseline(s) ['tuned']"),
        ([good, "--contours-limit", "0"], "--contours-limit must be a positive integer"),
        ([good, "--workers", "0"], "--workers must be a positive integer"),
        ([good, "--workers", "100000"], "--workers must be an integer from 1 to"),  # a fork pool started them all
        ([good, "--trials", "0"], "--trials must be a positive integer"),
        ([good, "--seeds", "x"], "is not an integer"),
        ([good, "--seeds", "0-24", "3"], "seed 3 given more than once"),
        ([good, "--robust-seeds", "1", "1"], "robust seed 1 given more than once"),
        ([good, "--baselines", "pid-only", "pid-only"], "baseline pid-only given more than once"),
        ([good, "--trials", "100001"], "--trials must be an integer from 1 to 100000"),
        ([good, "--baselines", "pid-only", "--tuned", TUNED_WIDE], "add tuned-robust to --baselines or drop the file"),
        ([good, good], "a model is given twice"),
        ([good, "--env-kwarg", "action_set=gains"], "set by the suite or the model"),
        # the suites' stage: the report described the suite's and the targets PASSed on an easier one
        ([good, "--env-kwarg", "plant_perturbation=0"], "--env-kwarg plant_perturbation=... changes the suites' stage"),
        ([good, "--env-kwarg", "divergence_factor=1000"], "or their divergence rule, on which the targets are judged"),
        ([good, "--ray-address", "auto"], "--ray-address needs --ray"),
    ]
    for argv, message in cases:
        assert E.main(argv + ["--out", str(tmp_path / "out"), "--no-progress"]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
        assert message in err, (message, err)
    assert calls == [] and not (tmp_path / "out").exists()


class _ObsEnv(gym.Env):
    """An env with the PDILC gains+filter action space and another observation space."""

    def __init__(self, obs_space):
        self.observation_space = obs_space
        self.action_space = gym.spaces.Box(-1, 1, (8,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(self.observation_space.shape, np.float32), {}

    def step(self, action):
        return np.zeros(self.observation_space.shape, np.float32), 0.0, True, False, {}


# ---------------------------------------------------------------------------- layouts and grouping
def test_old_layout_still_works(tmp_path):
    """<name>.zip with <name>.json beside it (the former trainer's output) is read and scored."""
    _ppo(seed=3).save(tmp_path / "legacy.zip")
    (tmp_path / "legacy.json").write_text(json.dumps({"name": "legacy", "config": {"algo": "ppo", "seed": 3},
                                                      "command": "python -m pdilc_gym.agents.train --name legacy",
                                                      "training": {"timesteps_done": 99, "wall_s": 3.0}}))
    run = RU.resolve_run(str(tmp_path / "legacy.zip"))
    assert (run.layout, run.name, run.seed, run.algo, run.law) == ("file", "legacy", 3, "ppo", "pdilc")
    out = tmp_path / "eval"
    assert E.main([str(tmp_path / "legacy.zip"), "--suites", "paper", "--trials", "1", "--baselines", "pid-only",
                   "--out", str(out), "--report", str(tmp_path / "AGENTS.md"), "--no-progress"]) == 0
    result = json.loads((out / "agents_eval.json").read_text())
    assert result["agents"][0]["runs"][0]["layout"] == "file"
    text = (tmp_path / "AGENTS.md").read_text()
    assert "| PPO | legacy | ppo | 3 | 99 | 3.00 | 33.00 |" in text
    assert "python -m pdilc_gym.agents.train --name legacy" in text


def test_best_model_reads_the_runs_record(evaluated):
    run = evaluated["runs"][1]
    (run / "best").mkdir()
    _ppo(seed=1).save(run / "best" / "model.zip")
    r = RU.resolve_run(str(run / "best" / "model.zip"))
    assert r.record_path == str(run / "config.json") and r.seed == 1 and r.name == "ppo_s1/best"


def _run(algo, seed, setting="PDILCBench-v0", name=None, variant="{}"):
    return RU.ModelRun(path=f"{name or algo}_{seed}/model.zip", name=name or f"{algo}_s{seed}", record={},
                       record_path=None, layout="run", algo=algo, seed=seed, law="pdilc", setting=setting,
                       variant=variant, obs_shape=(27,), action_shape=(8,))


def test_models_are_grouped_by_algo_and_setting_with_their_seeds():
    agents = RU.group_agents([_run("ppo", 2), _run("sac", 0), _run("ppo", 0), _run("ppo", 1)])
    assert [(a.label, a.seeds) for a in agents] == [("PPO", [0, 1, 2]), ("SAC", [0])]
    agents = RU.group_agents([_run("ppo", 0), _run("ppo", 1, setting="other")])
    assert [a.label for a in agents] == ["PPO (PDILCBench-v0)", "PPO (other)"]
    agents = RU.group_agents([_run("ppo", 0), _run("ppo", 1, variant='{"noise_std_um": 1.0}'), _run("ppo", 2)])
    assert [(a.label, a.seeds) for a in agents] == [("PPO", [0, 2]), ("PPO variant 2", [1])]
    with pytest.raises(ValueError, match="given twice"):
        RU.group_agents([_run("ppo", 0, name="same"), _run("ppo", 1, name="same")])


def test_scorer_picks_the_action_set_from_the_models_shape(tmp_path):
    _ppo().save(tmp_path / "m8.zip")
    assert S.model_action_sets(str(tmp_path / "m8.zip"), {}) == {"ccilc": "gains", "pdilc": "gains+filter",
                                                                 "tdilc": "gains+filter"}
    assert S.model_action_sets(str(tmp_path / "m8.zip"), {"action_set": "gains"}) == {"ccilc": "gains"}
    doc = S.score([str(tmp_path / "m8.zip")], ["sector"], ["pdilc"], [0], 1, reference=False)
    (rec,) = doc["records"]
    assert rec["status"] == "ok" and rec["env_spec_kwargs"]["action_set"] == "gains+filter"


# ---------------------------------------------------------------------------- targets on synthetic numbers
def _rows(agent_median, n_runs=200, n_diverged=0, tr=1.2, tf=10.0, n_episodes=None):
    return [{"kind": "agent", "agent": "PPO", "policy": "PPO", "median_um": agent_median, "n_runs": n_runs,
             "n_diverged": n_diverged, "n_episodes": n_runs if n_episodes is None else n_episodes},
            {"kind": "baseline", "agent": None, "policy": "tuned-robust", "median_um": tr},
            {"kind": "baseline", "agent": None, "policy": "tuned-fixed", "median_um": tf}]


def _targets(gen, rob, paper, trials=20, law="pdilc"):
    res = A.evaluate_targets({"generalization": gen, "robust": rob}, paper, ["PPO"], trials, law)
    return {(t["suite"], t["key"]): t["status"] for t in res}, res


def test_targets_pass_and_miss_on_known_numbers():
    paper = {"PPO": {"sector": {"median_um": 1.5}, "parabola": {"median_um": 2.0}}}
    st, res = _targets(_rows(0.6), _rows(0.5, tr=2.0, tf=20.0), paper)
    # 0.6 <= 0.5 x 1.2 (boundary, inclusive) and <= 0.1 x 10; 0 divergences in 200 episodes; paper 1.5 and 2.0 <= 2
    assert set(st.values()) == {"PASS"}
    t = next(x for x in res if (x["suite"], x["key"]) == ("generalization", "vs_tuned_robust"))
    assert t["bound"] == pytest.approx(0.6) and t["value"] == 0.6
    paper = {"PPO": {"sector": {"median_um": 2.01}, "parabola": {"median_um": math.inf}}}
    st, _ = _targets(_rows(0.61), _rows(0.9, n_diverged=1, tf=5.0), paper)
    assert st[("generalization", "vs_tuned_robust")] == "MISS" and st[("generalization", "vs_tuned_fixed")] == "PASS"
    assert st[("robust", "vs_tuned_robust")] == "MISS" and st[("robust", "vs_tuned_fixed")] == "MISS"
    assert st[("robust", "divergences")] == "MISS" and st[("generalization", "divergences")] == "PASS"
    assert st[("paper", "paper_sector")] == "MISS" and st[("paper", "paper_parabola")] == "MISS"


def test_targets_not_measured_when_they_cannot_be():
    st, res = _targets(_rows(0.1, n_runs=99), [], None)
    assert st[("generalization", "divergences")] == "not measured"  # fewer than 100 episodes
    assert st[("generalization", "vs_tuned_robust")] == "not measured"  # a median of 99 episodes neither
    assert _targets(_rows(0.1, n_runs=100), [], None)[0][("generalization", "vs_tuned_robust")] == "PASS"
    assert st[("robust", "vs_tuned_robust")] == "not measured"  # suite not run
    assert st[("paper", "paper_sector")] == "not measured"
    st, _ = _targets(_rows(0.1, tr=None), _rows(None), {"PPO": {"sector": {"median_um": 1.0}}}, trials=2)
    assert st[("generalization", "vs_tuned_robust")] == "not measured"  # baseline missing
    assert st[("robust", "vs_tuned_robust")] == "MISS"  # every run diverged: no median
    assert st[("paper", "paper_sector")] == "not measured"  # 2 trials, not 20
    assert st[("paper", "paper_parabola")] == "not measured"  # not scored
    # 600 runs of 3 training seeds x 25 evaluation seeds on 8 contours of a noise-free stage: 8 episodes
    st, res = _targets(_rows(0.1, n_runs=600, n_episodes=8), [], None)
    assert st[("generalization", "divergences")] == st[("generalization", "vs_tuned_robust")] == "not measured"
    notes = {t["key"]: t["note"] for t in res if t["suite"] == "generalization"}
    assert notes["divergences"] == "only 8 distinct episodes (600 runs over the training seeds)"
    assert notes["vs_tuned_robust"] == "only 8 distinct episodes"


def _rec(policy, contour, final, diverged=False, kind="model"):
    curve = [100.0, 10.0, final] if not diverged else [100.0, 2000.0]
    return {"policy": policy, "kind": kind, "contour": contour, "law": "pdilc", "seed": 0, "status": "ok",
            "diverged": diverged, "contour_rms_um": curve, "final_rms_um": None if diverged else final}


def test_suite_rows_median_over_seeds_and_family_losses():
    contours = ["test/smooth/000", "test/smooth/001", "test/arcs/000"]
    finals = {"a0": [1.0, 2.0, 9.0], "a1": [3.0, 4.0, 5.0], "tuned-robust": [2.0, 2.0, 4.0], "tuned-fixed": [50.0] * 3}
    recs = [_rec(p, c, v, kind="baseline" if p.startswith("tuned") else "model")
            for p, vals in finals.items() for c, v in zip(contours, vals)]
    recs.append(_rec("a1", "test/arcs/001", None, diverged=True))
    doc = {"records": recs, "suite_summary": S.suite_summary(recs), "config": {"contours": contours + ["test/arcs/001"]}}
    agent = RU.Agent("PPO", "ppo", "x", [_run("ppo", 0, name="a0"), _run("ppo", 1, name="a1")])
    agent.runs[0].path, agent.runs[1].path = "a0", "a1"
    rows = A.suite_rows(doc, [agent], ["tuned-robust", "tuned-fixed"], "pdilc")
    ag = rows[0]
    # a diverged run ranks above every finished one (suites.final_stats): a1's median is that of 3, 4, 5 and it, 4.5
    assert ag["kind"] == "agent" and ag["median_um"] == pytest.approx(np.median([2.0, 4.5]))  # seeds' medians 2, 4.5
    assert ag["spread"]["median_um"] == [2.0, 4.5] and ag["n_diverged"] == 1 and ag["n_runs"] == 7
    assert ag["n_episodes"] == 4  # the two seeds ran the same contours: 4 episodes, not 7
    assert ag["spread"]["worst_um"] == [9.0, math.inf]  # a1's worst is its diverged run (the report: "diverged")
    assert ag["tt99_reached"] == 1 and ag["tt99"] == 2.0  # 99 % of 100 µm: only a0's 1.0 µm run, in trial 2
    assert ag["vs_tuned_robust"] == pytest.approx(3.25 / 2.0) and ag["vs_tuned_fixed"] == pytest.approx(3.25 / 50.0)
    fams = {f["family"]: f for f in A.family_breakdown(doc, agent, "pdilc")}
    assert fams["smooth"]["median_um"] == pytest.approx(np.median([1.5, 3.5])) and fams["smooth"]["ref_median_um"] == 2.0
    # arcs: a0's 9.0, a1's median of 5.0 and its diverged run falls on the diverged run: no median, no ratio
    assert fams["arcs"]["median_um"] == math.inf and fams["arcs"]["ratio"] is None
    loss = A.contour_losses(doc, agent, "pdilc")
    # per contour, median over seeds: smooth/000 2.0 (= 2.0, not worse), smooth/001 3.0 > 2.0, arcs/000 7.0 > 4.0
    assert loss["n_worse"] == 2 and loss["worst_ratio"][0]["contour"] == "test/arcs/000"
    s = {"families": {"PPO": list(fams.values())}, "losses": {"PPO": loss},
         "curves": A.mean_curves(doc, [agent], ["tuned-robust"], "pdilc")}
    # trial 1: seed a1's mean includes its diverged run (2000 µm); trial 2 too, held at its last RMS (the mean of
    # the survivors, 4.0, read as if it had converged): medians of 4.0 and (3 + 4 + 5 + 2000) / 4 vs 8 / 3
    assert s["curves"]["PPO"]["curve"][2] == pytest.approx(np.median([4.0, 2012.0 / 4]))
    (line,) = R.loss_summary(s)
    assert ("in 2 of 2 families: smooth (2.50 vs 2.00 µm, x1.250); arcs (its median is a diverged run); "
            "mean RMS above tuned-robust's in trials 1, 2; final RMS above tuned-robust's in 2 of 3 episodes.") in line


def test_hyperparameters_from_the_zoo_yaml_when_the_record_has_none(tmp_path):
    pytest.importorskip("yaml")
    (tmp_path / "ppo.yml").write_text("PDILCBench-v0:\n  policy: MlpPolicy\n  n_steps: 320\n  learning_rate: 0.0005\n")
    run = _run("ppo", 0)
    run.record = {"config": {"env_id": "PDILCBench-v0", "hyperparams_file": str(tmp_path / "ppo.yml")}}
    text = "\n".join(R._section_hyperparams([RU.Agent("PPO", "ppo", "x", [run])]))
    assert f"### PPO (from `{tmp_path / 'ppo.yml'}`)" in text
    assert '| `policy` | `"MlpPolicy"` |' in text and "| `n_steps` | `320` |" in text


def test_ray_workers_and_seeds_pass_through_to_the_scorer(monkeypatch):
    calls = []

    def fake_score(policies, contours, laws, seeds, trials, env_options, **kw):
        calls.append(dict(policies=policies, contours=contours, laws=laws, seeds=seeds, trials=trials,
                          env_options=env_options, **kw))
        return {"records": [], "config": {"contours": contours}}

    monkeypatch.setattr(S, "score", fake_score)
    docs = E.score_suites([_run("ppo", 0)], ["robust", "paper"], ["tuned-robust"], "pdilc", [0], 3, ray=True,
                          ray_address="auto", trust_model=True, contours_limit=4, robust_seeds=[0, 1, 2])
    assert list(docs) == ["robust", "paper"] and docs["robust"]["suite_summary"] == []
    rob, pap = calls
    assert rob["ray"] is True and rob["ray_address"] == "auto" and rob["trust_model"] is True
    assert rob["suite"] == "robust" and rob["seeds"] == [0, 1, 2] and pap["seeds"] == [0]
    assert rob["policies"] == ["ppo_0/model.zip", "tuned-robust"] and rob["laws"] == ["pdilc"] and rob["trials"] == 3
    assert rob["env_options"] == S.ROBUST_OPTIONS and pap["env_options"] == {}
    assert len(rob["contours"]) == 4 and rob["contours"][0] == "sector"  # round-robin: paper family first
    assert "quick run: 4 of the suite's 202 contours" in docs["robust"]["suite_notes"][0]


def test_training_env_options_and_a_stricter_training_cliff_are_stated():
    runs = [_run("ppo", s) for s in (0, 1)]
    for r in runs:
        r.record = {"env_id": "PDILCBench-v1", "config": {"env_kwargs": {"gain_ranges": "wide", "divergence_factor": 7.0}},
                    "env_spec_kwargs": {"divergence_factor": 7.0, "gain_ranges": "wide"}}
    text = "\n".join(R._training_env_lines([RU.Agent("PPO", "ppo", "x", runs)]))
    assert "* PPO: trained on `PDILCBench-v1` with `divergence_factor=7.0`, `gain_ranges=wide`." in text
    runs[1].record["env_spec_kwargs"]["contour"] = "random:arcs"  # the contour the env drew from, named
    text = "\n".join(R._training_env_lines([RU.Agent("PPO", "ppo", "x", runs)]))
    assert "* PPO: trained on `PDILCBench-v1` (contour `random:arcs`) with `divergence_factor=7.0`" in text
    del runs[1].record["env_spec_kwargs"]["contour"]
    assert "diverged above 7 x trial 0's RMS" in text and "scoring rule's 10 x" in text
    assert "started from" not in text
    runs[0].record["trained_agent"] = {"path": "runs/x/best/model.zip", "sha256": "ab" * 32, "timesteps": 325120}
    text = "\n".join(R._training_env_lines([RU.Agent("PPO", "ppo", "x", runs)]))
    assert "ppo_s0 started from `runs/x/best/model.zip` (sha256 abababababab, 325120 steps of its own" in text
    runs[1].record = {"env_id": "PDILCBench-v1", "config": {"env_kwargs": {}}, "env_spec_kwargs": {"divergence_factor": 10.0}}
    runs = runs[1:]
    text = "\n".join(R._training_env_lines([RU.Agent("PPO", "ppo", "x", runs)]))
    assert "with its defaults." in text and "stricter" not in text


def test_an_earlier_runs_suites_in_out_are_named_as_such(evaluated, tmp_path, capsys):
    """Evaluating on fewer suites into an --out that holds an earlier run's: the others stay (they are not this
    run's to delete) and a note names them beside an agents_eval.json that lists this run's only."""
    import shutil

    out = tmp_path / "eval"
    shutil.copytree(evaluated["out"], out)
    capsys.readouterr()
    argv = [str(evaluated["runs"][0]), "--suites", "paper", "--trials", "2", "--baselines", "tuned-fixed", "--out", str(out),
            "--no-progress"]
    assert E.main(argv) == 0
    err = capsys.readouterr().err
    assert f"note: {out / 'generalization'}/, {out / 'robust'}/ hold an earlier run's scores: this run scored paper" in err
    assert list(json.loads((out / "agents_eval.json").read_text())["suites"]) == ["paper"]


def test_robust_seeds_without_the_robust_suite_are_refused(evaluated, capsys):
    """They were accepted and ran nothing (a new-user trial)."""
    argv = [str(evaluated["runs"][0]), "--suites", "paper", "--robust-seeds", "1", "2", "--out", "unused", "--no-progress"]
    assert E.main(argv) == 2
    assert "--robust-seeds are the robust suite's seeds, and --suites paper does not run it" in capsys.readouterr().err


def test_a_diverged_episode_holds_its_last_rms_in_the_mean_curve():
    """The suite curves averaged the survivors only after a divergence: a baseline's mean fell as if the diverged
    episode had converged (a figures review)."""
    from pdilc_gym.agents.analysis import mean_curve_um as _mean_curve  # the scorer's, which the agents' curves call

    recs = [dict(status="ok", diverged=False, contour_rms_um=[10.0, 5.0, 2.0]),
            dict(status="ok", diverged=True, contour_rms_um=[10.0, 200.0]),
            dict(status="failed", diverged=False, contour_rms_um=[1.0])]
    assert _mean_curve(recs) == [10.0, 102.5, 101.0]


def test_the_training_steps_axis_is_readable():
    """agents_training.png's ticks ran together as 100000125000150000175000200000 (a figures review)."""
    from pdilc_gym.agents import figures as F

    fig = F._figure((6.0, 3.2))
    ax = fig.subplots()
    ax.plot([100_000, 200_000], [1.0, 2.0])
    F._steps_axis(ax)
    fig.canvas.draw()
    lo, hi = ax.get_xlim()
    shown = [t.get_text() for t, v in zip(ax.get_xticklabels(), ax.get_xticks()) if lo <= v <= hi]
    assert 3 <= len(shown) <= 7 and all(len(t) <= 5 and t.endswith("k") for t in shown), shown
