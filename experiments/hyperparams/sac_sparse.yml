# SAC+HER from scratch on the sparse reward, with the env settings of sac_demos_sparse_safe.yml
# (collision penalty 50, proximity penalty 2 from 3 cm) behind the arm-feature wrapper: the
# from-scratch counterpart of that demo run, as sac_features.yml is of sac_demos_features.yml.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_sparse.yml ...
NaoReachBox-v0: &sac-her-sparse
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
    reward_type: sparse
    collision_penalty: 50.0
    proximity_penalty: 2.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *sac-her-sparse
