# experiments/hyperparams/sac_demos5000.yml with two gradient steps per env step (an
# update-to-data ratio of 2, as RLPD's recipe has more), for runs with symmetric sampling
# (--demo-fraction 0.5) (docs/experiments.md).
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_demos5000_utd2.yml --demos DEMOS.npz --demo-fraction 0.5 ...
NaoReachBox-v0: &sac-her-demos5000-utd2
  n_timesteps: !!float 1e5
  policy: 'MultiInputPolicy'
  buffer_size: 400000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: !!float 1e-3
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 2
  # The entropy weight starts at 0.01 (a larger start undoes the cloning) and is then tuned to
  # SAC's default target entropy.
  ent_coef: auto_0.01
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

NaoReachBoxSparse-v0: *sac-her-demos5000-utd2
