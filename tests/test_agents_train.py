"""pdilc_gym.agents.train on the benchmark setting: every algorithm trains without NaN, checkpoints and
``--resume`` (step count, weights, VecNormalize statistics), the validation evaluation (never the test
split, the same episodes each time), the zoo YAML files, and bad options refused before any work.

Tiny budgets: 2 envs, 3-trial episodes, a few hundred steps per training.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import pickle

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from pdilc_gym.agents import hparams as H  # noqa: E402
from pdilc_gym.agents import runs as R  # noqa: E402
from pdilc_gym.agents import train as T  # noqa: E402
from pdilc_gym.agents.callbacks import ValidationEval  # noqa: E402
from pdilc_gym.envs import BENCH_KWARGS  # noqa: E402

pytestmark = pytest.mark.rl

TINY = ["--n-envs", "2", "--max-trials", "3", "--eval-episodes", "2", "--no-progress"]
#: Per-algorithm overrides that make a few hundred steps do some updates.
TINY_HP = {
    "ppo": ["--hp", "n_steps=30", "--hp", "batch_size=30", "--hp", "n_epochs=2"],
    "sac": ["--hp", "learning_starts=30", "--hp", "buffer_size=1000", "--hp", "batch_size=32"],
    "td3": ["--hp", "learning_starts=30", "--hp", "buffer_size=1000", "--hp", "batch_size=32"],
    "tqc": ["--hp", "learning_starts=30", "--hp", "buffer_size=1000", "--hp", "batch_size=32"],
}


def _train(tmp_path, algo, *extra, steps=120, name=None):
    argv = ["--algo", algo, "--timesteps", str(steps), "--out", str(tmp_path), *TINY, *TINY_HP.get(algo, []), *extra]
    if name:
        argv += ["--name", name]
    assert T.main(argv) == 0
    return tmp_path / (name or f"{algo}_pdilc_bench_v2_s0")


def _params(model):
    return {k: v.detach().cpu().numpy().copy() for k, v in model.policy.state_dict().items()}


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3", "tqc"])
def test_each_algorithm_trains_on_the_benchmark_without_nan(tmp_path, algo):
    if algo not in H.available_algos():
        pytest.skip("sb3-contrib is not installed")
    run = _train(tmp_path, algo, "--eval-freq", "60", "--checkpoint-freq", "0", steps=120)
    doc = json.loads((run / "config.json").read_text())
    assert doc["env_id"] == "PDILCBench-v2" and doc["algo"] == algo
    assert doc["env_spec_kwargs"]["gain_ranges"] == "wide"  # the default env: the wide gain ranges
    assert doc["env_spec_kwargs"]["contour"] == "random" and doc["env_spec_kwargs"]["plant_perturbation"] == 0.2
    assert doc["env_spec_kwargs"]["action_set"] == "gains+filter" and doc["env_spec_kwargs"]["noise_std_um"] == 0.5
    assert doc["training"]["timesteps_done"] >= 120
    model = H.algo_class(algo).load(str(run / "model.zip"), device="cpu")
    params = _params(model)
    assert params and all(np.isfinite(v).all() for v in params.values())
    obs = np.random.default_rng(0).normal(size=(5,) + model.observation_space.shape).astype(np.float32)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (5, 8) and np.isfinite(action).all()
    ev = doc["training"]["eval_curve"]
    assert ev and ev[-1]["timesteps"] == doc["training"]["timesteps_done"]
    assert all(r["median_final_rms_um"] is None or r["median_final_rms_um"] > 0 for r in ev)
    assert (run / "best" / "model.zip").is_file() == (doc["best"] is not None)


def test_checkpoints_resume_and_vecnormalize(tmp_path, capsys):
    """A normalizing PPO run checkpoints at 120 and 240; resuming from 240 continues the step count,
    starts from the checkpoint's weights and VecNormalize statistics, and keeps the earlier curves."""
    from stable_baselines3 import PPO

    common = ["--eval-freq", "120", "--checkpoint-freq", "120", "--normalize"]
    run = _train(tmp_path, "ppo", *common, steps=240)
    assert R.checkpoint_steps(run) == [120, 240]
    for step in (120, 240):
        files = {p.name for p in (run / "checkpoints" / str(step)).iterdir()}
        assert {"model.zip", "vecnormalize.pkl", "config.json"} <= files
    first = json.loads((run / "config.json").read_text())
    assert first["vecnormalize"] == "vecnormalize.pkl" and first["hyperparams"]["normalize"]["norm_obs"] is True
    stats = {s: pickle.loads((run / "checkpoints" / str(s) / "vecnormalize.pkl").read_bytes()) for s in (120, 240)}
    assert stats[240].obs_rms.count > stats[120].obs_rms.count > 1  # saved as it was at each step
    ckpt_params = _params(PPO.load(str(run / "checkpoints" / "240" / "model.zip"), device="cpu"))

    cfg = T.TrainConfig(timesteps=360, out=str(tmp_path), resume=True, n_envs=2, max_trials=3,
                        hyperparams={"n_steps": 30, "batch_size": 30, "n_epochs": 2}, normalize=True).resolved()
    venv = T.make_vec(cfg)
    model, vecnorm, _ = T._build_model(cfg, cfg.hyperparams_used(), venv, {})
    assert model.num_timesteps == 240
    resumed = _params(model)
    assert all(np.array_equal(resumed[k], ckpt_params[k]) for k in ckpt_params)
    assert np.array_equal(vecnorm.obs_rms.mean, stats[240].obs_rms.mean)
    assert np.array_equal(vecnorm.obs_rms.var, stats[240].obs_rms.var) and vecnorm.obs_rms.count == stats[240].obs_rms.count
    assert np.array_equal(vecnorm.ret_rms.var, stats[240].ret_rms.var) and vecnorm.training
    venv.close()

    capsys.readouterr()
    assert T.main(["--out", str(tmp_path), "--resume", "--timesteps", "360", "--max-trials", "4"]) == 2
    err = capsys.readouterr().err
    assert "was trained with max_trials=3 (now 4), n_envs=2 (now 8)" in err and not R.checkpoint_steps(run)[-1] > 240
    # another --seed into the run's own name: the record said 3 while the model's first steps had seed 0
    argv = ["--algo", "ppo", "--timesteps", "360", "--out", str(tmp_path), *TINY, *TINY_HP.get("ppo", []), *common]
    assert T.main(argv + ["--resume", "--seed", "3", "--name", run.name]) == 2
    assert "was trained with seed=0 (now 3)" in capsys.readouterr().err and R.checkpoint_steps(run)[-1] == 240
    _train(tmp_path, "ppo", *common, "--resume", steps=360)
    doc = json.loads((run / "config.json").read_text())
    assert doc["training"]["timesteps_done"] == 360  # 240 + 120 new steps
    (res,) = doc["training"]["resumed_from"]
    assert res["step"] == 240 and res["params_sha256"] == R.params_sha256(PPO.load(
        str(run / "checkpoints" / "240" / "model.zip"), device="cpu"))
    assert [r["timesteps"] for r in doc["training"]["eval_curve"]] == [120, 240, 360]
    assert R.checkpoint_steps(run) == [120, 240, 360]
    final = pickle.loads((run / "vecnormalize.pkl").read_bytes())
    assert final.obs_rms.count > stats[240].obs_rms.count
    model = PPO.load(str(run / "model.zip"), device="cpu")
    assert model.num_timesteps == 360


