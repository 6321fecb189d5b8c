"""pdilc_gym.agents.train / pdilc_gym.agents.evaluate: a tiny PPO run end to end, the wrappers, and clear errors for bad
arguments.

The whole module runs in well under a minute (one 128-step PPO training on 4-trial episodes).
"""

import json
import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

import pdilc_gym  # noqa: F401
from pdilc_gym.agents import evaluate as E
from pdilc_gym.agents import train as T


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """One tiny PPO training on PDILCStage-v0 (128 steps, 2 envs, 4-trial episodes), with its final evaluation."""
    out = tmp_path_factory.mktemp("agents")
    argv = ["--algo", "ppo", "--contour", "sector", "--law", "pdilc", "--timesteps", "128", "--seed", "0",
            "--n-envs", "2", "--max-trials", "4", "--hp", "n_steps=32", "--hp", "batch_size=32",
            "--eval-freq", "64", "--eval-episodes", "2", "--final-eval", "--eval-seeds", "0", "--out", str(out),
            "--name", "tiny", "--no-progress"]
    assert T.main(argv) == 0
    return out / "tiny" / "model.zip"


def test_train_writes_model_and_json(tiny_model):
    assert tiny_model.is_file()
    doc = json.loads(tiny_model.with_suffix(".json").read_text())
    assert doc == json.loads((tiny_model.parent / "config.json").read_text())
    assert doc["schema"] == T.SCHEMA_ID and doc["env_id"] == "PDILCStage-v0"
    assert doc["config"]["algo"] == "ppo" and doc["config"]["max_trials"] == 4
    assert doc["hyperparams"]["gamma"] == 1.0 and doc["hyperparams"]["n_steps"] == 32
    assert doc["training"]["timesteps_done"] >= 128
    assert doc["training"]["wall_s"] > 0
    assert doc["training"]["eval_curve"] and doc["training"]["eval_curve"][-1]["timesteps"] >= 128
    ev = doc["eval"]
    assert ev["seeds"] == [0] and ev["trials"] == 4
    policies = {r["policy"] for r in ev["results"]}
    assert {"tiny", "paper-pdilc", "tuned-fixed", "pid-only"} <= policies
    agent = next(r for r in ev["results"] if r["policy"] == "tiny")
    assert agent["kind"] == "model" and math.isfinite(agent["final_rms_um_mean"])
    assert len(agent["per_seed"][0]["contour_rms_um"]) == 5  # trial 0 .. 4
    gains = agent["gains_per_trial"]["0"]
    assert len(gains) == 4 and all(len(g) == 6 for g in gains)
    comp = ev["comparison"][0]
    assert comp["model"] == "tiny" and comp["paper_final_rms_um_mean"] is not None


def test_model_loads_and_scores_like_the_scorer(tiny_model):
    """The zip loads back in SB3, and the scorer scores it (as a path) with finite RMS values."""
    from stable_baselines3 import PPO

    from pdilc_gym.baselines import score as S

    model = PPO.load(str(tiny_model), device="cpu")
    env = gym.make("PDILCStage-v0", contour="sector", law="pdilc", max_trials=4)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(np.clip(action, -1, 1).astype(np.float32))

    doc = S.score([str(tiny_model)], ["sector"], ["pdilc"], [0], 4, reference=False)
    (rec,) = [r for r in doc["records"] if r["policy"] == str(tiny_model)]
    assert rec["status"] == "ok", rec["error"]
    assert len(rec["contour_rms_um"]) == 5 and all(math.isfinite(v) for v in rec["contour_rms_um"])
    assert math.isfinite(rec["final_rms_um"])


