# SAC+HER as in sac.yml, with a collision costing 5 instead of 20: with relabelled rewards that
# keep the penalty, 20 (a hundred steps far from the target) made the arm timid.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_penalty5.yml ...
NaoReachBox-v0: &sac-her
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  buffer_size: 300000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: !!float 1e-3
  learning_starts: 1000
  train_freq: 2
  gradient_steps: 1
  ent_coef: 'auto'
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    collision_penalty: 5.0

NaoReachBoxSparse-v0: *sac-her