def test_ctrl_c_saves_the_model_and_its_record(tmp_path, monkeypatch, capsys):
    """As rl-zoo: Ctrl-C during learn() keeps what was learned (it printed a traceback and saved nothing at the
    run's top); the record says interrupted, the exit code is 130, and the model is scored like any other."""
    from stable_baselines3 import PPO

    real_learn = PPO.learn

    def learn_then_interrupt(self, total_timesteps, callback=None, **kwargs):
        real_learn(self, 60, callback=callback, **kwargs)  # two rollouts of 30, then Ctrl-C
        raise KeyboardInterrupt

    monkeypatch.setattr(PPO, "learn", learn_then_interrupt)
    argv = ["--algo", "ppo", "--timesteps", "600", "--out", str(tmp_path), *TINY, *TINY_HP["ppo"], "--name", "cut",
            "--checkpoint-freq", "30"]
    assert T.main(argv) == 130
    err = capsys.readouterr().err
    doc = json.loads((tmp_path / "cut" / "config.json").read_text())
    assert doc["training"]["interrupted"] is True and doc["training"]["timesteps_done"] == 60
    steps = R.checkpoint_steps(tmp_path / "cut")
    assert "cut: interrupted at 60 steps: saved" in err
    assert (f"--resume continues from the last checkpoint ({steps[-1]} steps)" if steps
            else "no checkpoint to --resume from") in err
    model = PPO.load(tmp_path / "cut" / "model.zip", device="cpu")
    assert model.num_timesteps == 60


