# TQC+HER (sb3-contrib) fine-tuning a behaviour-cloned actor with the SCP demonstrations in its
# replay buffer, on the sparse reward with the collision and proximity penalties: the settings of
# the shipped bc_sac_her_box (models/sac/NaoReachBox-v0_2/sac_demos_sparse_safe_utd1.yml) with
# TQC's distributional critics (2 critics of 25 quantiles, the top 2 of each dropped).
#   python scripts/train.py --algo tqc --conf-file experiments/hyperparams/tqc_demos_sparse_safe.yml --demos DEMOS.npz ...
NaoReachBox-v0: &tqc-her-demos-sparse-safe
  n_timesteps: !!float 1e5
  policy: 'MultiInputPolicy'
  buffer_size: 300000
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

NaoReachBoxSparse-v0: *tqc-her-demos-sparse-safe
