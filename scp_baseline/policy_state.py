"""What ``SCPPolicy`` decides with and keeps between steps: the stages of a decision, what one
decision reads from the observation, the plan followed, the fallback in force, a first-plan
search under way and its attempts, and the per-episode ``PolicyState`` (SB3's ``state``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any, NamedTuple, Optional

import numpy as np

from .problem import PlanningProblem

__all__ = ["Stage", "Decision", "Forecast", "Observed", "PlanLimits", "Plan", "Fallback", "Search", "Attempt",
           "PendingCall", "AttemptRecord", "PolicyState", "SEARCH_HOLD_TOL_RAD", "SEARCH_MOVED_TOL_M"]


# How far the held arm may be from where a resumed search plans from (the hold drifts by about
# 1e-6 rad over 2 s, `nao_reach_env.benchmark.hold_benchmark`).
SEARCH_HOLD_TOL_RAD = 1e-3
# How far moving boxes may have gone from where a search paused under a deadline planned them for
# it to go on (the env's boxes go at most 0.08 m/s, 1.6 mm a step): its plan, made for where
# they were, must then keep clear of where they go from now before it is taken.
SEARCH_MOVED_TOL_M = 0.02


class Stage(str, Enum):
    """The stages of one decision, run in order until one decides (see ``SCPPolicy``)."""

    PLAN = "plan"  # a plan from scratch: for a new target, or every retry_every steps of a fallback
    CHECK = "check"  # a box moved: is the plan's next stretch still clear of the boxes as they are now
    REPLAN = "replan"  # the scheduled or forced replan: the window, the last plan kept, the whole horizon
    RETREAT = "retreat"  # no plan forward is safe: back along the path travelled
    HOLD = "hold"  # nothing safe to follow: stay still (PLAN retries)
    TRACK = "track"  # follow the plan


@dataclass(frozen=True)
class Decision:
    """One step's decision: the stage that made it, the normalised action and why."""

    stage: Stage
    action: np.ndarray
    reason: str


class Forecast(NamedTuple):
    """Where the boxes will be: each box's velocity over the last step (n, 3), and, for a box whose
    two turning points have been seen (it goes to and fro between them), those points (n, 2, 3),
    NaN for the others (None: none seen), and its speed (n,) (None: that of the velocity)."""

    velocity_m_s: np.ndarray
    ends_m: Optional[np.ndarray] = None
    speed_m_s: Optional[np.ndarray] = None

    @property
    def moving(self) -> bool:
        """Whether any box moves."""
        return bool(np.any(self.velocity_m_s))


@dataclass(frozen=True)
class Observed:
    """What one decision reads from the observation (parsed once, through the env's layout)."""

    q_rad: np.ndarray  # (4,) joint angles
    goal_m: np.ndarray  # (3,) target
    boxes: np.ndarray  # (n, 6) the used box slots, rows of ``Box.as_array``
    box_velocity_m_s: np.ndarray  # (n, 3) each box's centre's velocity over the last step (zero at the first)
    qd_rad_s: Optional[np.ndarray] = None  # (4,) the joints' speeds (None: at rest)
    box_ends_m: Optional[np.ndarray] = None  # (n, 2, 3) each box's two turning points, where seen (else NaN)
    box_speed_m_s: Optional[np.ndarray] = None  # (n,) each box's greatest speed seen (with box_ends_m)

    @property
    def forecast(self) -> Forecast:
        """Where the boxes will be (``SCPPolicy._predicted``)."""
        return Forecast(self.box_velocity_m_s, self.box_ends_m, self.box_speed_m_s)


@dataclass(frozen=True)
class PlanLimits:
    """What a plan is made and checked with: the planned points' margins, the capsule check's
    tracking allowance and the per-knot step limit."""

    margins: dict
    allowance_m: float
    max_step_rad: np.ndarray
    rounded: bool = False  # the planned points keep Euclidean margins (PlanningProblem.rounded_obstacles)


