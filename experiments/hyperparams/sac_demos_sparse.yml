# SAC fine-tuning a behaviour-cloned actor with the demonstrations in its replay buffer, as in
# sac_demos_features.yml (arm features, proximity penalty), but on the sparse reward: -1 at every
# step short of the target, 0 at it.
# Why sparse: with the dense reward (minus the distance in metres) the last centimetres are worth
# little. The dense feature agents' failures are mostly time-outs 3-4 cm from the target
# (python scripts/diagnose_agent.py results/train/bc_sac_feat, and results/train/sac_feat). For the demo
# agent, whose entropy weight is fixed at 0.01, the policy's entropy there is a median 2.2 nats, so
# SAC's target pays about 0.022 per further step, as much as the step's cost; the from-scratch
# agent's term is 100 times smaller and it hovers all the same.
# A step cost of 1 outweighs both. The collision penalty must be at least the whole discounted
# step cost of an episode, 1 / (1 - gamma) = 20, or ending the episode in the box would pay; 20
# here is that bound.
#   python scripts/train.py --algo sac --conf-file experiments/hyperparams/sac_demos_sparse.yml --demos DEMOS.npz ...
# (the Zoo reads the file too, but trains without the demonstrations)
# Stopped at 160k (seed 21): 66-70 % success but 18-24 % collisions in the periodic evaluations from
# 80k. A penalty of 20 is where ending the episode in the box costs what a time-out does: its best
# model (80k) hit the box or the torso within the first 2-16 steps in 16 of the first 100 final seeds
# (18 collisions in all; python scripts/diagnose_agent.py results/train/bc_sac_sparse_stopped160k/best --episodes 100).
NaoReachBox-v0: &sac-her-demos-sparse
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
    reward_type: sparse
    collision_penalty: 20.0
    proximity_penalty: 1.0
    proximity_distance_m: 0.03

NaoReachBoxSparse-v0: *sac-her-demos-sparse
