"""The comparison of the SCP planner, trained RL agents and reference policies on one seeded suite.

    python scripts/compare.py --episodes N --out DIR [--env ID] [--policies ...] [--workers K|auto]
                              [--ray-address ADDR]
    python scripts/compare.py --report-only SRC [--out DIR]
    python scripts/results_table.py [--json DIR/comparison.json] [--out README.md]

:mod:`.policies` names and builds the policies, :mod:`.runner` runs (policy, seed) episodes
serially, in local processes or on Ray, :mod:`.stats` has the intervals, :mod:`.report` writes
the JSON, Markdown, CSV and plots, :mod:`.html_report` the self-contained ``report.html``,
:mod:`.readme` the README's results table, :mod:`.cli` is the command line.
"""

from .policies import (BUILTIN_POLICIES, PolicySpec, build_policy, discover_agents, paper_scp_config,
                       resolve_policies)
from .runner import EpisodeTask, EpisodeWorker, TIMING_FIELDS, make_tasks, run_tasks, without_timing
from .stats import bootstrap_mean_ci, wilson_interval

__all__ = ["BUILTIN_POLICIES", "PolicySpec", "build_policy", "discover_agents", "paper_scp_config",
           "resolve_policies", "EpisodeTask", "EpisodeWorker", "TIMING_FIELDS", "make_tasks", "run_tasks",
           "without_timing", "bootstrap_mean_ci", "wilson_interval"]
