#!/usr/bin/env python
"""Run one episode of NaoReachBox-v0 and write a picture of the scene (start, middle, end).

    python scripts/demo.py --out results/demo [--seed 0] [--scenario paper]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nao_reach_env.demo import run_demo


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/demo"), help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed")
    parser.add_argument("--scenario", choices=("paper",), help="the paper's scenario instead of a sampled one")
    args = parser.parse_args(argv)
    result = run_demo(args.out, seed=args.seed, scenario=args.scenario)
    outcome = "success" if result["success"] else ("collision" if result["collision"] else "time limit")
    print(f"{result['steps']} steps, {outcome}, final distance {result['final_distance_m']:.3f} m, "
          f"collisions: {', '.join(result['collision_pairs']) or 'none'}")
    print(f"wrote {args.out / 'scene.png'} and {args.out / 'demo.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
