!!python/object/apply:collections.OrderedDict
- - - algo
    - sac
  - - command
    - train.py --algo sac --timesteps 300000 --seed 29 --out results/train/bc_sac_sparse_safe_utd1
      --conf-file agents/hyperparams/sac_demos_sparse_safe_utd1.yml --demos results/demos/scp_box_300_noise01.npz
      --bc-epochs 200 --critic-warmup 5000 --eval-every 20000 --no-progress
  - - conf_file
    - agents/hyperparams/sac_demos_sparse_safe_utd1.yml
  - - env
    - NaoReachBox-v0
  - - env_kwargs
    - collision_penalty: 50.0
      proximity_distance_m: 0.03
      proximity_penalty: 2.0
      reward_type: sparse
  - - eval_env_kwargs
    - collision_penalty: 50.0
      proximity_distance_m: 0.03
      proximity_penalty: 2.0
      reward_type: sparse
      terminate_on_collision: true
  - - gym_packages
    - - nao_reach_env
  - - n_timesteps
    - 260000
  - - seed
    - 29
  - - trained_agent
    - ''
  - - vec_env
    - dummy