def test_sigterm_saves_as_ctrl_c_does_and_in_the_set_up_leaves_nothing(tmp_path, monkeypatch, capsys):
    """SIGTERM killed agents.train: exit 143, no model or record (ROBUSTNESS promises that it saves first)."""
    import os
    import signal

    from stable_baselines3 import PPO

    real_learn = PPO.learn

    def learn_then_sigterm(self, total_timesteps, callback=None, **kwargs):
        real_learn(self, 60, callback=callback, **kwargs)
        os.kill(os.getpid(), signal.SIGTERM)  # as `kill <pid>`: handled at the next bytecode
        real_learn(self, 600, callback=callback, **kwargs)

    monkeypatch.setattr(PPO, "learn", learn_then_sigterm)
    argv = ["--algo", "ppo", "--timesteps", "600", "--out", str(tmp_path), *TINY, *TINY_HP["ppo"], "--name", "term"]
    assert T.main(argv) == 130
    assert "term: interrupted at 60 steps: saved" in capsys.readouterr().err
    doc = json.loads((tmp_path / "term" / "config.json").read_text())
    assert doc["training"]["interrupted"] is True and doc["training"]["timesteps_done"] == 60
    assert PPO.load(tmp_path / "term" / "model.zip", device="cpu").num_timesteps == 60
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # restored after the run

    def sigterm_in_set_up(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        raise AssertionError("not reached")

    monkeypatch.setattr(T, "make_vec", sigterm_in_set_up)
    assert T.main(argv[:-1] + ["early"]) == 130
    assert capsys.readouterr().err.strip() == "interrupted: early: stopped in its set-up, before any training step: nothing saved"
    assert not (tmp_path / "early").exists()  # no empty run folder


def test_off_policy_checkpoint_keeps_the_replay_buffer_of_the_latest_only(tmp_path):
    from stable_baselines3 import SAC

    run = _train(tmp_path, "sac", "--eval-freq", "0", "--checkpoint-freq", "60", steps=120)
    assert R.checkpoint_steps(run) == [60, 120]
    assert not (run / "checkpoints" / "60" / "replay_buffer.pkl").exists()
    model = SAC.load(str(run / "checkpoints" / "120" / "model.zip"), device="cpu")
    model.load_replay_buffer(str(run / "checkpoints" / "120" / "replay_buffer.pkl"))
    assert model.replay_buffer.size() * 2 == 120  # 2 envs x 60 steps each
    _train(tmp_path, "sac", "--eval-freq", "0", "--checkpoint-freq", "60", "--resume", steps=180)
    doc = json.loads((run / "config.json").read_text())
    assert doc["training"]["timesteps_done"] == 180 and doc["training"]["resumed_from"][0]["step"] == 120


class _ZeroPolicy:
    def predict(self, obs, deterministic=True):
        assert deterministic
        return np.zeros((len(obs), 8), dtype=np.float32), None


def test_validation_eval_draws_validation_contours_the_same_each_time():


    ev = ValidationEval({**BENCH_KWARGS, "max_trials": 2}, n_episodes=4, seed=1000)
    assert ev.env_kwargs["contour_split"] == "validation" and ev.env_kwargs["plant_perturbation"] == 0.2
    a, b = ev.run(_ZeroPolicy()), ev.run(_ZeroPolicy())
    assert all(c.startswith("validation/") for c in a["contours"]) and len(set(a["contours"])) > 1
    assert a == b  # the same seeds, episodes and results every time
    finals = np.asarray(a["final_rms_um"])
    assert a["median_final_rms_um"] == float(np.median(finals)) and np.isfinite(finals).all() and (finals > 0).all()
    ev.close()


def test_a_training_run_validates_on_validation_contours_only(tmp_path, capsys):
    run = _train(tmp_path, "ppo", "--eval-freq", "60", "--checkpoint-freq", "60", "--eval-episodes", "3",
                 "--tensorboard", str(tmp_path / "tb"), steps=60)
    doc = json.loads((run / "config.json").read_text())
    val = doc["validation"]
    assert val["split"] == "validation" and len(val["contours"]) == 3
    assert all(c.startswith("validation/") for c in val["contours"])
    assert all(not c.startswith("test/") for c in val["contours"])
    # the best model is the one evaluated, its config says so
    best = json.loads((run / "best" / "config.json").read_text())
    assert best["best"]["median_final_rms_um"] == doc["training"]["eval_curve"][-1]["median_final_rms_um"]
    # at the end of the run the best model's record is the run's final one, plus which step the weights are from
    assert best["snapshot"] == {"model": "best", "timesteps": doc["best"]["timesteps"]}
    assert best["training"] == doc["training"] and best["commands"] == doc["commands"]
    tr = doc["training"]
    assert tr["steps_per_s"] == pytest.approx(tr["timesteps_done"] / tr["wall_s"], rel=0.02)  # over the whole run
    capsys.readouterr()
    assert T.main(["--out", str(tmp_path), "--resume", "--timesteps", "60", *TINY]) == 2  # nothing left to train
    assert "is at 60 steps already" in capsys.readouterr().err
    try:
        from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    except ImportError:
        return
    (events,) = (tmp_path / "tb").iterdir()
    acc = EventAccumulator(str(events))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"eval/median_final_rms_um", "eval/diverged_fraction", "pdilc/train_diverged_fraction"} <= tags
    (last,) = acc.Scalars("eval/median_final_rms_um")
    assert last.step == 60 and last.value == pytest.approx(doc["training"]["eval_curve"][-1]["median_final_rms_um"])


