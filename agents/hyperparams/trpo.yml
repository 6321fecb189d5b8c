# TRPO (sb3-contrib): PPO's rollout layout (gamma 1.0, the return telescopes), a trust region instead of clipping.
# rl-baselines3-zoo format: read by `python -m pdilc_gym.agents.train --algo trpo` and by
# `python -m rl_zoo3.train --algo trpo --env PDILCBench-v2 --gym-packages pdilc_gym -conf <this file>`.
# Untuned starting values.
PDILCBench-v0: &bench
  n_envs: 8
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: false
  learning_rate: !!float 1e-3
  n_steps: 160
  batch_size: 160
  gamma: 1.0
  gae_lambda: 0.95
  target_kl: 0.01
  n_critic_updates: 10
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-0.5)"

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
  n_steps: 80
  batch_size: 80
  gamma: 1.0
  gae_lambda: 0.95
  target_kl: 0.01
  n_critic_updates: 10
  policy_kwargs: "dict(net_arch=[64, 64], log_std_init=-0.5)"
