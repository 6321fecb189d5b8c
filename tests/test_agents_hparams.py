"""Hyper-parameter values (``--hp`` and the zoo YAML files) out of their range are refused before any work.

``python -m pdilc_gym.agents.train`` exits 2 with one ``error:`` line naming the key, the value and the
valid range, before an env is built or a file written, instead of an AssertionError / TypeError from
SB3 or torch (some only after a rollout: ``n_epochs=0``). What SB3 accepts stays accepted, and the
packaged YAML files pass. No training here.
"""

from __future__ import annotations

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("torch")

from pdilc_gym.agents import ALGOS, CONTRIB_ALGOS  # noqa: E402
from pdilc_gym.agents import hparams as H  # noqa: E402
from pdilc_gym.agents import train as T  # noqa: E402

pytestmark = pytest.mark.rl

ENV_IDS = ("PDILCBench-v0", "PDILCBench-v1", "PDILCBench-v2", "PDILCStage-v0")


#: Small defaults (``argv`` overrides them): should a value not be refused, the run is short.
SMALL = ["--n-envs", "2", "--timesteps", "1", "--max-trials", "3", "--eval-freq", "0", "--checkpoint-freq", "0",
         "--no-progress"]


def _main(argv, out):
    """``T.main(argv)``'s exit code (argparse's own errors raise SystemExit)."""
    try:
        return T.main([*SMALL, *argv, "--out", str(out)])
    except SystemExit as exc:
        return exc.code


def _skip_without(algo):
    if algo not in H.available_algos():
        pytest.skip(f"{algo} needs sb3-contrib")


@pytest.mark.parametrize("argv, message", [
    # the new user's cases
    (["--algo", "ppo", "--hp", "n_steps=-1", "--timesteps", "64"], "--hp: n_steps must be >= 1, got -1 (PPO's default: 2048)"),
    (["--hp", "batch_size=0"], "--hp: batch_size must be >= 1, got 0"),
    (["--hp", "n_epochs=0"], "--hp: n_epochs must be >= 1, got 0"),
    (["--hp", 'policy_kwargs={"net_arch": "x"}'],
     "--hp: policy_kwargs.net_arch must be a list of layer sizes (integers >= 1) or a dict of such lists with keys "
     "pi and/or vf, got 'x'"),
    # PPO's assertions (ppo.py) and ranges
    (["--hp", "batch_size=1"], "batch_size must be >= 2 when normalize_advantage is true"),
    (["--n-envs", "1", "--hp", "n_steps=1"], "n_steps * n_envs must be > 1 when normalize_advantage is true"),
    (["--hp", "gamma=1.5"], "--hp: gamma must be in [0, 1], got 1.5"),
    (["--hp", "gamma=-0.1"], "--hp: gamma must be in [0, 1], got -0.1"),
    (["--hp", "gae_lambda=-0.1"], "--hp: gae_lambda must be in [0, 1], got -0.1"),
    (["--hp", "clip_range=0"], "--hp: clip_range must be > 0, got 0"),
    (["--hp", "clip_range_vf=-0.2"], "--hp: clip_range_vf must be > 0, got -0.2"),
    (["--hp", "learning_rate=0"], "--hp: learning_rate must be > 0, got 0"),
    (["--hp", "ent_coef=-0.1"], "--hp: ent_coef must be >= 0, got -0.1"),
    (["--hp", "vf_coef=-1"], "--hp: vf_coef must be >= 0, got -1"),
    (["--hp", "max_grad_norm=0"], "--hp: max_grad_norm must be > 0, got 0"),
    (["--hp", "target_kl=0"], "--hp: target_kl must be > 0, got 0"),
    # the off-policy algorithms (off_policy_algorithm.py, sac.py, td3.py)
    (["--algo", "sac", "--hp", "buffer_size=0"], "--hp: buffer_size must be >= 1, got 0"),
    (["--algo", "sac", "--hp", "learning_starts=-1"], "--hp: learning_starts must be >= 0, got -1"),
    (["--algo", "sac", "--hp", "batch_size=0"], "--hp: batch_size must be >= 1, got 0"),
    (["--algo", "sac", "--hp", "train_freq=0"], "--hp: train_freq must be >= 1, got 0"),
    (["--algo", "sac", "--hp", 'train_freq=[0, "step"]'], "--hp: train_freq must be >= 1, got [0, 'step']"),
    (["--algo", "sac", "--hp", 'train_freq=[2, "episode"]'], "train_freq=[2, 'episode'] (in episodes) needs n_envs=1"),
    (["--algo", "sac", "--hp", "tau=0"], "--hp: tau must be in (0, 1], got 0"),
    (["--algo", "sac", "--hp", "tau=1.5"], "--hp: tau must be in (0, 1], got 1.5"),
    (["--algo", "sac", "--hp", 'ent_coef="auto_0"'], "--hp: ent_coef must be a number >= 0, 'auto' or 'auto_<initial"),
    (["--algo", "sac", "--hp", 'ent_coef="x"'], "ent_coef must be a number >= 0, 'auto' or 'auto_<initial value > 0>', got 'x'"),
    (["--algo", "sac", "--hp", 'target_entropy="x"'], "--hp: target_entropy must be a number or 'auto', got 'x'"),
    (["--algo", "sac", "--hp", "target_update_interval=0"], "--hp: target_update_interval must be >= 1, got 0"),
    (["--algo", "td3", "--hp", "policy_delay=0"], "--hp: policy_delay must be >= 1, got 0"),
    (["--algo", "td3", "--hp", "target_policy_noise=-0.1"], "--hp: target_policy_noise must be >= 0, got -0.1"),
    # policy_kwargs (the MlpPolicy's options) and normalize (VecNormalize's)
    (["--hp", "policy_kwargs=dict(net_arch=[64, 0])"], "policy_kwargs.net_arch must be a list of layer sizes"),
    (["--hp", 'policy_kwargs={"net_arch": {"pi": [64], "qf": [64]}}'], "with keys pi and/or vf, got {'pi'"),
    (["--algo", "sac", "--hp", 'policy_kwargs={"net_arch": {"pi": [64]}}'], "with keys pi and qf, got {'pi': [64]}"),
    (["--hp", 'policy_kwargs={"activation_fn": "ReLU"}'], "policy_kwargs.activation_fn must be one of nn.ELU,"),
    (["--hp", 'policy_kwargs={"ortho_init": 1}'], "--hp: policy_kwargs.ortho_init must be true or false, got 1"),
    (["--hp", 'policy_kwargs={"log_std_init": "x"}'], "--hp: policy_kwargs.log_std_init must be a finite number, got 'x'"),
    (["--hp", 'policy_kwargs={"layers": [64]}'], "--hp: unknown policy_kwargs option(s) ['layers'] of PPO's MlpPolicy"),
    (["--hp", 'policy_kwargs={"squash_output": true}'], "policy_kwargs.squash_output=true needs use_sde=true"),
    (["--hp", 'normalize={"norm_obs": 1}'], "--hp: normalize.norm_obs must be true or false, got 1"),
    (["--hp", 'normalize={"clip_obs": 0}'], "--hp: normalize.clip_obs must be > 0, got 0"),
])
def test_bad_hyperparameter_values_exit_2_naming_the_key_before_any_work(argv, message, tmp_path, capsys):
    out = tmp_path / "out"
    assert _main(argv, out) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1, err
    assert message in err, err
    assert not out.exists()  # nothing built, nothing written