@dataclass
class Plan:
    """The plan the arm follows: made by PLAN, REPLAN or RETREAT, checked by CHECK, followed by TRACK."""

    knots_rad: np.ndarray  # (T + 1, 4): the configuration it was made from, then one knot per step
    boxes: np.ndarray  # (n, 6) the boxes the whole plan was checked against
    index: int = 0  # the knot the arm should be at now
    seen_boxes: Optional[np.ndarray] = None  # the boxes CHECK found its next knots clear of, if later
    steps: int = 0  # steps since it was made or last checked whole (REPLAN is due at replan_every)
    step_rad: Optional[np.ndarray] = None  # (T + 1, 4) a per-knot step limit (a retreat's), else the limits'


@dataclass
class Fallback:
    """What the policy does for want of a safe plan forward (RETREAT or HOLD), and for how long."""

    stage: Optional[Stage] = None  # Stage.RETREAT, Stage.HOLD, or None: following a plan forward
    steps: int = 0  # steps since it began (PLAN tries a fresh plan every retry_every)
    reason: str = ""  # why the arm holds (HOLD's decisions to stay still give it)


@dataclass
class Search:
    """A first-plan search under way (``planning_deadline_s``): what it plans from and its
    attempts; or, as ``PolicyState.futile``, the inputs of one that ran out (no attempts)."""

    q_rad: np.ndarray  # (4,) the configuration it plans from
    goal_m: np.ndarray  # (3,)
    boxes: np.ndarray  # (n, 6)
    attempts: Any  # iterator of the attempts not yet made
    motion: Optional["Forecast"] = None  # where the boxes will be
    tried: int = 0  # planner calls made
    solves: int = 0  # subproblem solves made
    failed: set[tuple] = field(default_factory=set)  # ``_attempt_key``s of attempts never feasible
    done_multistart: Any = None  # the key of a multistart with a success (its other hints are skipped)
    pending: Optional["PendingCall"] = None  # the planner call a deadline paused between two solves

    @property
    def moving(self) -> bool:
        """Whether it plans for boxes that move."""
        return self.motion is not None and self.motion.moving

    def matches(self, now: "Observed") -> bool:
        """Whether the arm, the target and the boxes are still those it plans for, the boxes
        moving or standing as they were: boxes standing where they stood, or moving boxes of the
        same sizes at most ``SEARCH_MOVED_TOL_M`` from where they were (the plan it finds is then
        checked against where they go from now, ``SCPPolicy._clear_ahead``)."""
        if not (now.boxes.shape == self.boxes.shape and now.forecast.moving == self.moving
                and np.abs(now.q_rad - self.q_rad).max() <= SEARCH_HOLD_TOL_RAD
                and np.allclose(now.goal_m, self.goal_m, atol=1e-6, rtol=0.0)):
            return False
        if not self.moving:
            return bool(np.allclose(now.boxes, self.boxes, atol=1e-6, rtol=0.0))
        return bool(np.allclose(now.boxes[:, 3:], self.boxes[:, 3:], atol=1e-6, rtol=0.0)
                    and (not len(now.boxes) or np.abs(now.boxes[:, :3] - self.boxes[:, :3]).max() <= SEARCH_MOVED_TOL_M))


class Attempt(NamedTuple):
    """One planner call of a first-plan search: the problem (one knot every ``knot_steps`` control
    steps), its initial guess, how to call the planner (None: once; or ("hints", key, face hints):
    one face hint of a multistart, whose attempts share the key), the plan's limits, and where the
    initial guess came from (``source``: "line", "via", "rrt", or "faces", the planner's ways
    round each box)."""

    problem: PlanningProblem
    guess: np.ndarray
    how: Any
    margins: dict
    allowance_m: float
    step_rad: np.ndarray  # the per-control-step limit of the plan followed
    knot_steps: int
    source: str = "line"



@dataclass
class PendingCall:
    """A planner call of a search under way, which a deadline can pause between two subproblem
    solves: its attempt, its key (``_attempt_key``, None if not kept), its steps
    (``Planner.plan_steps``), and the solves made and wall time taken so far."""

    attempt: Attempt
    key: Optional[tuple]
    steps: Any
    solves: int = 0
    ms: float = 0.0


