# TD3 with HER on NaoReach, in the RL Baselines3 Zoo's format (see sac.yml).
NaoReachBox-v0: &td3-her
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  buffer_size: 300000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: !!float 1e-3
  learning_starts: 1000
  # One gradient step per two env steps: half the usual updates, for a CPU-only compute budget.
  train_freq: 2
  gradient_steps: 1
  noise_type: 'normal'
  noise_std: 0.2
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[64, 64])"

NaoReachBoxSparse-v0: *td3-her

NaoReachMovingBox-v0: *td3-her
