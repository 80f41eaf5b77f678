#!/usr/bin/env python
"""Plot learning curves (success against environment steps) of training runs on the same axes.

    python scripts/plot_curves.py --run LABEL=DIR [--run LABEL=DIR ...] --out FILE.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from agents.curves import plot_learning_curves, read_curve


def main(argv: list[str] | None = None) -> int:
    """Plot the runs' learning curves; exit status 2 on a missing or bad run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="append", required=True, help="LABEL=DIR of a training run")
    parser.add_argument("--out", type=Path, required=True, help="output PNG")
    parser.add_argument("--title", default="", help="figure title")
    args = parser.parse_args(argv)
    runs = {}
    for item in args.run:
        label, sep, directory = item.partition("=")
        if not sep or not label or not directory:
            parser.error(f"--run={item!r} must be LABEL=DIR")
        runs[label] = Path(directory)
    try:
        for label, directory in runs.items():
            steps, success, _ = read_curve(directory)
            print(f"{label}: {len(steps)} evaluations, last at {steps[-1] if len(steps) else 0} steps, "
                  f"success {success[-1] if len(success) else float('nan'):.1%}, best {success.max():.1%}")
        plot_learning_curves(runs, args.out, args.title)
    except (FileNotFoundError, ValueError, KeyError) as err:
        print(f"plot_curves.py: error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