@pytest.mark.parametrize("algo, argv, message", [
    ("trpo", ["--hp", "n_critic_updates=0"], "--hp: n_critic_updates must be >= 1, got 0"),
    ("trpo", ["--n-envs", "1", "--hp", "n_steps=1"], "n_steps * n_envs must be > 1 when normalize_advantage is true (TRPO"),
    ("trpo", ["--hp", "target_kl=0"], "--hp: target_kl must be > 0, got 0"),
    ("tqc", ["--hp", 'policy_kwargs={"n_quantiles": 0}'], "--hp: policy_kwargs.n_quantiles must be >= 1, got 0"),
    ("tqc", ["--hp", "top_quantiles_to_drop_per_net=-1"], "--hp: top_quantiles_to_drop_per_net must be >= 0, got -1"),
    ("crossq", ["--hp", "policy_delay=0"], "--hp: policy_delay must be >= 1, got 0"),
    ("ars", ["--hp", "n_delta=0"], "--hp: n_delta must be >= 1, got 0"),
    ("ars", ["--hp", "delta_std=0"], "--hp: delta_std must be > 0, got 0"),
    ("ars", ["--hp", 'policy_kwargs={"net_arch": {"pi": [16]}}'],
     "--hp: policy_kwargs.net_arch must be a list of layer sizes (integers >= 1), got {'pi': [16]}"),
])
def test_bad_contrib_hyperparameter_values_exit_2(algo, argv, message, tmp_path, capsys):
    _skip_without(algo)
    out = tmp_path / "out"
    assert _main(["--algo", algo, *argv], out) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1 and message in err, err
    assert not out.exists()


