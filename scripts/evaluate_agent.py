#!/usr/bin/env python
"""Evaluate a trained agent (or one of its run's checkpoints) on the held-apart final seeds.

    python scripts/evaluate_agent.py DIR [--checkpoint STEPS] [--episodes 200] [--json OUT]

The seeds and the env are those of the training's final evaluation (``metadata.json``:
``evaluation_env_kwargs``), so a checkpoint's figures compare with the final agent's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import nao_reach_env  # noqa: F401  (registers the envs)
from agents.artifacts import evaluation_env, load_agent
from agents.training import FINAL_EVAL_SEED_OFFSET, evaluate_policy_on_seeds
from nao_reach_compare.stats import wilson_interval
from nao_reach_env.fileio import atomic_write_json
from nao_reach_env.seeds import seed_range


def main(argv: list[str] | None = None) -> int:
    """Evaluate one agent; exit status 2 on bad input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("agent", type=Path, help="agent or training-run directory")
    parser.add_argument("--checkpoint", type=int, help="evaluate the run's checkpoint at this step count")
    parser.add_argument("--episodes", type=int, default=200, help="episodes (final-evaluation seeds)")
    parser.add_argument("--json", type=Path, help="write the summary, episode by episode, here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} must be at least 1")
    try:
        agent = load_agent(args.agent, checkpoint_steps=args.checkpoint)
    except (FileNotFoundError, ValueError) as err:
        print(f"evaluate_agent.py: error: {err}", file=sys.stderr)
        return 2
    meta = agent.metadata
    env = evaluation_env(meta)
    try:
        summary = evaluate_policy_on_seeds(agent, env, seed_range("agent_eval", args.episodes, FINAL_EVAL_SEED_OFFSET))
    finally:
        env.close()
    n = summary["episodes"]
    lo, hi = wilson_interval(round(summary["success_rate"] * n), n)
    steps = meta.get("checkpoint_steps", meta.get("total_timesteps"))
    print(f"{args.agent} at {steps} steps: success {summary['success_rate']:.1%} (95 % CI {lo:.1%}-{hi:.1%}), "
          f"collisions {summary['collision_rate']:.1%}, final distance {summary['final_distance_m_mean']:.3f} m, "
          f"{n} episodes")
    if args.json is not None:
        atomic_write_json(args.json, {"agent": str(args.agent), "timesteps": steps, **summary})
    return 0


if __name__ == "__main__":
    sys.exit(main())
