!!python/object/apply:collections.OrderedDict
- - - algo
    - tqc
  - - command
    - train.py --algo tqc --timesteps 300000 --seed 61 --conf-file experiments/hyperparams/tqc_sparse_safe.yml
      --eval-every 20000 --out results/train/tqc_sparse_safe_300k_s61b
  - - conf_file
    - experiments/hyperparams/tqc_sparse_safe.yml
  - - env
    - NaoReachBox-v0
  - - env_kwargs
    - collision_penalty: 100.0
      proximity_distance_m: 0.03
      proximity_penalty: 4.0
      reward_type: sparse
  - - eval_env_kwargs
    - collision_penalty: 100.0
      proximity_distance_m: 0.03
      proximity_penalty: 4.0
      reward_type: sparse
      terminate_on_collision: true
  - - gym_packages
    - - nao_reach_env
  - - n_timesteps
    - 300000
  - - seed
    - 61
  - - trained_agent
    - ''
  - - vec_env
    - dummy
