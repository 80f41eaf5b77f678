!!python/object/apply:collections.OrderedDict
- - - algo
    - sac
  - - command
    - train.py --algo sac --timesteps 300000 --seed 11 --out results/train/sac_feat
      --conf-file agents/hyperparams/sac_features.yml --eval-every 20000
  - - conf_file
    - agents/hyperparams/sac_features.yml
  - - env
    - NaoReachBox-v0
  - - env_kwargs
    - collision_penalty: 5.0
      proximity_distance_m: 0.03
      proximity_penalty: 0.3
  - - eval_env_kwargs
    - collision_penalty: 5.0
      proximity_distance_m: 0.03
      proximity_penalty: 0.3
      terminate_on_collision: true
  - - gym_packages
    - - nao_reach_env
  - - n_timesteps
    - 300000
  - - seed
    - 11
  - - trained_agent
    - ''
  - - vec_env
    - dummy
