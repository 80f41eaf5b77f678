"""Reproduce the paper's Nao-arm SCP experiment in SI units.

    python scripts/reproduce_paper.py --out results/paper

Writes DIR/paper_reproduction.json, DIR/paper_reproduction.md and the figures (Fig. 1, 3, 4 and
the gamma/delta sweep). Weights: delta = 15 per metre (the paper's 1.5 per decimetre), gamma = 1.1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scp_baseline.reproduction import reproduce_paper  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", default="results/paper", help="output directory")
    parser.add_argument("--points", type=int, default=200, help="expansion points for Fig. 1")
    parser.add_argument("--samples", type=int, default=200, help="samples per expansion point for Fig. 1")
    parser.add_argument("--sweep-iterations", type=int, default=30, help="SCP iterations per sweep run")
    args = parser.parse_args(argv)
    data = reproduce_paper(
        args.out, n_points=args.points, n_samples=args.samples, sweep_iterations=args.sweep_iterations
    )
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
    print(json.dumps(summary, indent=2))
    print(f"wrote {Path(args.out) / 'paper_reproduction.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
