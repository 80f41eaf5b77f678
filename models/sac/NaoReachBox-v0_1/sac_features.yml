# SAC+HER as in sac_penalty5.yml, behind the arm-feature wrapper (where the elbow, wrist and hand
# are, and each box from them) and with a proximity penalty that starts 3 cm from a box, so the
# critic sees a collision coming before it happens.
#   python scripts/train.py --algo sac --conf-file models/sac/NaoReachBox-v0_1/sac_features.yml ...
NaoReachBox-v0: &sac-her-features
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
  env_wrapper: nao_reach_env.features.ArmFeatures
  env_kwargs:
    collision_penalty: 5.0
    proximity_penalty: 0.3
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *sac-her-features
