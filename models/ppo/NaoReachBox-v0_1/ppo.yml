# PPO on NaoReach, in the RL Baselines3 Zoo's format:
#   python -m rl_zoo3.train --algo ppo --env NaoReachBox-v0 --gym-packages nao_reach_env \
#       --conf-file agents/hyperparams/ppo.yml --vec-env subproc
NaoReachBox-v0: &ppo
  n_timesteps: !!float 3e5
  policy: 'MultiInputPolicy'
  n_envs: 4
  n_steps: 512
  batch_size: 128
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.0
  clip_range: 0.2
  normalize: true
  policy_kwargs: "dict(net_arch=dict(pi=[128, 128], vf=[128, 128]), log_std_init=-1.0)"

NaoReachBoxSparse-v0: *ppo

NaoReachMovingBox-v0: *ppo
