!!python/object/apply:collections.OrderedDict
- - - algo
    - tqc
  - - command
    - train.py --algo tqc --timesteps 100000 --seed 51 --demos results/demos/scp_box_5000.npz
      --bc-epochs 40 --critic-warmup 5000 --eval-every 20000 --demo-fraction 0.5 --conf-file
      experiments/hyperparams/tqc_demos5000_safe.yml --out results/train/bc5000_tqcsafe_mix05_100k_s51
  - - conf_file
    - experiments/hyperparams/tqc_demos5000_safe.yml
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
    - 100000
  - - seed
    - 51
  - - trained_agent
    - ''
  - - vec_env
    - dummy
