!!python/object/apply:collections.OrderedDict
- - - batch_size
    - 256
  - - buffer_size
    - 300000
  - - ent_coef
    - auto_0.01
  - - env_kwargs
    - collision_penalty: 100.0
      proximity_distance_m: 0.03
      proximity_penalty: 4.0
      reward_type: sparse
  - - env_wrapper
    - nao_reach_env.features.ArmFeatures
  - - gamma
    - 0.95
  - - gradient_steps
    - 2
  - - learning_rate
    - 0.001
  - - learning_starts
    - 1000
  - - n_timesteps
    - 300000
  - - normalize
    - dict(norm_obs=True, norm_reward=False)
  - - policy
    - MultiInputPolicy
  - - policy_kwargs
    - dict(net_arch=[64, 64], n_critics=2, use_sde=False)
  - - replay_buffer_class
    - HerReplayBuffer
  - - replay_buffer_kwargs
    - dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)
  - - tau
    - 0.05
  - - train_freq
    - 2
