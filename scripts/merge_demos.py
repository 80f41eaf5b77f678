#!/usr/bin/env python
"""Concatenate demonstration files recorded in parallel (same env and policy) into one.

    python scripts/merge_demos.py --out PATH.npz IN1.npz IN2.npz ...
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from nao_reach_env.dataset import concatenate_datasets, load_dataset, save_dataset


def main(argv: list[str] | None = None) -> int:
    """Merge the input datasets; exit status 2 on a bad or mismatched input."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inputs", type=Path, nargs="+", help="demonstration files (.npz)")
    parser.add_argument("--out", type=Path, required=True, help="output .npz file")
    args = parser.parse_args(argv)
    try:
        merged = concatenate_datasets([load_dataset(p) for p in args.inputs])
    except (ValueError, FileNotFoundError) as err:
        print(f"merge_demos.py: error: {err}", file=sys.stderr)
        return 2
    save_dataset(args.out, merged)
    print(f"wrote {args.out}: {len(merged)} transitions, {merged.n_episodes} episodes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
