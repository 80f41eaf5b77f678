#!/usr/bin/env python
"""Reproduce the paper's Nao-arm SCP experiment in SI units.

    python scripts/reproduce_paper.py [--out results/paper] [--points 200] [--samples 200]
                                      [--sweep-iterations 30] [--quiet]

Writes DIR/paper_reproduction.json, DIR/paper_reproduction.md and the figures (Fig. 1, 3, 4 and
the gamma/delta sweep). Weights: delta = 15 per metre (the paper's 1.5 per decimetre), gamma = 1.1.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, make_parser,  # noqa: E402
                               positive_int)  # first: PyBullet's banner off stdout

from scp_baseline.reproduction import reproduce_paper  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Run the reproduction; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    add_out(parser, "results/paper", "output directory")
    parser.add_argument("--points", type=positive_int, default=200, help="expansion points for Fig. 1")
    parser.add_argument("--samples", type=positive_int, default=200, help="samples per expansion point for Fig. 1")
    parser.add_argument("--sweep-iterations", type=positive_int, default=30, help="SCP iterations per sweep run")
    add_quiet(parser)
    args = parser.parse_args(argv)
    check_output_path(parser, args.out, directory=True)
    if not args.quiet:
        print(f"reproducing the paper's experiment into {args.out} (Fig. 1 on {args.points} x {args.samples} "
              f"samples, sweep of {args.sweep_iterations} iterations per run)...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    data = reproduce_paper(
        args.out, n_points=args.points, n_samples=args.samples, sweep_iterations=args.sweep_iterations
    )
    if not args.quiet:
        print(f"reproduction done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    summary = {
        "first_feasible_iteration": data["first_feasible_iteration"],
        "stall_ratio": data["stall_ratio"],
        "approximation_error": {
            k: {m: v[m] for m in ("mean_convex_m", "mean_concave_m", "max_m")}
            for k, v in data["approximation_error"].items()
        },
        "problem_size": data["problem_size"],
        "timing": data["timing"],
    }
    say = echo(args.quiet)
    say(json.dumps(summary, indent=2))
    say(f"wrote {args.out / 'paper_reproduction.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
