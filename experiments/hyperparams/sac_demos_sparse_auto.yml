# sac_demos_sparse.yml (SAC fine-tuning a behaviour-cloned actor on the sparse reward; see there
# why sparse) with the entropy weight tuned from 0.01 instead of fixed at it.
# Stopped at 60k (seed 22): 60 % success, 30 % collisions in the periodic evaluation.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_demos_sparse_auto.yml --demos DEMOS.npz ...
# (the Zoo reads the file too, but trains without the demonstrations)
NaoReachBox-v0: &sac-her-demos-sparse-auto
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
    collision_penalty: 20.0
    proximity_penalty: 1.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *sac-her-demos-sparse-auto
