# SAC hyper-parameters for pdilc-gym, in rl-baselines3-zoo's format (one entry per env id).
# Read by `python -m pdilc_gym.agents.train --algo sac` and by `python -m rl_zoo3.train --algo sac
# --env PDILCBench-v2 --gym-packages pdilc_gym -conf <this file>`. gamma 0.99: SAC's soft values
# add an entropy term per step, which gamma 1 would accumulate undamped.
PDILCBench-v0: &bench
  n_envs: 8
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: !!float 3e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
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
  learning_rate: !!float 3e-4
  buffer_size: 50000
  learning_starts: 400
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: 'auto'
  policy_kwargs: "dict(net_arch=[64, 64])"
