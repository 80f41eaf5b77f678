# sac_penalty5.yml with episodes that go on after a collision (terminate_on_collision: false): with
# a dense negative reward, an episode ended by a collision also ends its costs, which makes a
# collision far from the target cost little more than going on. Tried once (seed 9, stopped at
# 100k steps): 0 % success at every periodic evaluation up to 100k (collisions 4-14 %, the hand
# ending 0.21-0.25 m from the target), against 20-22 % success (0.08 m) for sac_penalty5.yml at
# the same steps.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_penalty5_noterm.yml ...
NaoReachBox-v0: &sac-her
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
  ent_coef: 'auto'
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=[64, 64])"
  env_kwargs:
    collision_penalty: 5.0
    terminate_on_collision: false