def test_evaluate_cli(tiny_model, tmp_path, capsys):
    out = tmp_path / "eval"
    report = tmp_path / "docs" / "AGENTS.md"
    assert E.main([str(tiny_model), "--suites", "paper", "--seeds", "0", "--trials", "4", "--baselines", "paper-pdilc",
                   "pid-only", "--out", str(out), "--report", str(report), "--no-progress"]) == 0
    result = json.loads((out / "agents_eval.json").read_text())
    summary = result["suites"]["paper"]
    assert result["trials"] == 4 and summary["contours"] == ["sector", "parabola"]  # the paper suite
    seed = next(r for r in summary["rows"] if r["kind"] == "seed" and r["path"] == str(tiny_model))
    assert seed["name"] == "tiny" and seed["n_runs"] == 2 and math.isfinite(seed["median_um"])
    doc = json.loads((out / "paper" / "scores.json").read_text())
    recs = [r for r in doc["records"] if r["policy"] == str(tiny_model)]
    assert len(recs) == 2 and all(len(r["contour_rms_um"]) == 5 and all(math.isfinite(v) for v in r["contour_rms_um"])
                                  for r in recs)
    text = report.read_text()
    assert "| **PPO** (median of 1 seed(s))" in text and "python -m pdilc_gym.agents.evaluate" in text
    assert (report.parent / "figures" / "agents_curves_paper.png").is_file()


def test_mixed_contour_draw_reproduces_and_alternates():
    env = T.make_env("mixed", "pdilc", max_trials=2)
    first = [env.reset(seed=s)[1]["contour"] for s in range(12)]
    again = [env.reset(seed=s)[1]["contour"] for s in range(12)]
    assert first == again and set(first) == {"sector", "parabola"}
    env.reset(seed=0)
    unseeded = {env.reset()[1]["contour"] for _ in range(12)}
    assert unseeded == {"sector", "parabola"}
    assert env.reset(seed=0, options={"contour": "parabola"})[1]["contour"] == "parabola"


def test_end_of_run_is_a_termination():
    a = np.zeros(6, dtype=np.float32)
    for env in (T.make_env("sector", "pdilc", max_trials=2),  # the env's own default
                T.EndOfRunTermination(T.make_env("sector", "pdilc", max_trials=2, env_kwargs={"end_of_run": "truncate"}))):
        env.reset(seed=0)
        assert env.step(a)[2:4] == (False, False)
        assert env.step(a)[2:4] == (True, False)


def test_agents_modules_import_without_cycles():
    """Issue 8: wrappers and the JSON format are leaves; train -> vec_env, evaluate; no function-local imports."""
    import ast
    from pathlib import Path

    root = Path(T.__file__).parent
    graph = {}
    for name in ("train", "vec_env", "evaluate", "wrappers", "jsonfmt"):
        tree = ast.parse((root / f"{name}.py").read_text())
        top, local = set(), set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("agents."):
                (top if node.col_offset == 0 else local).add(node.module.split(".")[1])
        graph[name] = top
        assert not local, f"agents/{name}.py imports {sorted(local)} inside functions"
    assert graph["wrappers"] == set() and graph["jsonfmt"] == set()

    def reaches(a, b, seen=()):
        return any(n == b or (n not in seen and reaches(n, b, seen + (n,))) for n in graph.get(a, ()))

    assert not any(reaches(m, m) for m in graph), graph


