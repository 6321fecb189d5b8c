# ARS (sb3-contrib): augmented random search of a small policy; each candidate plays whole episodes.
# rl-baselines3-zoo format: read by `python -m pdilc_gym.agents.train --algo ars` and by
# `python -m rl_zoo3.train --algo ars --env PDILCBench-v2 --gym-packages pdilc_gym -conf <this file> -params n_envs:1`
# (rl-zoo evaluates ARS's n_envs > 1 in worker processes that never import pdilc_gym, so the id is unknown there).
# Untuned starting values.
PDILCBench-v0: &bench
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: 0.02
  n_delta: 8
  n_top: 4
  delta_std: 0.05
  zero_policy: true
  policy_kwargs: "dict(net_arch=[16])"

# PDILCBench-v1 (the wide gain ranges): the same settings.
PDILCBench-v1: *bench

# PDILCBench-v2 (v1 with trial 0's axis RMS observed): the same settings.
PDILCBench-v2: *bench

PDILCStage-v0:
  n_envs: 4
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: 0.02
  n_delta: 8
  n_top: 4
  delta_std: 0.05
  zero_policy: true
  policy_kwargs: "dict(net_arch=[16])"
