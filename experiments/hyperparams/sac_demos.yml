# SAC fine-tuning a behaviour-cloned actor, with the demonstrations in its replay buffer
# (scripts/train.py --demos). Otherwise as sac.yml.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_demos.yml --demos DEMOS.npz ...
# (the Zoo reads the file too, but trains without the demonstrations)
# HerReplayBuffer relabels goals with the env's compute_reward (dense reward by default;
# NaoReachBoxSparse-v0 is the same task with the sparse reward). copy_info_dict keeps each
# transition's info, so relabelled rewards keep the collision penalty and the action cost.
NaoReachBox-v0: &sac-her
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  buffer_size: 300000
  batch_size: 256
  gamma: 0.95
  tau: 0.05
  learning_rate: !!float 1e-3
  learning_starts: 1000
  # One gradient step per two env steps: half the usual updates, for a CPU-only compute budget.
  train_freq: 2
  gradient_steps: 1
  # From demonstrations: a small, fixed entropy weight keeps the cloned actor near the expert
  # (automatic tuning drives it up against the cloned actor's small spread, and the critic diverges).
  ent_coef: 0.01
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[64, 64])"

NaoReachBoxSparse-v0: *sac-her

NaoReachMovingBox-v0: *sac-her
