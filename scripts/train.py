#!/usr/bin/env python
"""Train an SB3 agent on NaoReach, with periodic evaluation on held-apart seeds and checkpoints.

    python scripts/train.py --algo sac --timesteps N --seed S --out DIR [--env ID] [--demos PATH]
                            [--resume] [--conf-file FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from agents.artifacts import ALGORITHMS
from agents.training import TrainConfig, train


def main(argv: list[str] | None = None) -> int:
    """Train one agent from the command line; exit status 2 on bad input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algo", required=True, choices=ALGORITHMS)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--env", default="NaoReachBox-v0", help="env id")
    parser.add_argument("--timesteps", type=int, help="environment steps (default: the hyperparameter file's)")
    parser.add_argument("--seed", type=int, default=0, help="training seed, below 100,000")
    parser.add_argument("--conf-file", type=Path, help="hyperparameters in the Zoo's YAML format "
                                                       "(default: agents/hyperparams/<algo>.yml)")
    parser.add_argument("--n-envs", type=int, help="parallel envs (default: the hyperparameter file's)")
    parser.add_argument("--demos", type=Path, help="expert demonstrations (.npz) for behaviour cloning")
    parser.add_argument("--all-demos", action="store_true", help="clone unsuccessful demo episodes too")
    parser.add_argument("--bc-epochs", type=int, default=30, help="behaviour-cloning epochs")
    parser.add_argument("--critic-warmup", type=int, default=2000,
                        help="critic gradient steps on the demos before RL (off-policy)")
    parser.add_argument("--eval-every", type=int, default=10_000, help="environment steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=50, help="episodes per periodic evaluation")
    parser.add_argument("--final-eval-episodes", type=int, default=200, help="episodes of the final evaluation")
    parser.add_argument("--checkpoint-every", type=int, default=50_000, help="environment steps between checkpoints")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint in --out")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (for log files)")
    args = parser.parse_args(argv)
    config = TrainConfig(
        algo=args.algo, out=args.out, env_id=args.env, timesteps=args.timesteps, seed=args.seed,
        hyperparams_file=args.conf_file, n_envs=args.n_envs, demos=args.demos,
        demos_successful_only=not args.all_demos, bc_epochs=args.bc_epochs,
        critic_warmup_steps=args.critic_warmup, eval_every=args.eval_every, eval_episodes=args.eval_episodes,
        final_eval_episodes=args.final_eval_episodes, checkpoint_every=args.checkpoint_every,
        resume=args.resume, progress_bar=not args.no_progress)
    try:
        out = train(config)
    except (ValueError, FileNotFoundError) as err:
        print(f"train.py: error: {err}", file=sys.stderr)
        return 2
    meta = json.loads((out / "metadata.json").read_text())
    final = meta["final_evaluation"]
    print(f"saved {out / 'model.zip'}: {meta['total_timesteps']} steps in {meta['wall_time_s']:.0f} s; "
          f"final evaluation on {final['episodes']} episodes: success {final['success_rate']:.1%}, "
          f"collisions {final['collision_rate']:.1%}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
