#!/usr/bin/env python
"""Classify a trained agent's failed episodes on the held-apart final seeds (see ``agents.diagnostics``).

    python scripts/diagnose_agent.py DIR [--checkpoint STEPS] [--episodes 200] [--out FILE.json] [--quiet]

Prints one line per failure (how it ended, where, joints pushed against a limit, the policy's
entropy at the last state and that times SAC's entropy weight) and the counts per kind.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import echo, positive_float, progress  # first: registers the envs, banner off stdout

from agents.cli import agent_parser, evaluation_env_from_args, load_agent_from_args  # noqa: E402
from agents.diagnostics import diagnose, summarise_failures  # noqa: E402
from agents.training import final_eval_seeds  # noqa: E402
from nao_reach_env.fileio import atomic_write_json  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Diagnose one agent; exit status 2 and one line on bad input."""
    parser = agent_parser(__doc__.splitlines()[0], "write the summary and the failures here", Path(__file__).name)
    parser.add_argument("--near", type=positive_float, default=0.06, metavar="METRES",
                        help="a time-out this close to the target counts as a near miss")
    args = parser.parse_args(argv)
    agent = load_agent_from_args(parser, args)
    env = evaluation_env_from_args(parser, agent)
    seeds = final_eval_seeds(args.episodes)
    try:
        n, failures = diagnose(agent, env, progress(seeds, desc="episodes", quiet=args.quiet), near_m=args.near)
    finally:
        env.close()
    say = echo(args.quiet)
    for f in failures:
        ent = "" if f.entropy_nats is None else f"  entropy {f.entropy_nats:5.2f} nats, x ent_coef {f.entropy_term:.4f}"
        limits = ",".join(f.joints_pushed_at_limit) or "-"
        say(f"seed {f.seed}  {f.kind:<11} {f.steps:3d} steps  distance {f.final_distance_m:.3f} m "
            f"(min {f.min_distance_m:.3f})  pushed at limit {limits}{ent}")
    summary = summarise_failures(n, failures)
    say(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in summary.items()))
    if args.out is not None:
        atomic_write_json(args.out, {"agent": str(args.agent), **summary,
                                     "per_failure": [f.as_dict() for f in failures]})
        say(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
