"""The project's seed ranges: every use of scenario seeds draws from its own, disjoint range.

``env.reset(seed=s)`` fixes the scenario, so two uses that shared a seed would share a scenario.
Training envs are seeded below ``TRAINING_MAX`` (SB3 gives worker ``i`` the seed ``seed + i``);
the other ranges are ``[start, start + RANGE_SIZE)``.
"""

from __future__ import annotations

__all__ = ["TRAINING_MAX", "RANGE_SIZE", "SEED_STARTS", "EVALUATION_RANGES", "seed_range", "range_span"]

TRAINING_MAX = 100_000
RANGE_SIZE = 100_000
SEED_STARTS = {
    "scp_runs": 100_000,  # scripts/run_scp.py and the policy benchmark
    "demos": 200_000,  # expert demonstrations for behaviour cloning
    "agent_eval": 300_000,  # periodic and final evaluation while training agents
    "dagger": 400_000,  # a learner's own episodes, relabelled by the expert (agents/dagger.py)
    "comparison": 1_000_000,  # the comparison's scenario suite
}
# The ranges evaluations draw from: agents' periodic and final evaluations, the comparison's suite
# (nothing an agent learns from may come from them).
EVALUATION_RANGES = ("agent_eval", "comparison")


def range_span(use: str) -> tuple[int, int]:
    """The seeds [start, stop) of the range for ``use`` (a key of ``SEED_STARTS``)."""
    if use not in SEED_STARTS:
        raise ValueError(f"use={use!r} is not one of {sorted(SEED_STARTS)}")
    return SEED_STARTS[use], SEED_STARTS[use] + RANGE_SIZE


def seed_range(use: str, n: int, offset: int = 0) -> list[int]:
    """``n`` consecutive seeds of the range for ``use`` (a key of ``SEED_STARTS``), from ``offset``."""
    if use not in SEED_STARTS:
        raise ValueError(f"use={use!r} is not one of {sorted(SEED_STARTS)}")
    if n < 0 or offset < 0 or offset + n > RANGE_SIZE:
        raise ValueError(f"n={n}, offset={offset} must fit in the range of {RANGE_SIZE} seeds")
    start = SEED_STARTS[use] + offset
    return list(range(start, start + n))
