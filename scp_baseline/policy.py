"""The SCP planner as a policy in NaoReachBox-v0 / NaoReachMovingBox-v0 (stable-baselines3's predict).

The policy reads joint angles, target and boxes from the observation (nothing privileged),
plans a joint trajectory to the target with the planner's terminal workspace constraint and
whole-arm clearance constraints (elbow, wrist and hand points and the middles of the upper arm
and forearm, margins from the link shapes), and tracks it with normalised velocity actions, one
knot per control step: it aims at the next knot only once the arm has caught up with the current
one, never faster than the plan. It replans in receding horizon every ``replan_every`` steps, and
at once when a box has moved so that the plan's next knots no longer keep clear of it: the next
``replan_knots`` knots, from where the arm is to a knot of the previous plan, warm-started from
the previous plan shifted to the current step (the whole
horizon only if that fails and the previous plan is no longer clear). A plan is only followed if
it is feasible under the true kinematics and keeps the arm's capsules clear of every box and the
torso between the knots too; otherwise the policy keeps the rest of its last plan if that is
still clear, or goes back along the path it has travelled if that is clear (a moving box can run
into an arm that holds still), or holds still and tries a fresh plan every ``retry_every``
steps, and its state says why.

A first plan tries the straight joint-space lines to a few IK solutions of the target as initial
guesses, then paths round the boxes through one or two via configurations (``guesses``), then
every way round each box (the planner's multistart over box faces), in tiers of
decreasing margins (1.5 cm, 1 cm, then 5 mm for targets close to a box). A move that would not
fit in the horizon at the planned speed is planned faster.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any, Optional

import numpy as np

from nao_reach_env.controller import SOLVER_GUARD_BAND
from nao_reach_env.geometry import arm_box_clearance
from nao_reach_env.box import boxes_to_array
from nao_reach_env.ik import hand_ik_solutions
from nao_reach_env.observation import ObservationLayout
from nao_reach_env.robot_spec import (LINK_CAPSULES, LOWER_RAD, MAX_SPEED_RAD_S, N_JOINTS, TORSO_CENTER_M,
                                      TORSO_HALF_EXTENTS_M, UPPER_RAD)

from .blas import single_threaded
from .fastkin import arm_point_positions
from .guesses import path_knots, path_steps, planner_clearance, via_paths
from .optimizer import Planner, PlanResult, PlanStatus
from .problem import Clearance, KnotBoxes, ObjectiveWeights, ObstacleBox, PlannerSettings, PlanningProblem

__all__ = ["SCPPolicyConfig", "PolicyState", "SCPPolicy"]


@dataclass(frozen=True)
class SCPPolicyConfig:
    """Settings of the SCP policy.

    n_knots: knots per plan, one per control step (the horizon is n_knots * control period).
    planned_speed_fraction: the plan's per-knot step limit, as a fraction of the speed limits
        (below 1 so the torque- and acceleration-limited arm can follow it).
    max_planned_speed_fraction, arrival_fraction: a first plan whose straight line at the planned
        speed would not reach the goal within arrival_fraction of the horizon moves faster, up to
        this fraction of the speed limits (long moves would otherwise not fit in the horizon).
    replan_every: replan after this many steps (receding horizon); also when a box moved more
        than ``moved_tolerance_m`` since the plan was made or last checked and the plan's next
        ``replan_knots`` knots no longer keep clear of it.
    retry_every: while holding still for want of a safe plan, or retreating, plan afresh this often.
    safety_margin_m: the planned points' clearance beyond their link's radius and the env's
        collision margin (per axis, as the planner's box rows are).
    fallback_safety_margin_m: if no first plan is safe, the straight-line guesses are tried once
        more with this smaller margin (the capsule check stays as strict); None: no second try.
    tight_safety_margin_m, tight_tracking_allowance_m: the last tier of first plans (straight
        lines, then every way round) with these smaller margins, for targets close to a box
        (the paper's final configuration keeps the forearm 1.5 cm from it); None: no such tier.
    torso_safety_margin_m: the planned points' safety margin from the torso (smaller than from
        the boxes: arms start close to it).
    tracking_allowance_m: a plan is followed only if the capsules keep the collision margin plus
        this much from every box along it (room for the arm lagging behind its plan).
    pull_weight: weight of the soft pull of the hand to the target at every knot, which makes
        the arm arrive early rather than at the horizon's end.
    pull_every: the pull is on every pull_every-th knot only (fewer rows, faster subproblems).
    replan_knots: a replan re-optimises this many knots ahead (to a knot of the previous plan,
        the rest kept), a small problem; the whole horizon is replanned only if that fails and
        the previous plan is no longer clear.
    replan_reference_weight: the l1 weight (per rad, the paper's gamma) that keeps a replan near
        the shifted previous plan, its timing included (without it the velocity objective would
        spread what is left of the motion over the whole window at every replan).
    via_plans, via_samples, via_clearance_m, via_max_knots: when the straight lines fail, up to
        via_plans plans (per tier) start from paths through one or two via configurations that
        keep via_clearance_m beyond the planner's rows (searched among via_samples seeded random
        configurations and the hand beside each box face), with horizons of up to via_max_knots.
    settings, replan_settings: the planner's settings for a first plan and for a warm-started replan.
    """

    n_knots: int = 50
    planned_speed_fraction: float = 0.35
    max_planned_speed_fraction: float = 0.7
    arrival_fraction: float = 0.6
    replan_every: int = 5
    retry_every: int = 25
    moved_tolerance_m: float = 0.003
    safety_margin_m: float = 0.015
    fallback_safety_margin_m: Optional[float] = 0.01
    collision_margin_m: float = 0.005
    target_tolerance_m: float = 0.004
    max_ik_solutions: int = 2
    pull_weight: float = 0.005
    pull_every: int = 5
    replan_knots: int = 15
    replan_reference_weight: float = 1.0
    catch_up_fraction: float = 1.0
    tracking_allowance_m: float = 0.01
    tight_safety_margin_m: Optional[float] = 0.005
    torso_safety_margin_m: float = 0.002
    tight_tracking_allowance_m: float = 0.003
    check_samples: int = 4
    via_plans: int = 3
    via_samples: int = 400
    via_clearance_m: float = 0.003
    via_max_knots: int = 100
    settings: PlannerSettings = field(default_factory=lambda: PlannerSettings(
        model="first_order", trust_region="adaptive", max_iterations=30))
    replan_settings: PlannerSettings = field(default_factory=lambda: PlannerSettings(
        model="first_order", trust_region="adaptive", max_iterations=2, check_between_knots=False))
    weights: ObjectiveWeights = field(default_factory=lambda: ObjectiveWeights(
        l1_reference=0.0, velocity=1.0, slack_per_m=100.0))

    def __post_init__(self) -> None:
        if int(self.n_knots) != self.n_knots or self.n_knots < 2:
            raise ValueError(f"n_knots={self.n_knots} must be an integer >= 2")
        if not 0 < self.planned_speed_fraction <= 1:
            raise ValueError(f"planned_speed_fraction={self.planned_speed_fraction} must be in (0, 1]")
        if int(self.replan_knots) != self.replan_knots or self.replan_knots < 3:
            raise ValueError(f"replan_knots={self.replan_knots} must be an integer >= 3")
        if int(self.pull_every) != self.pull_every or self.pull_every < 1:
            raise ValueError(f"pull_every={self.pull_every} must be a positive integer")
        if int(self.replan_every) != self.replan_every or self.replan_every < 1:
            raise ValueError(f"replan_every={self.replan_every} must be a positive integer")
        if self.replan_knots < self.replan_every:
            # A moved box is checked against the next replan_knots knots only: the arm must not
            # get further before the scheduled replan checks the whole plan.
            raise ValueError(f"replan_knots={self.replan_knots} must be >= replan_every={self.replan_every}")
        for name in ("via_plans", "via_samples"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 0:
                raise ValueError(f"{name}={getattr(self, name)} must be a non-negative integer")
        if int(self.via_max_knots) != self.via_max_knots or self.via_max_knots < self.n_knots:
            raise ValueError(f"via_max_knots={self.via_max_knots} must be an integer >= n_knots={self.n_knots}")
        for name in ("moved_tolerance_m", "safety_margin_m", "collision_margin_m", "target_tolerance_m",
                     "via_clearance_m"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ValueError(f"{name}={getattr(self, name)} must be non-negative")


@dataclass
class PolicyState:
    """What the policy keeps between steps of one episode (returned as SB3's ``state``)."""

    plan_rad: Optional[np.ndarray] = None  # (T + 1, 4): the configuration now, then the knots ahead
    index: int = 0  # knot of plan_rad the arm should be at now
    boxes: Optional[np.ndarray] = None  # (n, 6) boxes the whole plan was checked against
    seen_boxes: Optional[np.ndarray] = None  # boxes its next knots were last checked against, if later
    goal_m: Optional[np.ndarray] = None
    steps_since_plan: int = 0
    reason: str = "no plan yet"
    holding: bool = False
    held_steps: int = 0
    n_plans: int = 0
    margins: Optional[dict] = None  # the point margins the plan was made with
    allowance_m: Optional[float] = None  # and the capsule check's tracking allowance
    max_step_rad: Optional[np.ndarray] = None  # and its per-knot step limit
    visited: list = field(default_factory=list)  # the configurations of the episode so far
    retreating: bool = False  # following the visited path back towards the start
    retreat_steps: int = 0
    last_status: str = ""
    decision_s: list = field(default_factory=list)


def _point_margins(safety_margin_m: float, collision_margin_m: float) -> dict[str, float]:
    """Clearance of each planned point: its link's capsule radius, the collision margin and a safety margin."""
    radius = {c.link: c.radius_m for c in LINK_CAPSULES}
    extra = collision_margin_m + safety_margin_m
    return {"hand": radius["RWrist"] + extra, "wrist": max(radius["RWrist"], radius["RForeArm"]) + extra,
            "elbow": max(radius["RBicep"], radius["RForeArm"]) + extra,
            "upper_arm_mid": radius["RBicep"] + extra, "forearm_mid": radius["RForeArm"] + extra}


class SCPPolicy:
    """Receding-horizon SCP planning as a policy with SB3's ``predict``.

    Args:
        env: an env (or VecEnv) of NaoReachBox / NaoReachMovingBox; its control period and number
            of box slots are read from it. Alternatively give ``control_dt_s`` and ``n_obstacles``.
        config: the policy's settings.
    """

    def __init__(self, env: Any = None, config: SCPPolicyConfig | None = None, *,
                 control_dt_s: float | None = None, n_obstacles: int | None = None) -> None:
        self.config = config or SCPPolicyConfig()
        base = None
        if env is not None:
            base = env.unwrapped if hasattr(env, "unwrapped") else None
            if base is None or not hasattr(base, "control_dt_s"):
                base = env.get_attr("unwrapped", 0)[0] if hasattr(env, "get_attr") else None
            if base is None and hasattr(env, "envs"):
                base = env.envs[0].unwrapped
        self.control_dt_s = float(control_dt_s if control_dt_s is not None else base.control_dt_s)
        self.n_obstacles = int(n_obstacles if n_obstacles is not None else base.n_obstacles)
        self.layout = ObservationLayout(self.n_obstacles)
        # Per knot, no joint moves more than the planned fraction of its speed limit.
        self.max_step_rad = self.config.planned_speed_fraction * MAX_SPEED_RAD_S * self.control_dt_s
        self.speed_scale = SOLVER_GUARD_BAND * MAX_SPEED_RAD_S  # an action of 1 commands this
        self.margins = _point_margins(self.config.safety_margin_m, self.config.collision_margin_m)
        fallback = self.config.fallback_safety_margin_m
        self.fallback_margins = None if fallback is None else _point_margins(fallback, self.config.collision_margin_m)
        tight = self.config.tight_safety_margin_m
        self.tight_margins = None if tight is None else _point_margins(tight, self.config.collision_margin_m)
        # The torso is an obstacle too; the env counts arm-torso contacts as collisions.
        self._torso = ObstacleBox(np.array(TORSO_CENTER_M), np.array(TORSO_HALF_EXTENTS_M))
        self.planner = Planner(self.config.settings)
        self.replanner = Planner(self.config.replan_settings)

    # ------------------------------------------------------------------ SB3 API
    def predict(self, observation: dict[str, np.ndarray], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for one observation or a batch; ``state`` carries one PolicyState per env.

        ``ValueError`` on a malformed observation: not a dict with ``observation`` and
        ``desired_goal``, a wrong shape for this env's layout, NaN or infinity, or a box slot that
        is not a valid box (NaN, zero or negative half extents).
        """
        if not isinstance(observation, dict) or not {"observation", "desired_goal"} <= set(observation):
            raise ValueError(f"observation must be a dict with 'observation' and 'desired_goal', not "
                             f"{type(observation).__name__}"
                             + (f" with keys {sorted(observation)}" if isinstance(observation, dict) else ""))
        try:
            vec = np.asarray(observation["observation"], dtype=np.float64)
            goal = np.asarray(observation["desired_goal"], dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError("observation['observation'] and ['desired_goal'] must be numeric arrays") from None
        single = vec.ndim == 1
        vec, goal = (vec[None], goal[None]) if single else (vec, goal)
        size = self.layout.size
        if vec.ndim != 2 or vec.shape[1] != size or goal.shape != (vec.shape[0], 3):
            raise ValueError(f"observation['observation'] has shape {np.shape(observation['observation'])} and "
                             f"['desired_goal'] {np.shape(observation['desired_goal'])}; expected ({size},) and "
                             f"(3,), or a batch of them, for n_obstacles={self.n_obstacles}")
        if not (np.isfinite(vec).all() and np.isfinite(goal).all()):
            raise ValueError("observation contains NaN or infinity")
        batch = {"observation": vec, "desired_goal": goal}
        n = vec.shape[0]
        states = list(state) if state is not None else [None] * n
        if len(states) != n:
            raise ValueError(f"state has {len(states)} entries for a batch of {n} observations")
        if episode_start is not None:
            starts = np.atleast_1d(episode_start)
            if starts.shape != (n,):
                raise ValueError(f"episode_start has shape {starts.shape}; expected ({n},)")
            states = [None if bool(starts[i]) else states[i] for i in range(n)]
        actions = np.zeros((n, N_JOINTS), dtype=np.float32)
        for i in range(n):
            if states[i] is None:
                states[i] = PolicyState()
            t0 = time.perf_counter()
            with single_threaded():
                actions[i] = self._act(batch["observation"][i], batch["desired_goal"][i], states[i])
            states[i].decision_s.append(time.perf_counter() - t0)
        return (actions[0] if single else actions), tuple(states)

    # ------------------------------------------------------------------ internals
    def _parse(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and the used box slots, (n, 6) rows of `Box.as_array`, through the env's layout."""
        parts = self.layout.unpack(observation)
        boxes = boxes_to_array(self.layout.boxes_of(observation))  # ValueError on a malformed slot
        return parts.q_rad, boxes

    def _problem(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray,
                 margins: dict[str, float] | None = None, step: np.ndarray | None = None,
                 n_knots: int | None = None, torso_from_start: bool = False) -> PlanningProblem:
        c = self.config
        margins = self.margins if margins is None else margins
        T = c.n_knots if n_knots is None else int(n_knots)
        # The soft pull on every pull_every-th knot (and the last): as strong an incentive to
        # arrive early, with a fifth of the rows.
        knots = np.arange(1, T + 1)
        pulled = ((knots % c.pull_every == 0) | (knots == T))[:, None] & np.ones(3, dtype=bool)
        return PlanningProblem(
            theta_init_rad=np.clip(q, LOWER_RAD, UPPER_RAD), n_knots=T, target_m=goal,
            target_tolerance_m=c.target_tolerance_m, max_step_rad=self.max_step_rad if step is None else step,
            obstacles=tuple(ObstacleBox(b[:3], b[3:]) for b in boxes)
            + (self._torso_for(margins, q if torso_from_start else None),),
            clearances=tuple(Clearance(p, m) for p, m in margins.items()),
            corridors=(KnotBoxes("hand", np.where(pulled, goal - c.target_tolerance_m, -np.inf),
                                 np.where(pulled, goal + c.target_tolerance_m, np.inf),
                                 weight=c.pull_weight, soft=True),),
            weights=c.weights)

    def _step_for(self, q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
        """The per-knot step limit of a plan from q towards q_goal: the planned speed fraction,
        raised (up to ``max_planned_speed_fraction``) if the straight line at that speed would
        not reach q_goal within ``arrival_fraction`` of the horizon."""
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        return self._speed_fraction(np.max(np.abs(q_goal - q) / per_knot)) * per_knot

    def _speed_fraction(self, full_speed_steps: float) -> float:
        """The fraction of the speed limits to plan a path at that takes ``full_speed_steps``
        steps at full speed: the planned fraction, or more (up to the maximum) if the path would
        not end within ``arrival_fraction`` of the horizon."""
        c = self.config
        need = full_speed_steps / (c.arrival_fraction * c.n_knots)
        return min(max(c.planned_speed_fraction, need), max(c.max_planned_speed_fraction, c.planned_speed_fraction))

    def _torso_for(self, margins: dict[str, float], q: np.ndarray | None = None) -> ObstacleBox:
        """The torso as the planner sees it: shrunk by the points' safety margin beyond
        ``torso_safety_margin_m``, so that the torso keeps only that much (the arm may start
        6 mm from it, as in the paper's start, and the capsule check holds it to the collision
        margin only); and, given the configuration q the plan starts from, shrunk further if q
        itself would break the planner's torso rows (their per-axis margins are coarser than
        the capsules), so that a plan from q starts feasible."""
        radius = {c.link: c.radius_m for c in LINK_CAPSULES}
        safety = margins["hand"] - radius["RWrist"] - self.config.collision_margin_m
        shrink = max(safety - self.config.torso_safety_margin_m, 0.0)
        half = np.maximum(self._torso.half_extents - shrink, 1e-3)
        if q is not None:
            names = tuple(margins)
            pos = arm_point_positions(np.asarray(q, dtype=float)[None], names)[:, 0]  # (P, 3)
            beyond = (np.abs(pos - self._torso.center) - half).max(axis=-1) - np.array([margins[n] for n in names])
            half = np.maximum(half - max(-beyond.min(), 0.0) - (1e-3 if beyond.min() < 0 else 0.0), 1e-3)
        return ObstacleBox(self._torso.center, half)

    def _guess(self, q: np.ndarray, q_goal: np.ndarray, step: np.ndarray | None = None) -> np.ndarray:
        """The straight joint-space line to q_goal at the step limit, then held there."""
        step = self.max_step_rad if step is None else step
        steps = np.ceil(np.max(np.abs(q_goal - q) / step))
        frac = np.minimum(np.arange(1, self.config.n_knots + 1) / max(steps, 1.0), 1.0)
        return q + frac[:, None] * (q_goal - q)

    def _within_steps(self, q: np.ndarray, knots: np.ndarray, step: np.ndarray | None = None) -> np.ndarray:
        """``knots`` moved, in order, so that no step from q exceeds the per-knot step limit."""
        step = self.max_step_rad if step is None else step
        out = np.empty_like(knots)
        prev = q
        for t, k in enumerate(knots):
            prev = prev + np.clip(k - prev, -step, step)
            out[t] = prev
        return out

    def _safe(self, full: np.ndarray, boxes: np.ndarray, allowance_m: Optional[float] = None) -> bool:
        """The whole arm (its capsules) keeps the collision margin from every box and from the
        torso along the plan, between knots too."""
        s = self.config.check_samples
        a = np.arange(s) / s
        dense = (full[:-1, None, :] * (1 - a)[:, None] + full[1:, None, :] * a[:, None]).reshape(-1, 4)
        dense = np.vstack([dense, full[-1:]])
        allowance = self.config.tracking_allowance_m if allowance_m is None else allowance_m
        margin = self.config.collision_margin_m + allowance
        # The boxes and the torso in one call (the capsules are computed once).
        centers = np.vstack([boxes[:, :3], self._torso.center]) if len(boxes) else self._torso.center[None]
        halves = np.vstack([boxes[:, 3:], self._torso.half_extents]) if len(boxes) else self._torso.half_extents[None]
        clearance = arm_box_clearance(dense, centers, halves)  # (samples, boxes + torso)
        if clearance[:, -1].min() <= self.config.collision_margin_m:
            return False
        return len(boxes) == 0 or bool(clearance[:, :-1].min() > margin)

    def _accept(self, result: PlanResult, q: np.ndarray, boxes: np.ndarray,
                allowance_m: Optional[float] = None) -> Optional[np.ndarray]:
        if not result.success:
            return None
        full = np.vstack([q, result.trajectory_rad])
        return full if self._safe(full, boxes, allowance_m) else None

    def _via_attempts(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, candidates: np.ndarray,
                      margins: dict[str, float]) -> list[tuple]:
        """Plans seeded with paths round the boxes (``guesses.via_paths``), at most ``via_plans``:
        (problem, initial guess, step limit) each, the horizon lengthened (up to ``via_max_knots``)
        if the path does not fit at the fastest planned speed. Their torso rows are relaxed to
        what the start configuration keeps (``_torso_for``), so that the guess starts feasible."""
        c = self.config
        if c.via_plans <= 0:
            return []
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        found: list[np.ndarray] = []
        clearance = planner_clearance(self._problem(q, goal, boxes, margins, per_knot, torso_from_start=True),
                                      c.via_clearance_m)
        for k, q_goal in enumerate(candidates):
            found += via_paths(q, q_goal, clearance, boxes, per_knot, n_samples=c.via_samples,
                               max_paths=c.via_plans, seed=k)
        lengths = [path_steps(p, per_knot) for p in found]  # at full speed
        attempts = []
        for i in np.argsort(lengths, kind="stable")[: c.via_plans]:
            path, length = found[i], lengths[i]
            frac = self._speed_fraction(length)
            step = frac * per_knot
            T = max(c.n_knots, int(np.ceil(length / frac / c.arrival_fraction)))
            if T > c.via_max_knots:
                continue
            guess = path_knots(path, step, T)
            if guess is not None:
                attempts.append((self._problem(q, goal, boxes, margins, step, T, torso_from_start=True), guess, step))
        return attempts

    def _full_plan(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, st: PolicyState) -> Optional[np.ndarray]:
        """Plan from scratch, keeping the first safe plan. In each tier of margins: from the
        straight lines to a few IK solutions (the nearest first), then from paths round the boxes
        through via configurations; in the first and last tiers then every way round each box
        (face hints) from the nearest."""
        # IK to a quarter of the target tolerance: near the joint limits the projected IK stops
        # a fraction of a millimetre short, which the terminal constraint's tolerance absorbs.
        candidates = hand_ik_solutions(goal, tolerance_m=0.25 * self.config.target_tolerance_m,
                                       near_rad=q)[: self.config.max_ik_solutions]
        if len(candidates) == 0:
            st.last_status = "target unreachable"
            return None
        steps = [self._step_for(q, q_goal) for q_goal in candidates]
        guesses = [self._guess(q, q_goal, step) for q_goal, step in zip(candidates, steps)]
        c = self.config
        tiers = [(self.margins, c.tracking_allowance_m, True)]
        if self.fallback_margins is not None:
            tiers.append((self.fallback_margins, c.tracking_allowance_m, False))
        if self.tight_margins is not None:
            tiers.append((self.tight_margins, c.tight_tracking_allowance_m, True))

        def attempts():  # lazily: the via paths are only searched for if the lines fail
            for margins, allowance, multistart in tiers:
                for g, step in zip(guesses, steps):
                    yield self._problem(q, goal, boxes, margins, step), g, None, margins, allowance, step
                for problem, g, step in self._via_attempts(q, goal, boxes, candidates, margins):
                    yield problem, g, None, margins, allowance, step
                if multistart:
                    yield (self._problem(q, goal, boxes, margins, steps[0]), guesses[0], "multistart",
                           margins, allowance, steps[0])

        for problem, guess, how, margins, allowance, step in attempts():
            st.margins, st.allowance_m, st.max_step_rad = margins, allowance, step
            if how == "multistart":
                result = self.planner.plan_multistart(problem, guess, stop_at_first_success=True)
            else:
                result = self.planner.plan(problem, guess)
            st.n_plans += 1
            st.last_status = result.status.value
            full = self._accept(result, q, boxes, allowance)
            if full is not None:
                return full
            if result.success:
                st.last_status = "plan cuts a box between knots"
        return None

    def _margins_in_use(self, st: PolicyState) -> dict[str, float]:
        return self.margins if st.margins is None else st.margins

    def _step_in_use(self, st: PolicyState) -> np.ndarray:
        return self.max_step_rad if st.max_step_rad is None else st.max_step_rad

    def _replan(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, st: PolicyState) -> Optional[np.ndarray]:
        """Warm-started replan of the whole horizon from the previous plan shifted to the current step."""
        rest = st.plan_rad[st.index + 1:]
        T = self.config.n_knots
        guess = np.vstack([rest, np.repeat(st.plan_rad[-1:], max(T - len(rest), 0), axis=0)])[:T]
        guess = self._within_steps(q, guess, self._step_in_use(st))
        result = self.replanner.plan(self._problem(q, goal, boxes, self._margins_in_use(st), self._step_in_use(st)),
                                     guess)
        st.n_plans += 1
        st.last_status = result.status.value
        return self._accept(result, q, boxes, st.allowance_m)

    def _replan_window(self, q: np.ndarray, boxes: np.ndarray, st: PolicyState) -> Optional[np.ndarray]:
        """Receding-horizon replan of the next ``replan_knots`` knots only, warm-started from the
        previous plan shifted to the current step: from q to the previous plan's knot
        ``replan_knots`` ahead, the rest kept as it was (if the step limits cannot reach that knot
        from where the arm is, one knot less far). A small fixed-final problem, so a replan costs
        a few milliseconds."""
        W = self.config.replan_knots
        rest = st.plan_rad[st.index + 1:]
        if len(rest) == 0:
            rest = st.plan_rad[-1:]
        same_boxes = st.boxes is not None and len(boxes) == len(st.boxes) and (
            len(boxes) == 0 or np.abs(boxes - st.boxes).max() <= 1e-9)
        # Knots the arm is behind its plan (it accelerates at a bounded rate): the window ends
        # that many knots less far, so its steps are not all pinned at the step limit.
        step = self._step_in_use(st)
        lag = int(np.ceil(np.max(np.abs(st.plan_rad[st.index] - q) / step) - 1e-9))
        result = None
        for end in (min(W - lag, len(rest)) - 1, min(W - lag - 1, len(rest)) - 1):
            end = max(end, 0)
            final, tail = rest[end], rest[end + 1:]
            guess = np.vstack([rest[:end + 1], np.repeat(final[None], W - end - 1, axis=0)])
            guess = self._within_steps(q, guess, step)
            problem = PlanningProblem(
                theta_init_rad=np.clip(q, LOWER_RAD, UPPER_RAD), n_knots=W, theta_final_rad=final,
                max_step_rad=step,
                obstacles=tuple(ObstacleBox(b[:3], b[3:]) for b in boxes) + (self._torso_for(self._margins_in_use(st)),),
                clearances=tuple(Clearance(p, m) for p, m in self._margins_in_use(st).items()),
                weights=replace(self.config.weights, l1_reference=self.config.replan_reference_weight),
                reference_rad=guess)
            result = self.replanner.plan(problem, guess)
            st.n_plans += 1
            st.last_status = result.status.value
            if result.status != PlanStatus.SUBPROBLEM_INFEASIBLE:
                break
        if not result.success:
            return None
        window = np.vstack([q, result.trajectory_rad])
        full = np.vstack([window, tail])
        # The rest of the plan was checked against these very boxes: check only what changed.
        if same_boxes and len(tail):
            return full if self._safe(np.vstack([window, tail[:1]]), boxes, st.allowance_m) else None
        return full if self._safe(full, boxes, st.allowance_m) else None

    def _retreat(self, q: np.ndarray, boxes: np.ndarray, st: PolicyState) -> Optional[np.ndarray]:
        """The path travelled so far, backwards, if it is clear of the boxes where they are now.

        A moving box's whole sweep keeps clear of the start configuration (the env's guarantee),
        so going back along the travelled path is a way out when the box comes at the arm and no
        plan forward is safe; holding still is not (the box may run into the arm)."""
        if len(st.visited) < 2:
            return None
        back = np.array(st.visited[::-1])
        full = np.vstack([q, self._within_steps(q, back, self._step_in_use(st))])
        return full if self._safe(full, boxes, st.allowance_m) else None

    def _adopt(self, st: PolicyState, full: np.ndarray, boxes: np.ndarray, goal: np.ndarray, why: str) -> None:
        st.retreating = False
        st.plan_rad, st.index, st.boxes, st.seen_boxes, st.goal_m = full, 0, boxes.copy(), None, goal.copy()
        st.steps_since_plan, st.reason, st.holding, st.held_steps = 0, why, False, 0

    def _act(self, observation: np.ndarray, goal: np.ndarray, st: PolicyState) -> np.ndarray:
        q, boxes = self._parse(observation)
        goal = np.asarray(goal, dtype=float)
        c = self.config
        new_goal = st.goal_m is None or not np.allclose(goal, st.goal_m, atol=1e-6)
        seen = st.boxes if st.seen_boxes is None else st.seen_boxes
        moved = (seen is not None and (len(boxes) != len(seen) or
                 (len(boxes) and np.abs(boxes - seen).max() > c.moved_tolerance_m)))
        if st.goal_m is None or new_goal:
            full = self._full_plan(q, goal, boxes, st)
            if full is not None:
                self._adopt(st, full, boxes, goal, "planned")
            else:
                st.reason, st.holding, st.goal_m = f"no safe plan ({st.last_status}): holding still", True, goal.copy()
                st.boxes, st.seen_boxes = boxes.copy(), None
        elif st.holding:
            st.held_steps += 1
            if st.held_steps % c.retry_every == 0:
                full = self._full_plan(q, goal, boxes, st)
                if full is not None:
                    self._adopt(st, full, boxes, goal, "planned after holding")
                st.boxes, st.seen_boxes = boxes.copy(), None
        elif st.retreating and st.retreat_steps > 0 and st.retreat_steps % c.retry_every == 0:
            st.retreat_steps += 1
            full = self._full_plan(q, goal, boxes, st)
            if full is not None:
                self._adopt(st, full, boxes, goal, "planned after retreating")
        elif (moved and st.steps_since_plan < c.replan_every and not st.retreating
              and self._safe(np.vstack([q, st.plan_rad[st.index:st.index + c.replan_knots + 1]]), boxes,
                             st.allowance_m)):
            # A box moved, but the way from where the arm is along the plan's next replan_knots
            # knots (at least as far as the arm can follow before the scheduled replan, which
            # checks the whole plan against the boxes as they are then) keeps clear of it where
            # it is now: no need to replan yet (the check is a few milliseconds, a replan ten).
            # The whole plan was checked against st.boxes, the next knots against these.
            st.seen_boxes, st.reason = boxes.copy(), "box moved; the plan is still clear"
        elif moved or st.steps_since_plan >= c.replan_every:
            why = " (box moved)" if moved else ""
            full = self._replan_window(q, boxes, st)
            if full is not None:
                retreating = st.retreating  # a replan of a retreat goes on retreating
                self._adopt(st, full, boxes, goal, ("replanned the retreat" if retreating else "replanned") + why)
                st.retreating = retreating
            else:
                rest = st.plan_rad[st.index:] if st.plan_rad is not None else None
                if rest is not None and len(rest) >= 1 and self._safe(rest, boxes, st.allowance_m):
                    st.reason, st.holding = f"replan failed ({st.last_status}): keeping the last safe plan", False
                    st.boxes, st.seen_boxes, st.steps_since_plan = boxes.copy(), None, 0
                elif (full := self._replan(q, goal, boxes, st)) is not None:
                    self._adopt(st, full, boxes, goal, "replanned the whole horizon" + why)
                elif (full := self._retreat(q, boxes, st)) is not None:
                    self._adopt(st, full, boxes, goal, f"replan failed ({st.last_status}), last plan unsafe: "
                                "retreating along the path travelled")
                    st.retreating, st.retreat_steps = True, 0
                else:
                    st.reason, st.holding = f"replan failed ({st.last_status}), last plan unsafe: holding still", True
                    st.boxes, st.seen_boxes = boxes.copy(), None
        st.visited.append(q.copy())
        if st.retreating:
            st.retreat_steps += 1
        if st.holding or st.plan_rad is None:
            return np.zeros(N_JOINTS, dtype=np.float32)
        # Track: follow the plan's path, moving the aim one knot on only once the arm has caught
        # up with the current one (a torque-limited arm lags; waiting keeps it on the checked path).
        step = self._step_in_use(st)
        if np.all(np.abs(st.plan_rad[st.index] - q) <= c.catch_up_fraction * step):
            st.index = min(st.index + 1, len(st.plan_rad) - 1)
        st.steps_since_plan += 1
        # Never faster than the plan: a lagging arm that sprints to catch up overshoots the path.
        step = np.clip(st.plan_rad[st.index] - q, -step, step)
        return np.clip(step / self.control_dt_s / self.speed_scale, -1.0, 1.0).astype(np.float32)
