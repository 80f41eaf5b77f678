#!/usr/bin/env python
"""Plot learning curves (success against environment steps) of training runs on the same axes.

    python scripts/plot_curves.py --run LABEL=DIR [--run LABEL=DIR ...] [--out FILE.png] [--quiet]

A run is a scripts/train.py run or an exported agent such as models/sac/NaoReachBox-v0_2 (its
evaluations.json), or a run directory of python -m rl_zoo3.train (SB3's evaluations.npz, which
records no collisions: such a run has no collision curve).
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import add_out, add_quiet, check_output_path, echo, make_parser  # first: banner off stdout

from agents.curves import plot_learning_curves, read_curve  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Plot the runs' learning curves; exit status 2 and one line on a missing or bad run."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("--run", action="append", required=True, metavar="LABEL=DIR", help="a training run: a scripts/train.py run, an exported agent or a Zoo run directory")
    add_out(parser, "results/learning_curves.png", "output PNG")
    parser.add_argument("--title", default="", help="figure title")
    add_quiet(parser)
    args = parser.parse_args(argv)
    runs: dict[str, Path] = {}
    for item in args.run:
        label, sep, directory = item.partition("=")
        if not sep or not label or not directory:
            parser.error(f"--run={item!r} must be LABEL=DIR")
        if label in runs:
            parser.error(f"--run={item!r}: label {label!r} given twice")
        runs[label] = Path(directory)
    check_output_path(parser, args.out)
    say = echo(args.quiet)
    for label, directory in runs.items():
        try:
            steps, success, _ = read_curve(directory)
        except (FileNotFoundError, ValueError) as err:
            parser.error(f"--run={label}={directory}: {err}")
        if not len(steps):
            parser.error(f"--run={label}={directory}: evaluations.json holds no evaluation")
        say(f"{label}: {len(steps)} evaluations, last at {steps[-1]} steps, "
            f"success {success[-1]:.1%}, best {success.max():.1%}")
    plot_learning_curves(runs, args.out, args.title)
    say(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
