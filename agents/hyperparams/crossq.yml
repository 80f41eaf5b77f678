# CrossQ (sb3-contrib) with HER on NaoReach, in the RL Baselines3 Zoo's format (see sac.yml).
# CrossQ has no target networks (so no tau) and Batch Renorm in its networks; the project's
# `agents.crossq.DictCrossQ` gives it HER's dict observations. Critics of 256 x 256 (CrossQ's
# paper runs wide critics; 1024 x 1024, sb3-contrib's default, costs several times the compute
# per step on a CPU), the actor 64 x 64 as SAC's and TQC's.
NaoReachBox-v0: &crossq-her
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  buffer_size: 300000
  batch_size: 256
  gamma: 0.95
  learning_rate: !!float 1e-3
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"

NaoReachBoxSparse-v0: *crossq-her

NaoReachMovingBox-v0: *crossq-her