@pytest.mark.parametrize("argv, message", [
    (["--algo", "dqn"], "invalid algo 'dqn'; valid: ppo, sac, td3"),
    (["--env", "PDILCBench-v0", "--contour", "sector"], "--contour is for PDILCStage-v0"),
    (["--env-kwarg", "contour_split=test"], "contour_split must be 'train'"),
    (["--env-kwarg", 'contour="test/smooth/001"'], "training never sees the test split: contour 'test/smooth/001'"),
    (["--env-kwarg", 'contour="validation/arcs/003"'], "training never sees the validation split"),
    # any spelling make_contour reads: the exact-name check let these train on the held-out contours
    (["--env-kwarg", 'contour="TEST/smooth/007"'], "training never sees the test split: contour 'TEST/smooth/007'"),
    (["--env-kwarg", 'contour=" test/smooth/007"'], "training never sees the test split"),
    (["--env-kwarg", 'contour="Validation/arcs_x/001"'], "training never sees the validation split"),
    (["--hp", "learning_rat=1"], "unknown PPO hyper-parameter(s) ['learning_rat']"),
    (["--hp", "policy_kwargs=__import__('os').getcwd()"], "policy_kwargs: only literals"),
    (["--hyperparams-file", "missing.yml"], "hyper-parameter file not found"),
    (["--resume"], "--resume: no checkpoint under"),
    # env options the envs refuse when built: a 38-line traceback after the set-up began
    (["--env-kwarg", "contour=circle"], "the env cannot be built with these options: contour 'circle' is not usable"),
    (["--env-kwarg", "q_cutoff_hz=1e-9"], "the env cannot be built with these options: q_filter='butter', q_order=3"),
    (["--seeds", "0", "0"], "--seeds must differ"),
    (["--env", "PDILCStage-v0", "--contour", "sector", "--final-eval", "--eval-seeds", "0", "0"],
     "eval seed 0 given more than once"),  # the final evaluation refused it after training
    (["--eval-seeds", "5", "6"], "--eval-seeds are the seeds of --final-eval: give --final-eval too"),  # ignored before
    (["--env", "PDILCStage-v0", "--contour", "sector", "--final-eval", "--max-trials", "100001"],
     "max_trials (--final-eval scores them) must be an integer from 1 to 100000"),
    (["--final-eval"], "--final-eval scores PDILCStage-v0 runs"),
    (["--vec-env", "dummy"], "is for PDILCStage-v0"),
    (["--eval-episodes", "0"], "eval_episodes must be an integer >= 1"),
    (["--n-envs", "1_6"], "--n-envs: invalid int value: '1_6'"),  # int() read it as 16
    (["--n-envs", "100000"], "n_envs must be at most 4096 with vec_env='batched'"),
    (["--env", "PDILCStage-v0", "--contour", "sector", "--vec-env", "subproc", "--n-envs", "100000"],
     "n_envs must be at most"),  # as many processes
    (["--time-budget-s", "3_600"], "--time-budget-s: '3_600' is not a number"),  # float() read it as 3600
    (["--hp", "learning_rate=abc"], "--hp: learning_rate must be a finite number, got 'abc' (PPO's default: 0.0003)"),
    (["--hp", "n_steps=2.5"], "--hp: n_steps must be an integer, got 2.5 (PPO's default: 2048)"),
    (["--hp", "gamma=NaN"], "--hp: gamma must be a finite number, got nan"),
    (["--hp", "normalize_advantage=1"], "--hp: normalize_advantage must be true or false, got 1"),
    (["--algo", "sac", "--hp", "train_freq=\"x\""],
     "--hp: train_freq must be an integer or [frequency, 'step' or 'episode'], got 'x' (SAC's default: 1)"),
])
def test_bad_options_exit_2_with_one_line_before_any_work(argv, message, tmp_path, capsys):
    try:
        code = T.main(argv + ["--out", str(tmp_path / "out")])
    except SystemExit as exc:  # argparse's own checks (the parser prints one line too)
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2
    assert message in err and err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()  # nothing trained, nothing written


def test_unbuildable_env_options_leave_the_run_that_overwrite_would_replace(tmp_path, capsys):
    (tmp_path / "out" / "keep").mkdir(parents=True)
    (tmp_path / "out" / "keep" / "config.json").write_text("{}")
    argv = ["--out", str(tmp_path / "out"), "--name", "keep", "--overwrite", "--env-kwarg", "contour=circle", *TINY]
    assert T.main(argv) == 2
    assert "the env cannot be built" in capsys.readouterr().err
    assert (tmp_path / "out" / "keep" / "config.json").read_text() == "{}"  # the old run is still there


def test_hyperparameter_kinds_come_from_the_constructor_annotations():
    kinds = H.constructor_kinds("ppo")
    assert kinds["n_steps"] == {"int"} and kinds["learning_rate"] == {"int", "float"}
    assert kinds["normalize_advantage"] == {"bool"} and kinds["target_kl"] == {"int", "float", "null"}
    assert "policy_kwargs" not in kinds and "rollout_buffer_class" not in kinds  # dicts and classes: not checked here
    sac = H.constructor_kinds("sac")
    assert sac["ent_coef"] == {"int", "float", "str"} and sac["train_freq"] == {"int", "pair"}
    hp = H.merge_overrides(H.load_hyperparams("sac", "PDILCBench-v1"),
                           {"train_freq": [2, "episode"], "ent_coef": "auto_0.1"}, "sac")
    assert H.sb3_kwargs(hp, n_actions=3)["train_freq"] == (2, "episode")  # SB3 takes a tuple, as zoo gives it


