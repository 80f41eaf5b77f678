#!/usr/bin/env python
"""Export a training run's agent, its last model or its best one, as a self-contained agent directory.

    python scripts/export_agent.py RUN_DIR DEST [--best] [--episodes 200]

With ``--best`` the run's best model (chosen by the periodic evaluations, on their own seeds) is
evaluated on the final seeds first, and that evaluation becomes its ``final_evaluation``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nao_reach_env  # noqa: F401  (registers the envs)
from agents.artifacts import evaluation_env, export_agent, load_agent
from agents.training import evaluate_policy_on_seeds, final_eval_seeds


def main(argv: list[str] | None = None) -> int:
    """Export one agent; exit status 2 on bad input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="training-run directory")
    parser.add_argument("dest", type=Path, help="agent directory to write (for instance models/NAME)")
    parser.add_argument("--best", action="store_true", help="export the best periodic evaluation's model")
    parser.add_argument("--episodes", type=int, default=200, help="final-seed episodes to evaluate it on (--best)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be at least 1")
    try:
        final = None
        if args.best:
            agent = load_agent(args.run / "best")
            env = evaluation_env(agent.metadata)
            try:
                final = evaluate_policy_on_seeds(agent, env, final_eval_seeds(args.episodes))
            finally:
                env.close()
        dest = export_agent(args.run, args.dest, best=args.best, final_evaluation=final)
    except (FileNotFoundError, ValueError) as err:
        print(f"export_agent.py: error: {err}", file=sys.stderr)
        return 2
    meta = load_agent(dest).metadata
    ev = meta["final_evaluation"]
    print(f"wrote {dest}: {meta['total_timesteps']} steps, success {ev['success_rate']:.1%}, "
          f"collisions {ev['collision_rate']:.1%} on {ev['episodes']} final seeds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