@pytest.mark.parametrize("argv, message", [
    (["--timesteps", "0"], "timesteps must be an integer >= 1"),
    (["--n-envs", "0"], "n_envs must be"),
    (["--hp", "learning_rat=1e-3"], "unknown PPO hyper-parameter(s) ['learning_rat']"),
    (["--env-kwarg", "noise=1"], "got an unexpected keyword argument 'noise'"),
    (["--env-kwarg", "law=ccilc"], "set law with its own option"),
    (["--time-budget-s", "-1"], "time_budget_s must be a positive"),
    (["--name", "a/b"], "name must be a plain file stem"),
])
def test_train_bad_args(argv, message, capsys, tmp_path):
    assert T.main(argv + ["--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing trained, nothing written


@pytest.mark.parametrize("argv", [["--algo", "dqn"], ["--contour", "circle"], ["--law", "ilc"], ["--timesteps", "x"]])
def test_train_bad_choices_exit_by_argparse(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        T.main(argv)
    assert exc.value.code == 2
    assert "invalid" in capsys.readouterr().err


def test_evaluate_bad_args(tiny_model, tmp_path, capsys):
    assert E.main([str(tmp_path / "missing.zip"), "--out", str(tmp_path)]) == 2
    assert "model file not found" in capsys.readouterr().err
    assert E.main([str(tiny_model.with_suffix(".json")), "--out", str(tmp_path)]) == 2
    assert "is not a model .zip" in capsys.readouterr().err
    assert E.main([str(tiny_model), "--suites", "nowhere", "--out", str(tmp_path)]) == 2
    assert "unknown suite(s) ['nowhere']" in capsys.readouterr().err
    assert E.main([str(tiny_model), "--baselines", "paper", "--out", str(tmp_path)]) == 2
    assert "unknown baseline(s) ['paper']" in capsys.readouterr().err
    assert E.main([str(tiny_model), "--seeds", "x", "--out", str(tmp_path)]) == 2
    assert "is not an integer" in capsys.readouterr().err


def test_train_config_validate_and_hyperparams(tmp_path):
    cfg = T.TrainConfig(contour="mixed", out=str(tmp_path)).validate()
    assert cfg.run_name == "ppo_pdilc_mixed_s0" and cfg.env == "PDILCStage-v0"  # --contour: the paper contours
    assert T.TrainConfig(out=str(tmp_path)).validate().run_name == "ppo_pdilc_bench_v2_s0"  # default: the benchmark
    assert T.TrainConfig(env_id="PDILCBench-v0", out=str(tmp_path)).validate().run_name == "ppo_pdilc_bench_s0"
    assert T.eval_contours("mixed") == ("sector", "parabola")
    hp = T.hyperparams("ppo", {"policy_kwargs": {"net_arch": [8]}})
    assert hp["policy_kwargs"] == {"net_arch": [8], "log_std_init": -0.5}
    assert T.hyperparams("ppo")["policy_kwargs"]["net_arch"] == [64, 64]  # the file's values untouched
    with pytest.raises(ValueError, match="unknown algo"):
        T.TrainConfig(algo="dqn", out=str(tmp_path)).validate()


def test_evaluate_refuses_a_bad_out_before_any_run(tiny_model, tmp_path, capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(E, "score_suites", lambda *a, **k: calls.append(1))
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for out in (blocker, blocker / "under"):
        assert E.main([str(tiny_model), "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert calls == []  # nothing was scored


def test_evaluate_refuses_another_trial_budget_than_the_models(tiny_model, tmp_path, capsys):
    """The observation's trial_fraction is trial / max_trials: a model trained for 4 trials, scored with 8,
    would see other observations (it ran silently)."""
    assert E.main([str(tiny_model), "--suites", "paper", "--trials", "8", "--out", str(tmp_path / "e"),
                   "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "the model was trained for max_trials=4" in err and "evaluate it with --trials 4" in err
    assert not (tmp_path / "e").exists()


def test_evaluate_exits_non_zero_when_a_run_failed(tiny_model, tmp_path, capsys):
    from pdilc_gym.baselines import policies as P

    class Boom(P.PIDOnlyPolicy):
        name = "boom-test"

        def predict(self, *args, **kwargs):
            raise RuntimeError("boom")

    P.register_policy(Boom)
    try:
        code = E.main([str(tiny_model), "--baselines", "boom-test", "--suites", "paper", "--seeds", "0",
                       "--trials", "4", "--out", str(tmp_path / "eval"), "--no-progress"])
    finally:
        P.POLICIES.pop("boom-test", None)
    err = capsys.readouterr().err
    assert code == 1
    assert "runs failed" in err.strip().splitlines()[-1]
    assert (tmp_path / "eval" / "paper" / "SCORES.md").exists()  # the outputs are still written
