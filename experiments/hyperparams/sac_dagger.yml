# The DAgger setting: sac_demos_sparse_safe_utd1.yml (models/sac/NaoReachBox-v0_2) with a wider actor and
# critic, 256 x 256. Cloned from the same 500 demo episodes, the learner succeeded in 18.0 % of its first
# 200 DAgger episodes with 19.5 % collisions, against 11.5 % and 35.0 % with 64 x 64 (docs/experiments.md).
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_dagger.yml --demos DEMOS.npz \
#       --bc-epochs 200 --dagger-rounds 4 --dagger-episodes 200 ...
# (the Zoo reads the file too, but trains without the demonstrations and DAgger)
NaoReachBox-v0: &sac-dagger
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  buffer_size: 300000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: !!float 1e-3
  learning_starts: 1000
  train_freq: 2
  gradient_steps: 2
  # The entropy weight starts at 0.01 (a larger start undoes the cloning) and is then tuned to
  # SAC's default target entropy.
  ent_coef: auto_0.01
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[256, 256])"
  env_wrapper: nao_reach_env.features.ArmFeatures
  env_kwargs:
    reward_type: sparse
    collision_penalty: 50.0
    proximity_penalty: 2.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *sac-dagger
