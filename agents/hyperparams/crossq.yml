# CrossQ (sb3-contrib): SAC without target networks, batch-normalized critics.
# rl-baselines3-zoo format: read by `python -m pdilc_gym.agents.train --algo crossq` and by
# `python -m rl_zoo3.train --algo crossq --env PDILCBench-v2 --gym-packages pdilc_gym -conf <this file>`.
# Untuned starting values.
PDILCBench-v0: &bench
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: !!float 1e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_delay: 3
  policy_kwargs: "dict(net_arch=[64, 64])"

# PDILCBench-v1 (the wide gain ranges): the same settings.
PDILCBench-v1: *bench

# PDILCBench-v2 (v1 with trial 0's axis RMS observed): the same settings.
PDILCBench-v2: *bench

PDILCStage-v0:
  n_envs: 4
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: !!float 1e-3
  buffer_size: 50000
  learning_starts: 400
  batch_size: 256
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_delay: 3
  policy_kwargs: "dict(net_arch=[64, 64])"
