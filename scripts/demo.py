#!/usr/bin/env python
"""Run one episode of NaoReachBox-v0 and write a picture of the scene (start, middle, end).

    python scripts/demo.py [--out results/demo] [--seed 0] [--scenario paper] [--quiet]
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, make_parser,
                               non_negative_int)  # first: PyBullet's banner off stdout

from nao_reach_env.demo import run_demo  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Run the demo; exit status 2 and one line on bad input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    add_out(parser, "results/demo", "output directory (scene.png, demo.json)")
    parser.add_argument("--seed", type=non_negative_int, default=0, help="scenario seed")
    parser.add_argument("--scenario", choices=("paper",), help="the paper's scenario instead of a sampled one")
    add_quiet(parser)
    args = parser.parse_args(argv)
    check_output_path(parser, args.out, directory=True)
    result = run_demo(args.out, seed=args.seed, scenario=args.scenario)
    outcome = "success" if result["success"] else ("collision" if result["collision"] else "time limit")
    say = echo(args.quiet)
    say(f"{result['steps']} steps, {outcome}, final distance {result['final_distance_m']:.3f} m, "
        f"collisions: {', '.join(result['collision_pairs']) or 'none'}")
    say(f"wrote {args.out / 'scene.png'} and {args.out / 'demo.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
