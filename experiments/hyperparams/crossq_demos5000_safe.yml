# CrossQ+HER (agents.crossq.DictCrossQ) from the 5,000 demos, on the env settings of
# tqc_demos5000_safe.yml (the shipped bc_tqc_her_box's recipe: sparse reward, collision penalty 100,
# proximity penalty 4 within 3 cm, ArmFeatures), with CrossQ's own updates: one gradient step per
# env step, no target networks, Batch Renorm, the actor updated every third step (policy_delay 3);
# critics of 256 x 256 (sb3-contrib's default 1024 x 1024 costs several times the compute on a CPU).
#   python scripts/train.py --algo crossq --conf-file experiments/hyperparams/crossq_demos5000_safe.yml --demos DEMOS.npz ...
NaoReachBox-v0: &crossq-her-demos5000-safe
  n_timesteps: !!float 1e5
  policy: 'MultiInputPolicy'
  buffer_size: 400000
  batch_size: 256
  gamma: 0.95
  learning_rate: !!float 1e-3
  learning_starts: 1000
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto_0.01
  normalize: "dict(norm_obs=True, norm_reward=False)"
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs: "dict(goal_selection_strategy='future', n_sampled_goal=4, copy_info_dict=True)"
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], qf=[256, 256]))"
  env_wrapper: nao_reach_env.features.ArmFeatures
  env_kwargs:
    reward_type: sparse
    collision_penalty: 100.0
    proximity_penalty: 4.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *crossq-her-demos5000-safe
