#!/usr/bin/env python
"""Concatenate demonstration files recorded in parallel (same env and policy) into one.

    python scripts/merge_demos.py --out PATH.npz IN1.npz IN2.npz ... [--quiet]

Every input is read and checked (the schema as ``nao_reach_env.dataset.load_dataset`` checks it:
array widths, finite values, actions in [-1, 1], episode numbering, the metadata's seeds; then the
same env and policy, disjoint seeds) before the output is written, to a temporary name then renamed.
"""

from __future__ import annotations

import sys
from pathlib import Path

from nao_reach_env.cli import (add_out, add_quiet, check_output_path, echo, load_dataset_arg, make_parser,
                               progress)  # first: PyBullet's banner off stdout

from nao_reach_env.dataset import check_dataset, concatenate_datasets, save_dataset  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    """Merge the input datasets; exit status 2 and one line on a bad or mismatched input."""
    parser = make_parser(__doc__.splitlines()[0], Path(__file__).name)
    parser.add_argument("inputs", nargs="+", help="demonstration files (.npz)")
    add_out(parser, None, "output .npz file", required=True)
    add_quiet(parser)
    args = parser.parse_args(argv)
    check_output_path(parser, args.out)
    datasets = [load_dataset_arg(parser, p, "inputs")
                for p in progress(args.inputs, desc="reading", quiet=args.quiet, final_line=False)]
    try:
        merged = concatenate_datasets(datasets)
        check_dataset(merged, "the merged dataset")
    except ValueError as err:
        parser.error(f"inputs={' '.join(args.inputs)}: {err}")
    save_dataset(args.out, merged)
    echo(args.quiet)(f"wrote {args.out}: {len(merged)} transitions, {merged.n_episodes} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
