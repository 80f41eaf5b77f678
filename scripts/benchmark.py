#!/usr/bin/env python
"""Benchmarks: env throughput and limits, planner timings and the SCP policy, written to a JSON file.

    python scripts/benchmark.py [--out results/benchmark.json] [--only env|planner|policy|training] [--quick]
                                [--policy-episodes 20] [--quiet]

The env part also runs a stress test of the joint limits (200,000 steps of random, bang-bang and
alternating actions), reporting the largest measured speed and position excursion, the hold test
(1,000 starts: the fastest joint and the furthest drift over 2 s after 0.2 s of zero actions) and
the throughput of ``gym.make_vec`` with 2 async workers. The training part times a HER batch
(SB3's buffer and the training's) and a SAC gradient step. Stdout gets every number
of the result as a flat ``part.key: value`` list; the whole result goes to --out.
"""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path
import time
from typing import Any, Iterator

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, make_parser,
                               positive_int)  # first: PyBullet's banner off stdout

from nao_reach_env.fileio import atomic_write_json  # noqa: E402

PARTS = ("env", "planner", "policy", "training")


def flatten_numbers(tree: Any, prefix: str = "") -> Iterator[tuple[str, float | int]]:
    """``(dotted.key, number)`` for every number in nested dicts (lists and strings are skipped)."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            yield from flatten_numbers(value, f"{prefix}.{key}" if prefix else str(key))
    elif isinstance(tree, (int, float)) and not isinstance(tree, bool):
        yield prefix, tree


def _format(value: float | int) -> str:
    return str(value) if isinstance(value, int) else f"{value:.6g}"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmarks; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    add_out(parser, "results/benchmark.json", "output JSON file")
    parser.add_argument("--only", choices=PARTS, help="run one part only")
    parser.add_argument("--policy-episodes", type=positive_int, default=20,
                        help="episodes of the SCP policy (--quick runs 2)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run, not for reporting)")
    add_quiet(parser)
    args = parser.parse_args(argv)
    check_output_path(parser, args.out)
    say = echo(args.quiet)

    def suite(part: str) -> dict:
        if part == "env":
            from nao_reach_env.benchmark import env_suite

            return env_suite(quick=args.quick)
        if part == "planner":
            from scp_baseline.benchmark import planner_suite

            return planner_suite(quick=args.quick)
        if part == "policy":
            from scp_baseline.benchmark import policy_suite

            return policy_suite(quick=args.quick, episodes=args.policy_episodes)
        from agents.benchmark import training_suite

        return training_suite(quick=args.quick)

    result: dict = {"machine": {"python": sys.version.split()[0], "platform": platform.platform(),
                                "cpus": os.cpu_count()}, "quick": args.quick}
    parts = [args.only] if args.only else list(PARTS)
    for i, part in enumerate(parts, 1):
        if not args.quiet:
            print(f"benchmark {i}/{len(parts)}: {part}...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        result[part] = suite(part)
        if not args.quiet:
            print(f"benchmark {i}/{len(parts)}: {part} done in {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, flush=True)
        for key, value in flatten_numbers(result[part], part):
            say(f"{key}: {_format(value)}")
    atomic_write_json(args.out, result)
    say(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
