# sac_demos_features.yml plus the success bonus of sac_features_bonus.yml.
# Tried and stopped: at its first evaluation (20k steps, seed 13) the fine-tuned actor had lost
# what it was cloned from: 2 % success, 32 % collisions, 0.23 m from the target on the 50
# periodic seeds, against 16 % / 16 % / 0.078 m for sac_demos_features.yml at 20k.
# sac_demos_penalty5.yml (SAC fine-tuning a behaviour-cloned actor, the demonstrations in its
# replay buffer) behind the arm-feature wrapper and with the proximity penalty of sac_features.yml.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_demos_features_bonus.yml --demos DEMOS.npz ...
# (the Zoo reads the file too, but trains without the demonstrations)
NaoReachBox-v0: &sac-her-demos-features-bonus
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
  ent_coef: 0.01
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

NaoReachBoxSparse-v0: *sac-her-demos-features-bonus
