# sac_features.yml plus a success bonus of 1 (dense reward) at a step that ends within the 2 cm of
# the goal without a collision: without it, runs stalled 2.5-4 cm from the target. As
# sac_features.yml: SAC+HER behind the arm-feature wrapper, collision penalty 5, a proximity
# penalty from 3 cm.
# Tried and stopped at 120k steps (seed 14): the bonus made the arm reckless, 42-54 % collisions
# at every periodic evaluation (32 % success at 120k), against 2-16 % from 60k on for sac_features.yml.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_features_bonus.yml ...
NaoReachBox-v0: &sac-her-features-bonus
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
    success_bonus: 1.0

NaoReachBoxSparse-v0: *sac-her-features-bonus
