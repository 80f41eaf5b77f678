#!/usr/bin/env python
"""Summarise training runs of one setting over their seeds: the mean of each run's last model.

    python scripts/summarise_seeds.py RUN_DIR [RUN_DIR ...] [--out FILE.json] [--quiet]

Each RUN_DIR is a scripts/train.py run (its metadata.json holds the last model's final
evaluation), given once: the runs are of one algorithm and env id, each with its own training
seed (a repeated run or seed, or a run of another setting, exits with status 2). Prints the mean
success and collision rates with their Student-t 95 % intervals over the runs and the pooled Wilson
intervals; --out writes them as JSON.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import add_out, add_quiet, check_output_path, echo, make_parser  # first: banner off stdout

from agents.seeds import seed_summary  # noqa: E402
from nao_reach_env.fileio import atomic_write_json  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Print (and with --out write) the summary; exit status 2 and one line on a bad run."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("runs", nargs="+", metavar="RUN_DIR", help="scripts/train.py runs of one setting, one per seed")
    add_out(parser, None, "write the summary to this JSON file")
    add_quiet(parser)
    args = parser.parse_args(argv)
    if args.out is not None:
        check_output_path(parser, args.out)
    try:
        summary = seed_summary(args.runs)
    except (FileNotFoundError, ValueError) as err:
        parser.error(str(err))
    say = echo(args.quiet)
    for r in summary["runs"]:
        say(f"{r['run']}: seed {r['seed']}, {r['total_timesteps']} steps, {r['wall_time_s'] / 60:.1f} min: "
            f"success {r['success_rate']:.1%}, collisions {r['collision_rate']:.1%}")
    for name in ("success_rate", "collision_rate"):
        s = summary[name]
        lo, hi = s["t_interval_95"]
        plo, phi = s["pooled_wilson_95"]
        say(f"{name}: mean {s['mean']:.1%} over {summary['n_runs']} runs (t 95 %: {lo:.1%}-{hi:.1%}; "
            f"pooled Wilson 95 %: {plo:.1%}-{phi:.1%}; runs {s['min']:.1%}-{s['max']:.1%})")
    if args.out is not None:
        atomic_write_json(Path(args.out), summary)
        say(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
