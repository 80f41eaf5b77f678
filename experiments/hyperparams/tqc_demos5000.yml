# TQC+HER (sb3-contrib) from a behaviour-cloned actor, with the 5,000 SCP demonstrations: the
# settings of experiments/hyperparams/sac_demos5000.yml (a buffer that keeps the 236,940 demo
# transitions and the 100,000 online steps, two gradient steps every two env steps) with TQC's
# distributional critics (2 critics of 25 quantiles, the top 2 of each dropped).
#   python scripts/train.py --algo tqc --conf-file experiments/hyperparams/tqc_demos5000.yml --demos DEMOS.npz ...
# (the Zoo reads the file too, but trains without the demonstrations)
NaoReachBox-v0: &tqc-her-demos5000
  n_timesteps: !!float 1e5
  policy: 'MultiInputPolicy'
  buffer_size: 400000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: !!float 1e-3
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
    collision_penalty: 50.0
    proximity_penalty: 2.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *tqc-her-demos5000
