# PPO hyper-parameters for pdilc-gym, in rl-baselines3-zoo's format (one entry per env id).
# Read by `python -m pdilc_gym.agents.train --algo ppo` (default file) and by
# `python -m rl_zoo3.train --algo ppo --env PDILCBench-v2 --gym-packages pdilc_gym -conf <this file>`.
# One step = one ILC trial, an episode = 20 trials; the return telescopes to log(RMS_0 / RMS_final),
# hence gamma 1.0. n_steps is per env: 8 x 160 = 1280 steps (64 episodes) per update.
PDILCBench-v0: &bench
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: !!float 3e-4
  n_steps: 160
  batch_size: 160
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-0.5)"

# PDILCBench-v1 (the wide gain ranges): the same settings.
PDILCBench-v1: *bench

# PDILCBench-v2 (v1 with trial 0's axis RMS observed): the same settings.
PDILCBench-v2: *bench

# The paper-contour setting (nominal stage, one contour or both, gains only).
PDILCStage-v0:
  n_envs: 4
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: !!float 5e-4
  n_steps: 80
  batch_size: 80
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-0.5)"
