#!/usr/bin/env python
"""Rewrite the README's results table from the comparison's JSON.

    python scripts/results_table.py [--json results/comparison/comparison.json] [--out README.md]

Replaces the lines between ``<!-- results-table:start -->`` and ``<!-- results-table:end -->`` in
--out with the table of ``nao_reach_compare.readme.readme_table`` (atomically); exit status 2
with one line when the JSON or the markers are missing.
"""

from __future__ import annotations

import sys

from nao_reach_compare.readme import main

if __name__ == "__main__":
    sys.exit(main())