def test_a_failed_set_up_leaves_no_empty_run_directory(tmp_path, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("set-up failed")

    monkeypatch.setattr(T, "_build_model", boom)
    out = tmp_path / "new" / "agents"
    cfg = T.TrainConfig(out=str(out), timesteps=60, n_envs=2, max_trials=3, eval_freq=0, checkpoint_freq=0)
    with pytest.raises(RuntimeError, match="set-up failed"):
        T.train(cfg)
    assert list(tmp_path.iterdir()) == []  # the run directory and the folders made for it are gone
    (tmp_path / "keep").mkdir()  # a folder that was there before stays
    with pytest.raises(RuntimeError, match="set-up failed"):
        T.train(dataclasses.replace(cfg, out=str(tmp_path / "keep")))
    assert [p.name for p in tmp_path.iterdir()] == ["keep"] and list((tmp_path / "keep").iterdir()) == []


def test_ppo_says_it_trains_whole_rollouts(tmp_path, capsys):
    run = _train(tmp_path, "ppo", "--eval-freq", "0", "--checkpoint-freq", "0", steps=100)  # rollout 2 x 30
    err = capsys.readouterr().err
    assert ("note: ppo_pdilc_bench_v2_s0: PPO trains whole rollouts of n_envs x n_steps = 2 x 30 = 60 steps: "
            "100 steps requested, 120 trained") in err
    assert json.loads((run / "config.json").read_text())["training"]["timesteps_done"] == 120


def test_ars_says_it_trains_whole_iterations(tmp_path, capsys):
    """ARS trained 2,472 steps of 64 requested without a word (a new-user trial)."""
    pytest.importorskip("sb3_contrib")
    run = _train(tmp_path, "ars", "--eval-freq", "0", "--checkpoint-freq", "0", steps=16)
    err = capsys.readouterr().err
    assert "ARS trains whole iterations of 2 x n_delta = " in err and "16 steps requested, at least one iteration" in err
    assert json.loads((run / "config.json").read_text())["training"]["timesteps_done"] > 16


def test_help_shows_the_defaults_of_the_frequencies_and_the_time_budget():
    text = " ".join(T._parser().format_help().split())
    assert "steps between validation evaluations (default 10,000; 0: none)" in text
    assert "steps between checkpoints (default 50,000; 0: none)" in text
    assert "wall-clock cap of each run's training [s] (default 3,600 s)" in text


def test_an_existing_run_needs_resume_or_overwrite(tmp_path, capsys):
    (tmp_path / "ppo_pdilc_bench_v2_s0").mkdir()
    (tmp_path / "ppo_pdilc_bench_v2_s0" / "config.json").write_text("{}")
    assert T.main(["--out", str(tmp_path)]) == 2
    assert "exists; use --resume to continue it or --overwrite" in capsys.readouterr().err


def test_several_seeds_one_run_each(tmp_path):
    assert T.main(["--seeds", "0", "1", "--timesteps", "60", "--out", str(tmp_path), "--name", "x", "--eval-freq", "0",
                   "--checkpoint-freq", "0", *TINY, *TINY_HP["ppo"]]) == 0
    docs = {s: json.loads((tmp_path / f"x_s{s}" / "config.json").read_text()) for s in (0, 1)}
    assert [docs[s]["config"]["seed"] for s in (0, 1)] == [0, 1]
    p0 = _params(H.algo_class("ppo").load(str(tmp_path / "x_s0" / "model.zip"), device="cpu"))
    p1 = _params(H.algo_class("ppo").load(str(tmp_path / "x_s1" / "model.zip"), device="cpu"))
    assert any(not np.array_equal(p0[k], p1[k]) for k in p0)  # different seeds, different models


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_yaml_files_parse_and_their_keys_are_constructor_arguments(algo):
    import yaml

    raw = yaml.safe_load(H.default_hyperparams_file(algo).read_text())
    assert set(raw) == {"PDILCBench-v0", "PDILCBench-v1", "PDILCBench-v2", "PDILCStage-v0"}
    assert raw["PDILCBench-v2"] == raw["PDILCBench-v1"] == raw["PDILCBench-v0"]  # the ranges and observation differ only
    params = set(inspect.signature(H.algo_class(algo).__init__).parameters)
    for env_id, entry in raw.items():
        assert entry["policy"] == "MlpPolicy" and isinstance(entry["policy_kwargs"], str)
        for key in entry:
            assert key in params or key in H.ZOO_KEYS, (algo, env_id, key)
        hp = H.load_hyperparams(algo, env_id)
        assert hp["policy_kwargs"]["net_arch"] == [64, 64]
        assert hp["gamma"] == (1.0 if algo == "ppo" else 0.99)
        json.dumps(hp)  # plain data: what the model and config.json keep
    bench = H.load_hyperparams(algo, "PDILCBench-v0")
    if algo == "ppo":
        assert (bench["n_envs"], bench["n_steps"], bench["batch_size"], bench["learning_rate"]) == (8, 160, 160, 3e-4)
        assert bench["policy_kwargs"]["log_std_init"] == -0.5 and bench["normalize"] is False
    else:
        assert (bench["buffer_size"], bench["learning_starts"]) == (100_000, 1000)


def test_zoo_strings_are_parsed_without_eval(tmp_path):
    marker = tmp_path / "ran"
    for text in (f"open({str(marker)!r}, 'w')", "dict(a=__import__('os'))", "dict(**x)", "nn.Module", "lambda: 1"):
        with pytest.raises(ValueError, match="only literals"):
            H.parse_zoo_string(text)
    assert not marker.exists()
    assert H.parse_zoo_string("dict(net_arch=dict(pi=[8], vf=[8]), activation_fn=nn.ReLU, ortho_init=False)") == {
        "net_arch": {"pi": [8], "vf": [8]}, "activation_fn": "nn.ReLU", "ortho_init": False}
    kw = H.sb3_kwargs({"policy_kwargs": {"activation_fn": "nn.ReLU"}, "n_envs": 2, "noise_type": "normal",
                       "noise_std": 0.2}, n_actions=3)
    import torch

    assert kw["policy_kwargs"]["activation_fn"] is torch.nn.ReLU and "n_envs" not in kw
    assert np.allclose(kw["action_noise"]._sigma, 0.2) and kw["action_noise"]._sigma.shape == (3,)


#: Run in a fresh interpreter: importing rl_zoo3 monkeypatches Gymnasium's TimeLimit for the whole process.
ZOO_CHECK = """
import argparse, sys
import numpy as np
from rl_zoo3.exp_manager import ExperimentManager
from pdilc_gym.agents import hparams as H
from pdilc_gym.agents.vec_env import BatchedPDILCVecEnv
from pdilc_gym.envs import BENCH_KWARGS

out = sys.argv[1]
for algo in ("ppo", "sac", "td3"):
    em = ExperimentManager(argparse.Namespace(gym_packages=["pdilc_gym"]), algo, "PDILCBench-v0", f"{out}/{algo}",
                           eval_freq=-1, config=str(H.default_hyperparams_file(algo)), device="cpu", verbose=0, seed=0)
    hp, saved = em.read_hyperparameters()
    hp = em._preprocess_hyperparams(hp)[0]
    ours = H.load_hyperparams(algo, "PDILCBench-v0")
    assert hp["policy_kwargs"] == ours["policy_kwargs"] and hp["gamma"] == ours["gamma"], (hp, ours)
    assert em.n_envs == ours["n_envs"] and hp["policy"] == "MlpPolicy"
    hp = em._preprocess_action_noise(hp, saved, BatchedPDILCVecEnv(1, seed=0, **BENCH_KWARGS))
    if algo == "td3":
        assert np.allclose(hp["action_noise"]._sigma, ours["noise_std"] * np.ones(8))
    else:
        assert "action_noise" not in hp
em = ExperimentManager(argparse.Namespace(gym_packages=["pdilc_gym"]), "ppo", "PDILCBench-v0", f"{out}/run",
                       n_timesteps=64, eval_freq=-1, config=str(H.default_hyperparams_file("ppo")), device="cpu",
                       verbose=0, seed=0, hyperparams={"n_envs": 2, "n_steps": 32, "batch_size": 32, "n_epochs": 1},
                       env_kwargs={"max_trials": 3}, log_interval=-1)
model, _ = em.setup_experiment()
em.learn(model)
assert model.num_timesteps == 64, model.num_timesteps
assert all(np.isfinite(v.numpy()).all() for v in model.policy.state_dict().values())
print("zoo ok")
"""


def test_zoo_reads_the_same_yaml(tmp_path):
    """rl_zoo3's own hyper-parameter reading and preprocessing of each file, and a short PPO run."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("rl_zoo3") is None:
        pytest.skip("rl_zoo3 is not installed (the zoo extra)")
    proc = subprocess.run([sys.executable, "-c", ZOO_CHECK, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.strip().endswith("zoo ok")


def test_resume_with_another_validation_set_starts_the_best_afresh(tmp_path):
    """The best score of 2 validation episodes is not comparable with one of 3: after such a resume the
    next evaluation sets the best model, and the change is recorded."""
    run = _train(tmp_path, "ppo", "--eval-freq", "120", "--checkpoint-freq", "120", steps=120)
    first = json.loads((run / "config.json").read_text())
    assert first["best"]["timesteps"] == 120
    _train(tmp_path, "ppo", "--eval-freq", "120", "--checkpoint-freq", "120", "--resume", "--eval-episodes", "3",
           steps=240)
    doc = json.loads((run / "config.json").read_text())
    first_cmd, resume_cmd = doc["commands"]  # every command of the run, in order
    assert first_cmd == first["command"] and "--resume" in resume_cmd and resume_cmd == doc["command"]
    assert doc["hyperparams_file"] == "agents/hyperparams/ppo.yml"  # repository-relative
    (change,) = doc["training"]["validation_changed"]
    assert change == {"step": 120, "before": {"eval_episodes": 2, "eval_seed": 1000}}
    assert doc["best"]["timesteps"] == 240  # set by the first evaluation on the new set, whatever its score
    last = doc["training"]["eval_curve"][-1]
    assert last["timesteps"] == 240 and len(last["final_rms_um"]) == 3
    assert doc["best"]["median_final_rms_um"] == last["median_final_rms_um"]


def test_the_best_model_has_the_fewest_validation_divergences_then_the_lowest_median(tmp_path, monkeypatch):
    """A lower median bought with a diverged validation episode does not replace the best model."""
    from types import SimpleNamespace

    from pdilc_gym.agents import callbacks as C

    saved = []
    monkeypatch.setattr(C, "save_bundle", lambda folder, model, vecnorm, doc: saved.append(model.num_timesteps))
    results = iter([
        {"median_final_rms_um": 0.9, "diverged_fraction": 0.0},    # first: best
        {"median_final_rms_um": 0.5, "diverged_fraction": 0.25},   # lower median, one divergence: not best
        {"median_final_rms_um": 0.8, "diverged_fraction": 0.0},    # better without divergence: best
        {"median_final_rms_um": math.inf, "diverged_fraction": 0.75},
    ])
    evaluator = SimpleNamespace(run=lambda model, vecnorm: {**next(results), "final_rms_um": [], "contours": []})
    log = {"curve": [], "eval_curve": [], "episodes": 0, "stopped_by_budget": False, "best": None, "checkpoints": []}
    opts = dict(name="t", n_envs=1, max_trials=2, eval_freq=1, checkpoint_freq=0, time_budget_s=10.0, timesteps=4,
                progress=False, replay_buffer=False)
    cb = C.make_callback(opts, log, tmp_path, None, evaluator, lambda: {})
    logger = SimpleNamespace(record=lambda *a, **k: None, dump=lambda *a, **k: None)
    cb.model = SimpleNamespace(num_timesteps=0, logger=logger)
    for step in (1, 2, 3, 4):
        cb.model.num_timesteps = step
        cb.evaluate()
    assert saved == [1, 3]
    assert log["best"] == {"timesteps": 3, "median_final_rms_um": 0.8, "diverged_fraction": 0.0}
    assert C.VALIDATION_METRIC.startswith("fewest diverged")


def test_trained_agent_starts_from_the_models_weights_in_another_env_setting(tmp_path, capsys):
    """--trained-agent (rl-zoo's -i): a new run starts from the model's weights (loaded without unpickling)
    with its step count at 0, on an env whose divergence options differ; the record keeps the source's
    commands first and its sha256; bad combinations are refused before any work."""
    import hashlib

    from stable_baselines3 import PPO

    src = _train(tmp_path / "a", "ppo", "--eval-freq", "0", "--checkpoint-freq", "0", steps=60)
    src_zip = src / "model.zip"
    start = {}

    def grab(self, *a, **k):  # the weights the fine-tune's learn() starts from
        start.setdefault("params", _params(self))
        return orig(self, *a, **k)

    orig = PPO.learn
    PPO.learn = grab
    try:
        argv = ["--algo", "ppo", "--timesteps", "60", "--out", str(tmp_path / "b"), *TINY, "--eval-freq", "0",
                "--checkpoint-freq", "0", "--trained-agent", str(tmp_path / "a" / "ppo_pdilc_bench_v2_s{seed}" / "model.zip"),
                "--env-kwarg", "divergence_factor=7", "--env-kwarg", "divergence_penalty=20"]
        assert T.main(argv) == 0
        run = tmp_path / "b" / "ppo_pdilc_bench_v2_s0"
    finally:
        PPO.learn = orig
    source = PPO.load(src_zip, device="cpu")
    want = _params(source)
    assert start["params"].keys() == want.keys() and all(np.array_equal(start["params"][k], want[k]) for k in want)
    doc = json.loads((run / "config.json").read_text())
    src_doc = json.loads((src / "config.json").read_text())
    assert doc["trained_agent"]["sha256"] == hashlib.sha256(src_zip.read_bytes()).hexdigest()
    assert doc["trained_agent"]["timesteps"] == src_doc["training"]["timesteps_done"]
    assert doc["commands"] == [*src_doc["commands"], doc["command"]] and "--trained-agent" in doc["command"]
    assert doc["training"]["timesteps_done"] == 60  # this run's steps, counted from 0
    assert doc["env_spec_kwargs"]["divergence_factor"] == 7.0 and doc["env_spec_kwargs"]["divergence_penalty"] == 20.0
    assert doc["hyperparams"]["n_steps"] == src_doc["hyperparams"]["n_steps"] == 30  # the model's own
    capsys.readouterr()
    bad = [
        (["--trained-agent", str(src_zip), "--resume"], "--trained-agent starts a new run"),
        (["--trained-agent", str(src_zip), "--hp", "n_epochs=3"], "drop --hp / --normalize"),
        (["--trained-agent", str(tmp_path / "nope.zip")], "no model file"),
        (["--trained-agent", str(src_zip), "--algo", "sac"], "is a ppo model; give --algo ppo"),
        (["--trained-agent", str(src_zip), "--env", "PDILCBench-v0"], "gain"),
    ]
    for extra, message in bad:
        argv = ["--algo", "ppo", *[a for a in extra if a != "--algo" and a != "sac"], "--timesteps", "60",
                "--out", str(tmp_path / "c"), *TINY]
        if "--algo" in extra:
            argv[1] = "sac"
        assert T.main(argv) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (extra, err)
        assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())


def test_a_resumed_run_logs_into_its_own_tensorboard_folder(tmp_path):
    """SB3 resumed into the highest <name>_N of the TensorBoard folder: another run of the same name written there in
    between received the resumed run's curves (a workflow trial)."""
    pytest.importorskip("tensorboard")
    tb = tmp_path / "tb"
    common = ["--checkpoint-freq", "60", "--eval-freq", "0", "--tensorboard", str(tb)]
    a = _train(tmp_path / "a", "ppo", *common, steps=60)
    _train(tmp_path / "b", "ppo", *common, steps=60)  # the same run name: SB3's next folder, _2
    mine, other = tb / f"{a.name}_1", tb / f"{a.name}_2"
    assert json.loads((a / "config.json").read_text())["training"]["tensorboard_dir"] == str(mine)
    before = {d: len(list(d.iterdir())) for d in (mine, other)}
    _train(tmp_path / "a", "ppo", *common, "--resume", steps=120)
    assert len(list(mine.iterdir())) == before[mine] + 1 and len(list(other.iterdir())) == before[other]
    assert json.loads((a / "config.json").read_text())["training"]["tensorboard_dir"] == str(mine)


def test_a_damaged_checkpoint_or_trained_agent_is_one_error_line(tmp_path, capsys):
    """--resume of a damaged checkpoint and -i of a damaged model ended in SB3's traceback ('wasn't a zip-file')."""
    import zipfile

    run = _train(tmp_path / "a", "ppo", "--checkpoint-freq", "60", "--eval-freq", "0", steps=60)
    ckpt = run / "checkpoints" / "60" / "model.zip"
    blob = bytearray(ckpt.read_bytes())
    with zipfile.ZipFile(ckpt) as zf:
        info = zf.getinfo("policy.pth")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 40
    blob[start:start + 64] = bytes(64)
    ckpt.write_bytes(bytes(blob))
    capsys.readouterr()
    argv = ["--algo", "ppo", "--timesteps", "120", *TINY, *TINY_HP.get("ppo", []), "--eval-freq", "0"]
    assert T.main(argv + ["--out", str(tmp_path / "a"), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "is damaged: its entry policy.pth fails the zip's CRC check" in err
    plain = ["--algo", "ppo", "--timesteps", "120", *TINY, "--eval-freq", "0"]  # -i keeps the model's own --hp
    assert T.main(plain + ["--out", str(tmp_path / "b"), "--trained-agent", str(ckpt)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "is damaged" in err and len(err.strip().splitlines()) == 1


def test_a_trained_agent_the_safe_loader_cannot_rebuild_is_refused_before_overwrite_removes_the_run(tmp_path, capsys):
    """--overwrite --trained-agent with a model whose learning rate is a function deleted the existing run, then
    failed with a traceback advising a --trust-model the trainer does not have (a new-user trial): refused first,
    in one line, the run kept."""
    from stable_baselines3 import PPO

    kept = _train(tmp_path, "ppo", "--eval-freq", "0", "--checkpoint-freq", "0", steps=60)
    before = sorted(p.name for p in kept.iterdir())
    import gymnasium as gym

    env = gym.make("PDILCBench-v2", max_trials=3)
    PPO("MlpPolicy", env, n_steps=16, batch_size=16, learning_rate=lambda progress: 1e-3 * progress).save(tmp_path / "odd.zip")
    env.close()
    capsys.readouterr()
    argv = ["--algo", "ppo", "--timesteps", "60", "--out", str(tmp_path), *TINY, "--eval-freq", "0", "--checkpoint-freq",
            "0", "--overwrite", "--trained-agent", str(tmp_path / "odd.zip")]
    assert T.main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --trained-agent: model ") and "its learning_rate" in err and err.count("\n") == 1
    assert "--trust-model" not in err.replace("it has no --trust-model", "") and "Traceback" not in err
    assert sorted(p.name for p in kept.iterdir()) == before


def test_validation_ends_episodes_by_the_scorers_divergence_rule():
    """ValidationEval kept a training run's divergence_factor (e.g. 5), so "fewest diverged validation episodes"
    was judged by another rule than every score's 10x (a benchmark-study trial): validation uses the default rule."""
    from pdilc_gym.divergence import DIVERGENCE_FACTOR

    ev = ValidationEval({**BENCH_KWARGS, "max_trials": 2, "divergence_factor": 5.0, "divergence_penalty": 3.0},
                        n_episodes=2, seed=1000)
    try:
        assert "divergence_factor" not in ev.env_kwargs and "divergence_penalty" not in ev.env_kwargs
        assert ev.venv.config.divergence_factor == DIVERGENCE_FACTOR == 10.0
    finally:
        ev.close()
