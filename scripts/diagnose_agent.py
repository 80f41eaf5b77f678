#!/usr/bin/env python
"""Classify a trained agent's failed episodes on the held-apart final seeds (see ``agents.diagnostics``).

    python scripts/diagnose_agent.py DIR [--checkpoint STEPS] [--episodes 200] [--json OUT]

Prints one line per failure (how it ended, where, joints pushed against a limit, the policy's
entropy at the last state and that times SAC's entropy weight) and the counts per kind.
"""

from __future__ import annotations

import sys

import nao_reach_env  # noqa: F401  (registers the envs)
from agents.artifacts import evaluation_env
from agents.cli import agent_parser, load_agent_from_args
from agents.diagnostics import diagnose, summarise_failures
from agents.training import final_eval_seeds
from nao_reach_env.fileio import atomic_write_json


def main(argv: list[str] | None = None) -> int:
    """Diagnose one agent; exit status 2 on bad input."""
    parser = agent_parser(__doc__.splitlines()[0], "write the summary and the failures here")
    args = parser.parse_args(argv)
    agent = load_agent_from_args(parser, args)
    if agent is None:
        return 2
    env = evaluation_env(agent.metadata)
    try:
        n, failures = diagnose(agent, env, final_eval_seeds(args.episodes))
    finally:
        env.close()
    for f in failures:
        ent = "" if f.entropy_nats is None else f"  entropy {f.entropy_nats:5.2f} nats, x ent_coef {f.entropy_term:.4f}"
        limits = ",".join(f.joints_pushed_at_limit) or "-"
        print(f"seed {f.seed}  {f.kind:<11} {f.steps:3d} steps  distance {f.final_distance_m:.3f} m "
              f"(min {f.min_distance_m:.3f})  pushed at limit {limits}{ent}")
    summary = summarise_failures(n, failures)
    print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in summary.items()))
    if args.json is not None:
        atomic_write_json(args.json, {"agent": str(args.agent), **summary,
                                      "per_failure": [f.as_dict() for f in failures]})
    return 0


if __name__ == "__main__":
    sys.exit(main())
