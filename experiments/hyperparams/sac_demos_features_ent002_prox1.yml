# sac_demos_features_ent002.yml (the demo run with a fixed entropy weight of 0.002: 81.0 % success,
# 7.5 % collisions) with a proximity penalty of 1 instead of 0.3 from 3 cm, against its collisions.
# Stopped at 180k (seed 25): 0-4 % collisions in every periodic evaluation from 40k, but 44-60 %
# success from 60k to 180k, behind the sparse demo run (sac_demos_sparse_safe.yml: 48-80 %).
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_demos_features_ent002_prox1.yml --demos DEMOS.npz ...
# (the Zoo reads the file too, but trains without the demonstrations)
NaoReachBox-v0: &sac-her-demos-features-ent002-prox1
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
  # A small, fixed entropy weight keeps the cloned actor near the expert (see sac_demos.yml).
  ent_coef: 0.002
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_wrapper: nao_reach_env.features.ArmFeatures
  env_kwargs:
    collision_penalty: 5.0
    proximity_penalty: 1.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *sac-her-demos-features-ent002-prox1
