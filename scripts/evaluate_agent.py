#!/usr/bin/env python
"""Evaluate a trained agent (or one of its run's checkpoints) on the held-apart final seeds.

    python scripts/evaluate_agent.py DIR [--checkpoint STEPS] [--episodes 200] [--out FILE.json] [--quiet]
                                     [--record REASON]

The seeds and the env are those of the training's final evaluation (``metadata.json``:
``evaluation_env_kwargs``), so a checkpoint's figures compare with the final agent's.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import echo  # first: registers the envs, PyBullet's banner off stdout

from agents.cli import agent_parser, evaluate_on_final_seeds, load_agent_from_args  # noqa: E402
from agents.artifacts import record_final_evaluation  # noqa: E402
from nao_reach_compare.stats import wilson_interval  # noqa: E402
from nao_reach_env.fileio import atomic_write_json  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Evaluate one agent; exit status 2 and one line on bad input."""
    parser = agent_parser(__doc__.splitlines()[0], "write the summary, episode by episode, here", Path(__file__).name)
    parser.add_argument("--record", metavar="REASON",
                        help="make this evaluation the agent's recorded final_evaluation in its metadata.json "
                             "(the earlier one is kept, with REASON: why it was evaluated again)")
    args = parser.parse_args(argv)
    if args.record is not None and (args.checkpoint is not None or args.episodes != 200 or not args.record.strip()):
        parser.error(f"--record={args.record!r} needs a non-empty reason and the agent's own 200 final episodes "
                     "(no --checkpoint, no other --episodes)")
    agent = load_agent_from_args(parser, args)
    meta = agent.metadata
    summary = evaluate_on_final_seeds(parser, agent, args.episodes, args.quiet)
    n = summary["episodes"]
    lo, hi = wilson_interval(round(summary["success_rate"] * n), n)
    steps = meta.get("checkpoint_steps", meta.get("total_timesteps"))
    say = echo(args.quiet)
    say(f"{args.agent} at {steps} steps: success {summary['success_rate']:.1%} (95 % CI {lo:.1%}-{hi:.1%}), "
        f"collisions {summary['collision_rate']:.1%}, final distance {summary['final_distance_m_mean']:.3f} m, "
        f"{n} episodes")
    if args.out is not None:
        atomic_write_json(args.out, {"agent": str(args.agent), "timesteps": steps, **summary})
        say(f"wrote {args.out}")
    if args.record is not None:
        say(f"recorded in {record_final_evaluation(args.agent, summary, args.record)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
