#!/usr/bin/env python
"""Compare the SCP planner, the trained agents and the reference policies on one seeded scenario suite.

    python scripts/compare.py --episodes N --out DIR [--env ID] [--policies ...] [--workers K|auto]
                              [--ray-address ADDR] [--showcase-seed SEED] [--quiet]
    python scripts/compare.py --report-only SRC [--out DIR]

DIR receives results.json, comparison.json, comparison.md, episodes.csv, the plots and report.html
(one self-contained page); the last line printed is the page's path.

See ``nao_reach_compare`` (the library) and ``python scripts/compare.py --help``.
"""

from __future__ import annotations

import sys

from nao_reach_compare.cli import main

if __name__ == "__main__":
    sys.exit(main())
