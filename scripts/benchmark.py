#!/usr/bin/env python
"""Benchmarks: env throughput and planner timings, written to a JSON file.

    python scripts/benchmark.py --json results/benchmark.json [--only env|planner|policy] [--quick]

The env part also runs a stress test of the joint limits (100,000 steps of random and bang-bang
actions) and reports the largest measured speed and position excursion.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

from nao_reach_env.fileio import atomic_write_json


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, required=True, help="output JSON file")
    parser.add_argument("--only", choices=("env", "planner", "policy"), help="run one part only")
    parser.add_argument("--policy-episodes", type=int, default=20, help="episodes of the SCP policy")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run, not for reporting)")
    args = parser.parse_args(argv)

    result: dict = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                                "cpus": os.cpu_count()}}
    if args.only in (None, "env"):
        from nao_reach_env.benchmark import env_suite

        result["env"] = env_suite(quick=args.quick)
        print(f"env: {result['env']['steps_per_s']:.0f} steps/s with resets, "
              f"{result['env']['steps_per_s_without_resets']:.0f} without (median)")
        print(f"limits: fastest joint {result['env']['limits']['max_speed_ratio']:.4f} x its limit, "
              f"deepest excursion {result['env']['limits']['max_excursion_rad']:.4f} rad")
        hold = result["env"]["hold"]
        print(f"hold: {hold['drifting']} of {hold['starts']} starts drift faster than {hold['threshold_rad_s']} rad/s "
              f"after {hold['held_s']:.1f} s of zero command (fastest {hold['max_speed_rad_s']:.3f} rad/s)")
    if args.only in (None, "planner"):
        from scp_baseline.benchmark import planner_suite

        result["planner"] = planner_suite(quick=args.quick)
        print(f"planner: paper problem {result['planner']['paper']['median_ms']:.1f} ms, "
              f"T=50 {result['planner']['T50']['median_ms']:.1f} ms, "
              f"naive CVXPY rebuild {result['planner']['naive_rebuild']['median_ms']:.1f} ms (medians)")
    if args.only in (None, "policy"):
        from scp_baseline.benchmark import policy_suite

        result["policy"] = policy_suite(quick=args.quick, episodes=args.policy_episodes)
        print(f"policy: decision {result['policy']['decision_ms_median']:.2f} ms median, "
              f"{result['policy']['decision_ms_p95']:.1f} ms p95; success {result['policy']['success_rate']:.0%}")
    atomic_write_json(args.json, result)
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
