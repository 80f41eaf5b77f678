# tqc_demos5000_safe.yml (the shipped bc_tqc_her_box's recipe) with its learning rate decayed linearly to
# zero over the 100k steps (an RL Zoo lin_ schedule), so that the last model settles where the
# periodic evaluations at a constant rate moved by up to 14 points between two 20k-step checks.
#   python scripts/train.py --algo tqc --conf-file experiments/hyperparams/tqc_demos5000_safe_lin.yml --demos DEMOS.npz ...
NaoReachBox-v0: &tqc-her-demos5000-safe-lin
  n_timesteps: !!float 1e5
  policy: 'MultiInputPolicy'
  buffer_size: 400000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: lin_1e-3
  learning_starts: 1000
  train_freq: 2
  gradient_steps: 2
  ent_coef: auto_0.01
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[64, 64], n_critics=2)"
  env_wrapper: nao_reach_env.features.ArmFeatures
  env_kwargs:
    reward_type: sparse
    collision_penalty: 100.0
    proximity_penalty: 4.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *tqc-her-demos5000-safe-lin