class AttemptRecord(NamedTuple):
    """One planner call of a first-plan search, as made: its tier (``"first"``, ``"fallback"`` or
    ``"tight"``), the source of its guess (``Attempt.source``), whether its margins were rounded,
    its wall time, the planner's status, whether its plan was the one taken, whether the planner
    called it a success, and its points' penetration of the inflated boxes between the knots
    (``PlanResult.between_knots_violation_m``: NaN where the planner does not measure it)."""

    tier: str
    source: str
    rounded: bool
    ms: float
    status: str
    taken: bool
    success: bool = False
    between_knots_m: float = float("nan")


@dataclass
class PolicyState:
    """What the policy keeps between steps of one episode (returned as SB3's ``state``), by owner.

    ``plan_rad``, ``index``, ``boxes``, ``seen_boxes``, ``max_step_rad``, ``holding`` and
    ``retreating`` read the groups below.
    """

    # PLAN: the target planned for, and the limits of the last plan tried (kept by the replans);
    # whether the boxes' motion has been seen and for how many boxes both turning points (a plan
    # made before is made again once more is known).
    goal_m: Optional[np.ndarray] = None
    motion_seen: bool = False
    ends_known: int = 0
    limits: Optional[PlanLimits] = None
    # The plan being followed (None while holding still).
    plan: Optional[Plan] = None
    # RETREAT and HOLD: the fallback in force, and the configurations of the episode so far.
    fallback: Fallback = field(default_factory=Fallback)
    visited: list = field(default_factory=list)
    # The boxes of the last decision (their motion over a step is the boxes' velocity), each
    # box's last velocity that was not zero and its greatest speed, and the turning points of
    # each box seen so far (``_turning_points``).
    last_boxes: Optional[np.ndarray] = None
    last_box_velocity: Optional[np.ndarray] = None
    box_speed_m_s: Optional[np.ndarray] = None
    box_turns: list = field(default_factory=list)
    # PLAN under a planning deadline: the first-plan search to resume, and when this decision began.
    search: Optional[Search] = None
    # The inputs (arm, target, boxes; no attempts) of the last first-plan search that ran to its
    # end without a plan, among boxes that stand still: the same search again would fail again
    # (it is deterministic, ``_note_futile``).
    futile: Optional[Search] = None
    decision_start_s: float = 0.0
    # The record: the stage that made the last decision and why, planner calls, the last
    # planner status, the wall time of each decision.
    stage: Optional[Stage] = None
    reason: str = "no plan yet"
    n_plans: int = 0
    n_solves: int = 0  # subproblem solves of the first-plan searches
    attempts: list = field(default_factory=list)  # AttemptRecord of every planner call of the first-plan searches
    last_status: str = ""
    decision_s: list = field(default_factory=list)

    @property
    def plan_sources(self) -> list[str]:
        """The source (``Attempt.source``) of each first plan taken, in order."""
        return [r.source for r in self.attempts if r.taken]

    @property
    def plan_rad(self) -> Optional[np.ndarray]:
        """(T + 1, 4): the plan being followed, from the configuration it was made from (None if none)."""
        return None if self.plan is None else self.plan.knots_rad

    @property
    def index(self) -> int:
        """The knot of ``plan_rad`` the arm should be at now."""
        return 0 if self.plan is None else self.plan.index

    @property
    def boxes(self) -> Optional[np.ndarray]:
        """The boxes the whole plan was checked against."""
        return None if self.plan is None else self.plan.boxes

    @property
    def seen_boxes(self) -> Optional[np.ndarray]:
        """The boxes the plan's next knots were last checked against, if later."""
        return None if self.plan is None else self.plan.seen_boxes

    @property
    def max_step_rad(self) -> Optional[np.ndarray]:
        """The per-knot step limit of the plan (None before any plan was tried)."""
        return None if self.limits is None else self.limits.max_step_rad

    @property
    def holding(self) -> bool:
        """Holding still for want of a safe plan."""
        return self.fallback.stage is Stage.HOLD

    @property
    def retreating(self) -> bool:
        """Going back along the path travelled."""
        return self.fallback.stage is Stage.RETREAT