def test_a_bad_yaml_file_is_refused_the_same_way(tmp_path, capsys):
    good = H.default_hyperparams_file("ppo").read_text()
    bad = tmp_path / "ppo.yml"
    bad.write_text(good.replace("n_epochs: 10", "n_epochs: 0"))
    out = tmp_path / "out"
    assert _main(["--hyperparams-file", str(bad)], out) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1
    assert f"{bad}[PDILCBench-v2]: n_epochs must be >= 1, got 0" in err
    bad.write_text(good.replace('"dict(net_arch=[64, 64], log_std_init=-0.5)"', '"dict(net_arch=\'x\')"'))
    assert _main(["--hyperparams-file", str(bad)], out) == 2
    assert f"{bad}[PDILCBench-v2]: policy_kwargs.net_arch must be a list of layer sizes" in capsys.readouterr().err
    # the file's n_envs x n_steps is checked with the run's n_envs (--n-envs 1 here)
    bad.write_text(good.replace("n_steps: 160", "n_steps: 1"))
    assert _main(["--hyperparams-file", str(bad), "--n-envs", "1"], out) == 2
    assert "n_steps * n_envs must be > 1" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("algo, hp, n_envs", [
    ("ppo", {"n_steps": 30, "batch_size": 7}, 2),  # not a multiple of the rollout: SB3 warns only
    ("ppo", {"n_steps": 30, "batch_size": 500}, 2),  # larger than the rollout: one mini-batch
    ("ppo", {"n_steps": 1, "batch_size": 1, "normalize_advantage": False}, 1),  # ppo.py asserts with normalization only
    ("ppo", {"gamma": 0.0, "gae_lambda": 0.0, "ent_coef": 0.0, "clip_range_vf": None, "target_kl": None}, 2),
    ("ppo", {"policy_kwargs": {"net_arch": {"pi": [32]}, "activation_fn": "nn.ReLU"}}, 2),  # vf defaults to []
    ("ppo", {"policy_kwargs": {"net_arch": [{"pi": [32], "vf": [32]}]}}, 2),  # SB3's old form: a warning
    ("ppo", {"policy_kwargs": {"net_arch": []}}, 2),  # a linear policy
    ("sac", {"gradient_steps": -1, "learning_starts": 0, "ent_coef": "auto_0.5", "target_entropy": -2.0}, 2),
    ("sac", {"gradient_steps": 0}, 2),  # off_policy_algorithm.py: collect without updates
    ("sac", {"gradient_steps": -2}, 2),  # any negative: as many updates as the rollout's steps
    ("sac", {"ent_coef": "0.1", "target_entropy": "-3", "tau": 1.0}, 2),  # SB3 float()s the strings
    ("sac", {"train_freq": [1, "episode"], "policy_kwargs": {"net_arch": {"pi": [32], "qf": [64, 64]}}}, 1),
    ("td3", {"policy_delay": 1, "target_policy_noise": 0.0, "target_noise_clip": 0.0}, 2),
])
def test_what_sb3_accepts_is_accepted(algo, hp, n_envs, tmp_path):
    cfg = T.TrainConfig(algo=algo, hyperparams=hp, n_envs=n_envs, out=str(tmp_path / "out"))
    cfg.validate()
    used = cfg.hyperparams_used()
    assert {k: used[k] for k in hp if k != "policy_kwargs"} == {k: v for k, v in hp.items() if k != "policy_kwargs"}
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("algo", [*ALGOS, *CONTRIB_ALGOS])
def test_the_packaged_yaml_entries_pass_the_value_checks(algo, tmp_path):
    _skip_without(algo)
    for env_id in ENV_IDS:
        hp = H.load_hyperparams(algo, env_id)  # calls check_values
        for n_envs in (hp["n_envs"], 1, 2):
            H.check_values(algo, hp, n_envs=n_envs)
        T.TrainConfig(algo=algo, env_id=env_id, contour="sector" if env_id == T.ENV_ID else None,
                      out=str(tmp_path)).validate()


def test_check_values_is_the_one_place_and_names_the_key():
    with pytest.raises(ValueError, match=r"^x: n_epochs must be >= 1, got 0 \(PPO's default: 10\)$"):
        H.check_values("ppo", {"n_epochs": 0}, where="x")
    with pytest.raises(ValueError, match=r"--hp: batch_size must be >= 1, got 0"):
        H.hyperparams("ppo", {"batch_size": 0})  # the API's hyper-parameters are checked too
    H.check_values("ppo", {"n_steps": 1}, n_envs=2)  # 2 > 1
    with pytest.raises(ValueError, match=r"n_steps=1 with n_envs=1"):
        H.check_values("ppo", {"n_steps": 1}, n_envs=1)
