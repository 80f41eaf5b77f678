"""The SCP planner as a policy in NaoReachBox-v0 / NaoReachMovingBox-v0 (stable-baselines3's predict).

The policy reads joint angles, target and boxes from the observation (nothing privileged),
plans a joint trajectory to the target with the planner's terminal workspace constraint and
whole-arm clearance constraints (elbow, wrist and hand points and the middles of the upper arm
and forearm, margins from the link shapes), and tracks it with normalised velocity actions, one
knot per control step. A plan is only followed if it is feasible under the true kinematics and
keeps the arm's capsules clear of every box and the torso between the knots too.

Each decision runs stages (``Stage``) from PLAN on; each either decides (a ``Decision``: action
and reason) or hands over to the next:

- PLAN: a plan from scratch for a new target (holding still if there is none), and every
  ``retry_every`` steps of a retreat or a hold (not while the arm, the target and the boxes, all
  still, are those of a search that found nothing). A first plan is searched for in tiers of
  decreasing margins (1.5 cm, 1 cm, then 5 mm for targets close to a box), in passes: in each
  tier the straight joint-space line to the nearest IK solution of the target and the shortest
  path through a roadmap of the joint space (``roadmap``) as initial guesses; then in each tier
  the lines to the other IK solutions, paths round the boxes through one or two via
  configurations, the roadmap to more IK solutions, and a path grown by RRT-Connect
  (``guesses``); then every way round each box (the planner's multistart over box faces); if all
  fail, the tiers again with the margins kept as Euclidean distances rather than along one axis
  (``rounded_tiers``). A move that would not fit in the horizon at the planned speed is planned faster.
  A first plan is optimised on a knot every ``first_plan_knot_steps`` control steps and followed
  one knot per step between them; its SCP loop stops at the first feasible iterate whose capsules
  pass the plan check (``first_safe_plan``: anytime; the replans refine it).
- CHECK: a box moved, but the plan's next ``replan_knots`` knots keep clear of it where it is
  now and where it is going: the plan is kept.
- REPLAN: every ``replan_every`` steps, and at once when a box moved onto the plan's next knots,
  the next ``replan_knots`` knots, from where the arm is to a knot of the previous plan,
  warm-started from the previous plan shifted to the current step; if that fails, the rest of the
  last plan while it is still clear; if not, the whole horizon.
- RETREAT: no plan forward is safe: back to the start, fast, along the path travelled or else
  straight, if that is safe; if neither is, away from the boxes. The region a moving box sweeps
  keeps clear of the start (the env's guarantee), and a box can run into an arm that holds still.
- HOLD: nothing safe to follow: stay still; if a box comes at the still arm, retreat if that is
  safe, and if no way back is, move out of the box's way (``evade``).
- TRACK: follow the plan, aiming at the next knot only once the arm has caught up with the
  current one, never faster than the plan.

Plans are made and checked against where the boxes will be (``_predicted``; the observation holds
positions only): each box moves on at its velocity over the last step for up to
``prediction_steps`` steps, or, once it has turned back twice, goes to and fro between its two
turning points. The planner's rows at each knot keep clear of the boxes then
(``PlanningProblem.obstacle_shifts_m``), and so do the capsules at each step of every plan (a
first plan, a replan, the rest of the last plan), which is also taken only if its next
``look_ahead_knots`` knots keep the tracking allowance (``_clearance_ahead``). A retreat is taken
if it keeps that margin, or failing it, more than holding still would keep.

The state (``PolicyState``) says which stage decided and why.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import fields, is_dataclass, replace
from enum import Enum
from typing import Any, Iterator, Optional

import numpy as np

from nao_reach_env.controller import SOLVER_GUARD_BAND, ServoLimits
from nao_reach_env.geometry import (CAPSULE_RADII_M, arm_box_clearance, capsule_segments, least_clearance_m,
                                    segments_clear)
from nao_reach_env.box import boxes_to_array
from nao_reach_env.checks import integer, real_array, real_number
from nao_reach_env.ik import hand_ik_solutions
from nao_reach_env.observation import ObservationLayout
from nao_reach_env.robot_spec import (LINK_CAPSULES, LOWER_RAD, MAX_SPEED_RAD_S, N_JOINTS, TORSO_CENTER_M,
                                      TORSO_HALF_EXTENTS_M, UPPER_RAD)

from .blas import single_threaded
from .fastkin import arm_point_positions
from .guesses import ClearanceFn, face_vias, path_knots, path_steps, planner_clearance, rrt_connect_steps, via_paths
from .roadmap import RoadmapSearch, default_roadmap
from .arm import face_hint_starts
from .optimizer import Planner, PlanResult, PlanStatus
from .solvers import backends
from .problem import Clearance, KnotBoxes, ObstacleBox, PlannerSettings, PlanningProblem
from .policy_config import SCPPolicyConfig, override_config
from .policy_state import (Attempt, AttemptRecord, Decision, Fallback, Forecast, Observed, PendingCall, Plan,
                           PlanLimits, PolicyState, Search, Stage)

__all__ = ["SCPPolicyConfig", "override_config", "Stage", "Decision", "Observed", "PlanLimits", "Plan", "Fallback", "Search", "Attempt",
           "AttemptRecord",
           "PolicyState",
           "SCPPolicy"]

# The deceleration a braking arm is modelled with: the env's acceleration limit of the velocity command.
_BRAKE_RAD_S2 = ServoLimits().max_acceleration_rad_s2
# The directions (24, 4) of the ways out of a box's way (``SCPPolicy._evade_path``): each joint
# alone, either way, and all four at once, in every combination of signs.
_EVADE_DIRECTIONS = np.vstack([np.eye(N_JOINTS), -np.eye(N_JOINTS),
                               np.array(list(itertools.product((-1.0, 1.0), repeat=N_JOINTS)))])


def _point_margins(safety_margin_m: float, collision_margin_m: float) -> dict[str, float]:
    """Clearance of each planned point: its link's capsule radius, the collision margin and a safety margin."""
    radius = {c.link: c.radius_m for c in LINK_CAPSULES}
    extra = collision_margin_m + safety_margin_m
    return {"hand": radius["RWrist"] + extra, "wrist": max(radius["RWrist"], radius["RForeArm"]) + extra,
            "elbow": max(radius["RBicep"], radius["RForeArm"]) + extra,
            "upper_arm_mid": radius["RBicep"] + extra, "forearm_mid": radius["RForeArm"] + extra}


# What a first-plan search's attempts yield between two pieces of work that are not planner calls
# (a roadmap search, the IK of the random seeds, a candidate's ways round the box faces, its via
# paths, a stretch of RRT-Connect, whose ``guesses.rrt_connect_steps`` yields it as it is): a
# point where a deadline may pause the search (``_run_attempts``).
PAUSE = None
_NO_MORE = object()  # what ``next`` gives for attempts that have run out


def _attempt_key(problem: PlanningProblem, guess: Optional[np.ndarray], face_hints: Optional[tuple]) -> tuple:
    """An attempt's problem, initial guess and face hints as a hashable value: equal for equal
    attempts (arrays by dtype, shape and bytes)."""
    return _canonical((problem, guess, face_hints))


def _canonical(x: Any) -> Any:
    """A hashable value equal for equal dataclasses, arrays, sequences and dicts of them."""
    if isinstance(x, np.ndarray):
        return ("array", x.dtype.str, x.shape, np.ascontiguousarray(x).tobytes())
    if is_dataclass(x) and not isinstance(x, type):
        return (type(x).__name__,) + tuple((f.name, _canonical(getattr(x, f.name))) for f in fields(x))
    if isinstance(x, (tuple, list)):
        return tuple(_canonical(v) for v in x)
    if isinstance(x, dict):
        return tuple(sorted((k, _canonical(v)) for k, v in x.items()))
    if isinstance(x, Enum):
        return (type(x).__name__, x.value)
    return x


def _never_feasible(result: PlanResult, settings: PlannerSettings) -> bool:
    """No iterate of the plan was feasible within the settings' tolerances (so the loop never asked
    its ``accept``), and the plan failed."""
    bound = settings.feasibility_tol_m + settings.limit_tol_rad
    return (not result.success and result.initial_infeasibility > bound
            and all(h.true_infeasibility > bound for h in result.history))


def _per_step(q: np.ndarray, knots_rad: np.ndarray, knot_steps: int) -> np.ndarray:
    """The plan (1 + knot_steps * T, 4) that one knot per control step follows: q, then the
    knots (T, 4) with ``knot_steps - 1`` configurations linearly between consecutive ones."""
    full = np.vstack([q, knots_rad])
    if knot_steps == 1:
        return full
    a = (np.arange(1, knot_steps + 1) / knot_steps)[:, None]
    between = full[:-1, None, :] * (1 - a) + full[1:, None, :] * a  # (T, knot_steps, 4)
    return np.vstack([q, between.reshape(-1, full.shape[1])])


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
        if config is not None and not isinstance(config, SCPPolicyConfig):
            raise ValueError(f"config must be an SCPPolicyConfig, not {type(config).__name__}")
        if base is not None and not (hasattr(base, "control_dt_s") and hasattr(base, "n_obstacles")):
            base = None  # not a NaoReach env
        if base is None and (control_dt_s is None or n_obstacles is None):
            raise ValueError("SCPPolicy needs a NaoReach env (or a vectorised one), or both control_dt_s and "
                             f"n_obstacles; got env={env!r}")
        control_dt_s = base.control_dt_s if control_dt_s is None else control_dt_s
        n_obstacles = base.n_obstacles if n_obstacles is None else n_obstacles
        real_number("control_dt_s", control_dt_s, 0.0, low_open=True)
        integer("n_obstacles", n_obstacles, 1)
        self.control_dt_s = float(control_dt_s)
        self.n_obstacles = int(n_obstacles)
        self.layout = ObservationLayout(self.n_obstacles)
        # Per knot, no joint moves more than the planned fraction of its speed limit.
        self.max_step_rad = self.config.planned_speed_fraction * MAX_SPEED_RAD_S * self.control_dt_s
        self.retreat_step_rad = self.config.retreat_speed_fraction * MAX_SPEED_RAD_S * self.control_dt_s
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
        # Built here, once per process, so that no decision pays for it.
        self.roadmap = (default_roadmap(self.config.roadmap_nodes, self.config.roadmap_neighbours)
                        if self.config.roadmap_nodes else None)
        # The limits in use before any plan was tried: the first tier's.
        self.first_limits = PlanLimits(self.margins, self.config.tracking_allowance_m, self.max_step_rad)
        # Each stage either decides or hands over to the next; _act runs them from PLAN.
        self._stages = {Stage.PLAN: self._plan, Stage.CHECK: self._check, Stage.REPLAN: self._replan,
                        Stage.RETREAT: self._retreat, Stage.HOLD: self._hold, Stage.TRACK: self._track}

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
        vec = real_array("observation['observation']", observation["observation"])
        goal = real_array("observation['desired_goal']", observation["desired_goal"])
        single = vec.ndim == 1
        vec, goal = (vec[None], goal[None]) if single else (vec, goal)
        size = self.layout.size
        if vec.ndim != 2 or vec.shape[1] != size or goal.shape != (vec.shape[0], 3):
            raise ValueError(f"observation['observation'] has shape {np.shape(observation['observation'])} and "
                             f"['desired_goal'] {np.shape(observation['desired_goal'])}; expected ({size},) and "
                             f"(3,), or a batch of them, for n_obstacles={self.n_obstacles}")
        if not (np.isfinite(vec).all() and np.isfinite(goal).all()):
            raise ValueError("observation contains NaN or infinity")
        n = vec.shape[0]
        if state is not None and not isinstance(state, (tuple, list)):
            raise ValueError(f"state must be a tuple of PolicyState (or None) per observation, not "
                             f"{type(state).__name__}")
        states = list(state) if state is not None else [None] * n
        if len(states) != n:
            raise ValueError(f"state has {len(states)} entries for a batch of {n} observations")
        for i, s in enumerate(states):
            if s is not None and not isinstance(s, PolicyState):
                raise ValueError(f"state[{i}] is a {type(s).__name__}, not a PolicyState or None")
        if episode_start is not None:
            starts = np.atleast_1d(np.asarray(episode_start))
            if starts.shape != (n,):
                raise ValueError(f"episode_start has shape {starts.shape}; expected ({n},)")
            if starts.dtype != bool and not np.issubdtype(starts.dtype, np.integer) and not (
                    np.issubdtype(starts.dtype, np.floating) and np.isin(starts, (0.0, 1.0)).all()):
                raise ValueError(f"episode_start must hold booleans (or 0/1), not {starts.tolist()!r}")
            states = [None if bool(starts[i]) else states[i] for i in range(n)]
        # Every observation is parsed before any is acted on, so that a malformed one in a batch
        # leaves every env's state as it was.
        parsed = [self._parse_all(vec[i]) for i in range(n)]
        actions = np.zeros((n, N_JOINTS), dtype=np.float32)
        for i in range(n):
            if states[i] is None:
                states[i] = PolicyState()
            t0 = time.perf_counter()
            with single_threaded():
                actions[i] = self._act(parsed[i], goal[i], states[i])
            states[i].decision_s.append(time.perf_counter() - t0)
        return (actions[0] if single else actions), tuple(states)

    # ------------------------------------------------------------------ internals
    def _parse(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and the used box slots, (n, 6) rows of `Box.as_array`, through the env's layout."""
        q, _, boxes = self._parse_all(observation)
        return q, boxes

    def _parse_all(self, observation: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint angles, joint speeds and the used box slots, through the env's layout."""
        parts = self.layout.unpack(observation)
        boxes = boxes_to_array(self.layout.boxes_of(observation))  # ValueError on a malformed slot
        return parts.q_rad, parts.qd_rad_s, boxes

    def _predicted(self, boxes: np.ndarray, motion: Forecast, steps: np.ndarray) -> np.ndarray:
        """The boxes' centres (len(steps), n, 3) ``steps`` control steps from now: a box whose two
        turning points have been seen goes to and fro between them at its speed; any other moves on
        at its velocity for at most ``prediction_steps`` steps, then stays."""
        steps = np.asarray(steps, dtype=float)
        t_s = np.minimum(steps, self.config.prediction_steps) * self.control_dt_s
        out = boxes[None, :, :3] + t_s[:, None, None] * np.asarray(motion.velocity_m_s)[None]
        if motion.ends_m is None:
            return out
        for i in np.flatnonzero(np.isfinite(motion.ends_m[:, 0, 0])):
            low, high = motion.ends_m[i]
            length = float(np.linalg.norm(high - low))
            if length <= 0.0:
                continue
            axis = (high - low) / length
            s0 = float(np.clip((boxes[i, :3] - low) @ axis, 0.0, length))
            along = float(motion.velocity_m_s[i] @ axis)
            rate = along if motion.speed_m_s is None else np.sign(along) * float(motion.speed_m_s[i])
            u = (s0 + rate * steps * self.control_dt_s) % (2.0 * length)
            out[:, i] = low + np.where(u <= length, u, 2.0 * length - u)[:, None] * axis
        return out

    def _shifts(self, boxes: np.ndarray, motion: Optional[Forecast], n_knots: int,
                knot_steps: int = 1) -> Optional[np.ndarray]:
        """The planner's ``obstacle_shifts_m`` (the boxes, then the torso) for knots ``knot_steps``
        control steps apart: where the boxes will be (``_predicted``); None if no box moves."""
        if motion is None or not motion.moving:
            return None
        steps = knot_steps * np.arange(1, n_knots + 1)
        shift = (self._predicted(boxes, motion, steps) - boxes[None, :, :3]).transpose(1, 0, 2)  # (n, T, 3)
        return np.concatenate([shift, np.zeros((1, n_knots, 3))])

    def _problem(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray,
                 margins: dict[str, float] | None = None, step: np.ndarray | None = None,
                 n_knots: int | None = None, torso_from_start: bool = False,
                 motion: Optional[Forecast] = None, knot_steps: int = 1,
                 rounded: bool = False) -> PlanningProblem:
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
            weights=c.weights, obstacle_shifts_m=self._shifts(boxes, motion, T, knot_steps),
            rounded_obstacles=rounded, clear_between_knots=c.clear_between_knots)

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

    def _guess(self, q: np.ndarray, q_goal: np.ndarray, step: np.ndarray | None = None,
               n_knots: int | None = None) -> np.ndarray:
        """The straight joint-space line to q_goal at the step limit, then held there (n_knots knots)."""
        step = self.max_step_rad if step is None else step
        steps = np.ceil(np.max(np.abs(q_goal - q) / step))
        frac = np.minimum(np.arange(1, (self.config.n_knots if n_knots is None else n_knots) + 1) / max(steps, 1.0), 1.0)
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

    def _safe(self, full: np.ndarray, boxes: np.ndarray, allowance_m: Optional[float] = None,
              motion: Optional[Forecast] = None) -> bool:
        """The whole arm (its capsules) keeps the collision margin from every box and from the
        torso along the plan (one knot per control step from now), between knots too; boxes with a
        ``motion`` where they will be at each step (``_predicted``)."""
        s = self.config.check_samples
        a = np.arange(s) / s
        dense = (full[:-1, None, :] * (1 - a)[:, None] + full[1:, None, :] * a[:, None]).reshape(-1, 4)
        dense = np.vstack([dense, full[-1:]])
        allowance = self.config.tracking_allowance_m if allowance_m is None else allowance_m
        margin = self.config.collision_margin_m + allowance
        # The boxes and the torso in one call (the capsules are computed once); exact decisions
        # from distance bounds (``segments_clear``), the exact distance only where they are undecided.
        if motion is not None and motion.moving:
            box_centers = self._predicted(boxes, motion, np.arange(len(dense)) / s)  # (samples, n, 3)
        else:
            box_centers = boxes[None, :, :3]
        torso = np.broadcast_to(self._torso.center, (len(box_centers), 1, 3))
        centers = np.concatenate([box_centers, torso], axis=1)  # (1 or samples, boxes + torso, 3)
        halves = np.vstack([boxes[:, 3:], self._torso.half_extents]) if len(boxes) else self._torso.half_extents[None]
        box_margin = np.append(np.full(len(boxes), margin), self.config.collision_margin_m)  # (boxes + torso,)
        start, end = capsule_segments(dense)  # (samples, capsules, 3)
        need = CAPSULE_RADII_M[None, :] + box_margin[:, None]  # (boxes + torso, capsules)
        return bool(segments_clear(start[:, None], end[:, None], centers[:, :, None], halves[None, :, None],
                                   need[None]).all())

    def _accept(self, result: PlanResult, q: np.ndarray, boxes: np.ndarray,
                allowance_m: Optional[float] = None, knot_steps: int = 1,
                motion: Optional[Forecast] = None) -> Optional[np.ndarray]:
        if not result.success:
            return None
        full = _per_step(q, result.trajectory_rad, knot_steps)
        return full if self._safe(full, boxes, allowance_m, motion) else None

    def _guess_clearance(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray,
                         margins: dict[str, float], rounded: bool = False) -> ClearanceFn:
        """The clearance the paths round the boxes keep: ``via_clearance_m`` beyond the planner's
        rows of a problem with these margins (``rounded`` or not) from q, the boxes where they are
        now (``guesses.planner_clearance``)."""
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        return planner_clearance(self._problem(q, goal, boxes, margins, per_knot, torso_from_start=True,
                                               rounded=rounded), self.config.via_clearance_m)

    def _via_attempts(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, candidates: np.ndarray,
                      margins: dict[str, float], allowance_m: float,
                      motion: Optional[Forecast] = None, rounded: bool = False,
                      face_vias_of: Optional[dict] = None) -> Iterator[Any]:
        """Plans seeded with paths round the boxes (``guesses.via_paths``), at most ``via_plans``
        (``Attempt`` records, see ``_path_attempts``), with a ``PAUSE`` after each candidate's
        ways round the faces and after its paths. ``face_vias_of``: each candidate's ways round
        the box faces (``guesses.face_vias``) by its index, filled and shared by the tiers of one
        search (they depend on the configurations and the boxes only)."""
        c = self.config
        if c.via_plans <= 0:
            return
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        clearance = self._guess_clearance(q, goal, boxes, margins, rounded)
        face_vias_of = {} if face_vias_of is None else face_vias_of
        found: list[np.ndarray] = []
        for k, q_goal in enumerate(candidates):
            if k not in face_vias_of:
                face_vias_of[k] = face_vias(q, q_goal, boxes)
                yield PAUSE
            found += via_paths(q, q_goal, clearance, boxes, per_knot, n_samples=c.via_samples,
                               max_paths=c.via_plans, seed=k, face_vias_rad=face_vias_of[k])
            yield PAUSE
        yield from self._path_attempts(q, goal, boxes, found, margins, allowance_m, motion, "via", rounded,
                                       limit=c.via_plans)

    def _roadmap_attempts(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, q_goals: np.ndarray,
                          margins: dict[str, float], allowance_m: float, motion: Optional[Forecast] = None,
                          rounded: bool = False) -> tuple[list[Attempt], Optional[RoadmapSearch]]:
        """A plan seeded with the shortest clear path through the roadmap to any of ``q_goals``
        (``roadmap.Roadmap.search``), if it has one; and what the search found (None without a
        roadmap)."""
        if self.roadmap is None:
            return [], None
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        found = self.roadmap.search(q, q_goals, self._guess_clearance(q, goal, boxes, margins, rounded), per_knot)
        if found.path is None:
            return [], found
        return self._path_attempts(q, goal, boxes, [found.path], margins, allowance_m, motion, "roadmap",
                                   rounded), found

    def _rrt_goals(self, q: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The IK solutions (k, 4) RRT-Connect may reach: those of the IK's 16 seeds and of
        ``rrt_goal_seeds`` random ones, 0.05 rad apart."""
        return hand_ik_solutions(goal, tolerance_m=0.25 * self.config.target_tolerance_m, distinct_rad=0.05,
                                 near_rad=q, random_seeds=self.config.rrt_goal_seeds)

    def _rrt_attempts(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, q_goals: np.ndarray,
                      margins: dict[str, float], allowance_m: float, motion: Optional[Forecast] = None,
                      rounded: bool = False) -> Iterator[Any]:
        """A plan seeded with the path RRT-Connect grows to any of ``q_goals``
        (``guesses.rrt_connect_steps``, at most ``rrt_samples`` samples), if it finds one; a
        ``PAUSE`` every few samples while it grows."""
        c = self.config
        if c.rrt_samples <= 0:
            return
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        path = yield from rrt_connect_steps(q, q_goals, self._guess_clearance(q, goal, boxes, margins, rounded),
                                            per_knot, max_samples=c.rrt_samples)  # a PAUSE every 25 samples
        if path is not None:
            yield from self._path_attempts(q, goal, boxes, [path], margins, allowance_m, motion, "rrt", rounded)

    def _path_attempts(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, paths: list[np.ndarray],
                       margins: dict[str, float], allowance_m: float,
                       motion: Optional[Forecast] = None, source: str = "via", rounded: bool = False,
                       limit: Optional[int] = None) -> list[Attempt]:
        """Plans seeded with joint paths (k, 4) from q, the ``limit`` shortest (all: None): each followed at the planned
        speed (raised if it would not end in time), the horizon lengthened up to ``via_max_knots``
        (longer paths are dropped). Their torso rows are relaxed to what the start configuration
        keeps (``_torso_for``), so that the guess starts feasible."""
        c = self.config
        per_knot = MAX_SPEED_RAD_S * self.control_dt_s
        lengths = [path_steps(p, per_knot) for p in paths]  # at full speed
        attempts = []
        for i in np.argsort(lengths, kind="stable")[:limit]:
            path, length = paths[i], lengths[i]
            frac = self._speed_fraction(length)
            step = frac * per_knot
            T = max(c.n_knots, int(np.ceil(length / frac / c.arrival_fraction)))
            if T > c.via_max_knots:
                continue
            k = c.first_plan_knot_steps
            guess = path_knots(path, k * step, -(-T // k))
            if guess is not None:
                attempts.append(Attempt(self._problem(q, goal, boxes, margins, k * step, len(guess),
                                                      torso_from_start=True, motion=motion, knot_steps=k,
                                                      rounded=rounded),
                                        guess, None, margins, allowance_m, step, k, source))
        return attempts

    def _full_plan(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, st: PolicyState,
                   motion: Optional[Forecast] = None) -> Optional[np.ndarray]:
        """Plan from scratch, keeping the first safe plan (``_plan_attempts`` in order; a multistart
        as one attempt per face hint, so that its unhinted start, the tier's first line again, is
        skipped if that failed)."""
        attempts = self._plan_attempts(q, goal, boxes, st, motion=motion)
        if attempts is None:
            return None
        return self._run_attempts(Search(q, goal, boxes, attempts, motion), st, None)[0]

    def _plan_attempts(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, st: PolicyState,
                       motion: Optional[Forecast] = None):
        """The first plan's attempts, lazily, or None if the target is out of reach. In each tier of
        margins, the cheap ones: from the straight line to the nearest IK solution, from the
        roadmap's path; then in each tier the searches: from the lines to the other IK solutions,
        from paths round the boxes through via configurations, from the roadmap's path to more IK
        solutions, from a path grown by RRT-Connect (only where the roadmap left the start or
        every goal unjoined); then in the first and last tiers every way round each box (face hints on the boxes, not on
        the torso) from the nearest line; then, with ``rounded_tiers``, every tier's lines and
        paths again with rounded margins. A multistart comes as one attempt per face hint (in steps a
        deadline can stop between; ``_run_attempts`` ends it at its first success, as
        ``Planner.plan_multistart`` does). Boxes with a ``motion`` are planned against where they
        will be at each knot."""
        # IK to a quarter of the target tolerance: near the joint limits the projected IK stops
        # a fraction of a millimetre short, which the terminal constraint's tolerance absorbs.
        solutions = hand_ik_solutions(goal, tolerance_m=0.25 * self.config.target_tolerance_m, near_rad=q)
        candidates = solutions[: self.config.max_ik_solutions]
        if len(candidates) == 0:
            st.last_status = "target unreachable"
            return None
        c = self.config
        k = c.first_plan_knot_steps
        T = -(-c.n_knots // k)  # knots of a first plan
        steps = [self._step_for(q, q_goal) for q_goal in candidates]
        guesses = [self._guess(q, q_goal, k * step, T) for q_goal, step in zip(candidates, steps)]
        # The square tiers: (margins, capsule-check allowance, with face hints).
        square = [(self.margins, c.tracking_allowance_m, True)]
        if self.fallback_margins is not None:
            square.append((self.fallback_margins, c.tracking_allowance_m, False))
        if self.tight_margins is not None:
            square.append((self.tight_margins, c.tight_tracking_allowance_m, c.tight_face_hints))
        # The cheap attempts of the tiers with the full capsule-check allowance first (each
        # one's nearest line and roadmap path), then their searches (the other lines, via
        # configurations, RRT-Connect), then the first tier's multistart (a start per face of
        # each box, 19 with three boxes), which wins few first plans; only then the tight tier,
        # whose plans keep 3 mm from the boxes (before the first tier's multistart, its lines won
        # two plans of 1,000 scenarios that the tracking arm then ran into a box and the torso
        # with); then, with rounded rows and the full allowance, every tier's lines and paths.
        wide = [t for t in square if t[0] is not self.tight_margins]
        tight = [t for t in square if t[0] is self.tight_margins]
        order = ([("cheap", m, a, False) for m, a, _ in wide] + [("search", m, a, False) for m, a, _ in wide]
                 + [("faces", m, a, False) for m, a, h in wide if h])
        for m, a, h in tight:
            order += [("cheap", m, a, False), ("search", m, a, False)] + ([("faces", m, a, False)] if h else [])
        if c.rounded_tiers:
            order += [(kind, m, max(a, c.tracking_allowance_m), True) for m, a, _ in square
                      for kind in ("cheap", "search")]

        def posed(margins: dict[str, float], step: np.ndarray, rounded: bool) -> PlanningProblem:
            return self._problem(q, goal, boxes, margins, k * step, T, motion=motion, knot_steps=k, rounded=rounded)

        def attempts():  # lazily: the paths are only searched for if the lines fail
            rrt_goals = None  # the IK solutions RRT-Connect may reach, once the first tree is grown
            roadmap_paths: dict = {}  # (tier, rounded) -> the cheap pass's roadmap path
            face_vias_of: dict = {}  # candidate index -> its ways round the box faces (every tier's)
            for kind, margins, allowance, rounded in order:
                def lines(which: slice):
                    return (Attempt(posed(margins, step, rounded), g, None, margins, allowance, step, k, "line")
                            for g, step in zip(guesses[which], steps[which]))

                if kind == "cheap":
                    # The nearest IK solution's line, then the roadmap's path; the other lines come
                    # with the searches: when the nearest line fails they seldom succeed (3 of 31
                    # one-box scenarios), and cost as much.
                    yield from lines(slice(0, 1))
                    tried, found = self._roadmap_attempts(q, goal, boxes, solutions, margins, allowance, motion,
                                                          rounded)
                    roadmap_paths[id(margins), rounded] = None if found is None else found.path
                    if found is not None:
                        yield PAUSE
                    yield from tried
                elif kind == "search":
                    yield from lines(slice(1, None))
                    yield from self._via_attempts(q, goal, boxes, candidates, margins, allowance, motion, rounded,
                                                  face_vias_of)
                    if rrt_goals is None and (c.rrt_samples > 0 or self.roadmap is not None):
                        rrt_goals = self._rrt_goals(q, goal)
                        yield PAUSE
                    # The roadmap again, to the IK solutions of the random seeds too; RRT-Connect
                    # only if it left the start or every goal unjoined: a roadmap that joins both
                    # and has no way between them leaves a search of random samples little hope.
                    tried, found = self._roadmap_attempts(q, goal, boxes, rrt_goals, margins, allowance, motion,
                                                          rounded)
                    if found is not None:
                        yield PAUSE
                    before = roadmap_paths.get((id(margins), rounded))
                    if not (found is not None and before is not None and found.path is not None
                            and np.array_equal(found.path, before)):  # the cheap pass's path again
                        yield from tried
                    if found is None or not (found.start_joined and found.goal_joined):
                        yield from self._rrt_attempts(q, goal, boxes, rrt_goals, margins, allowance, motion,
                                                      rounded)
                else:
                    problem = posed(margins, steps[0], rounded)
                    # The boxes' faces only: a hint on the torso's (the last obstacle) won no
                    # first plan of 300 static scenarios, and cost up to 0.7 s in those that failed.
                    for hints in face_hint_starts(problem, hinted=len(boxes)):
                        yield Attempt(problem, guesses[0], ("hints", id(problem), hints), margins, allowance,
                                      steps[0], k, "faces")

        return attempts()

    def _run_attempts(self, search: Search, st: PolicyState, deadline_s: Optional[float],
                      solve_limit: Optional[int] = None) -> tuple[Optional[np.ndarray], bool]:
        """Make the search's attempts in order until one gives a safe plan: (the plan or None,
        whether the attempts ran out). With ``deadline_s`` (a ``time.perf_counter`` time), or
        ``solve_limit`` (a count of ``st.n_solves``), pause at the first point past it between two
        subproblem solves (the planner call under way kept in ``search.pending`` to go on with
        next time) or between two pieces of the search (``PAUSE``); each call makes at least one
        solve or one piece.

        An attempt with the very problem and guess of one that never reached a feasible iterate
        is skipped (``search.failed``: the keys of those): its loop never asked ``accept``, so its
        result did not depend on the capsule-check allowance, and it would fail again. Not with a
        back end whose answer depends on what it solved before (``Backend.warm_started``), nor is a
        paused call's answer then the one it would have given unpaused. An exception raised by a
        planner call or the search drops the call under way (``search.pending``) and goes on up."""
        with single_threaded():  # around every resumption of a paused call, as ``Planner.plan`` does
            try:
                return self._attempts_until_plan(search, st, deadline_s, solve_limit)
            except BaseException:
                search.pending = None
                raise

    def _attempts_until_plan(self, search: Search, st: PolicyState, deadline_s: Optional[float],
                             solve_limit: Optional[int]) -> tuple[Optional[np.ndarray], bool]:
        """``_run_attempts``' loop."""
        s = self.planner.settings
        skipping = not backends()[(s.interface, s.solver)].warm_started
        q, boxes, motion = search.q_rad, search.boxes, search.motion
        solved = False  # a subproblem solved in this call

        def past() -> bool:
            return ((solve_limit is not None and st.n_solves >= solve_limit)
                    or (deadline_s is not None and time.perf_counter() >= deadline_s))

        while True:
            if search.pending is None:
                attempt = next(search.attempts, _NO_MORE)
                if attempt is _NO_MORE:
                    return None, True
                if attempt is PAUSE:  # between two pieces of the search
                    if past():
                        return None, False
                    continue
                problem, guess, how, margins, allowance, step, knot_steps, source = attempt
                if isinstance(how, tuple) and how[1] == search.done_multistart:
                    continue
                key = _attempt_key(problem, guess, how[2] if how else None) if skipping else None
                if key is not None and key in search.failed:
                    st.limits = PlanLimits(margins, allowance, step, problem.rounded_obstacles)
                    if solved and past():
                        return None, False
                    continue
                accept = None
                if self.config.first_safe_plan:
                    def accept(theta: np.ndarray, allowance: float = allowance, knot_steps: int = knot_steps) -> bool:
                        return self._safe(_per_step(q, theta, knot_steps), boxes, allowance, motion)
                steps = self.planner.plan_steps(problem, guess, face_hints=how[2] if how is not None else None,
                                                accept=accept)
                search.pending = PendingCall(attempt, key, steps)
            call = search.pending
            problem, guess, how, margins, allowance, step, knot_steps, source = call.attempt
            st.limits = PlanLimits(margins, allowance, step, problem.rounded_obstacles)
            t0 = time.perf_counter()
            finished, result = False, None
            while not finished:
                try:
                    next(call.steps)
                except StopIteration as stop:
                    finished, result = True, stop.value
                    break
                call.solves += 1
                st.n_solves += 1
                solved = True
                if past():
                    break
            call.ms += (time.perf_counter() - t0) * 1e3
            if not finished:
                return None, False  # paused between two solves
            st.n_solves += len(result.history) - call.solves  # one record a solve
            solved = solved or bool(result.history)
            search.pending = None
            if how is not None and result.success:
                search.done_multistart = how[1]
            if how is None and call.key is not None and _never_feasible(result, self.planner.settings):
                search.failed.add(call.key)
            st.n_plans += 1
            st.last_status = result.status.value
            if result.status is PlanStatus.ACCEPTED and result.success:
                full = _per_step(q, result.trajectory_rad, knot_steps)  # ``accept`` has just checked it
            else:
                full = self._accept(result, q, boxes, allowance, knot_steps, motion)
            st.attempts.append(AttemptRecord(self._tier_name(margins), source, bool(problem.rounded_obstacles), call.ms,
                                             result.status.value, full is not None, bool(result.success),
                                             float(result.between_knots_violation_m)))
            if full is not None:
                return full, False
            if result.success:
                st.last_status = "plan cuts a box between knots"
            if past():
                return None, False

    def _tier_name(self, margins: dict[str, float]) -> str:
        """The name of the first-plan tier whose margins these are."""
        if margins is self.tight_margins:
            return "tight"
        return "fallback" if margins is self.fallback_margins else "first"

    def _timed_plan(self, now: "Observed", st: PolicyState) -> Optional[np.ndarray]:
        """The first-plan search under ``planning_deadline_s`` or ``planning_budget_solves``: resumed
        if it plans for the arm, target and boxes as they are now, else begun afresh; kept in
        ``st.search`` while unfinished."""
        search = st.search
        if search is None or not search.matches(now):
            attempts = self._plan_attempts(now.q_rad, now.goal_m, now.boxes, st,
                                           motion=now.forecast)
            if attempts is None:
                st.search = None
                return None
            search = st.search = Search(now.q_rad.copy(), now.goal_m.copy(), now.boxes.copy(), attempts,
                                        now.forecast)
        before, solves = st.n_plans, st.n_solves
        c = self.config
        deadline_s = None if c.planning_deadline_s is None else st.decision_start_s + c.planning_deadline_s
        limit = None if c.planning_budget_solves is None else solves + c.planning_budget_solves
        try:
            full, exhausted = self._run_attempts(search, st, deadline_s, limit)
        except BaseException:
            st.search = None  # a search that raised is not resumed: the next decision begins afresh
            raise
        search.tried += st.n_plans - before
        search.solves += st.n_solves - solves
        if full is None and exhausted and not search.moving:
            self._note_futile(st, search.q_rad, search.goal_m, search.boxes)  # its own inputs
        if full is not None or exhausted:
            st.search = None
        else:
            spent = limit is not None and st.n_solves >= limit
            bound = (f"planning budget of {c.planning_budget_solves} solves" if spent
                     else f"planning deadline of {c.planning_deadline_s:g} s")
            st.last_status = (f"{bound} reached after {search.tried} planner calls and {search.solves} subproblem "
                              "solves; resuming")
        return full

    def _note_futile(self, st: PolicyState, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray) -> None:
        """Record the search from ``q`` to ``goal`` among ``boxes``, which ran out without a plan
        with the boxes standing still, as not to be made again (``_fresh_plan``), if the
        planner's answers depend on the problem alone."""
        s = self.planner.settings
        if not backends()[(s.interface, s.solver)].warm_started:
            st.futile = Search(q, goal, boxes, None)

    def _limits(self, st: PolicyState) -> PlanLimits:
        return self.first_limits if st.limits is None else st.limits

    def _replan_horizon(self, q: np.ndarray, goal: np.ndarray, boxes: np.ndarray, st: PolicyState,
                        motion: Optional[Forecast] = None) -> Optional[np.ndarray]:
        """Warm-started replan of the whole horizon from the previous plan shifted to the current step."""
        plan, limits = st.plan, self._limits(st)
        rest = plan.knots_rad[plan.index + 1:]
        T = self.config.n_knots
        guess = np.vstack([rest, np.repeat(plan.knots_rad[-1:], max(T - len(rest), 0), axis=0)])[:T]
        guess = self._within_steps(q, guess, limits.max_step_rad)
        result = self.replanner.plan(self._problem(q, goal, boxes, limits.margins, limits.max_step_rad,
                                                   motion=motion, rounded=limits.rounded), guess)
        st.n_plans += 1
        st.last_status = result.status.value
        return self._accept(result, q, boxes, limits.allowance_m, motion=motion)

    def _replan_window(self, q: np.ndarray, boxes: np.ndarray, st: PolicyState,
                       motion: Optional[Forecast] = None) -> Optional[np.ndarray]:
        """Receding-horizon replan of the next ``replan_knots`` knots only, warm-started from the
        previous plan shifted to the current step: from q to the previous plan's knot
        ``replan_knots`` ahead, the rest kept as it was (if the step limits cannot reach that knot
        from where the arm is, one knot less far). A small fixed-final problem, so a replan costs
        a few milliseconds."""
        W = self.config.replan_knots
        plan, limits = st.plan, self._limits(st)
        rest = plan.knots_rad[plan.index + 1:]
        if len(rest) == 0:
            rest = plan.knots_rad[-1:]
        same_boxes = len(boxes) == len(plan.boxes) and (len(boxes) == 0 or np.abs(boxes - plan.boxes).max() <= 1e-9)
        # Knots the arm is behind its plan (it accelerates at a bounded rate): the window ends
        # that many knots less far, so its steps are not all pinned at the step limit.
        step = limits.max_step_rad
        lag = int(np.ceil(np.max(np.abs(plan.knots_rad[plan.index] - q) / step) - 1e-9))
        result = None
        for end in (min(W - lag, len(rest)) - 1, min(W - lag - 1, len(rest)) - 1):
            end = max(end, 0)
            final, tail = rest[end], rest[end + 1:]
            guess = np.vstack([rest[:end + 1], np.repeat(final[None], W - end - 1, axis=0)])
            guess = self._within_steps(q, guess, step)
            problem = PlanningProblem(
                theta_init_rad=np.clip(q, LOWER_RAD, UPPER_RAD), n_knots=W, theta_final_rad=final,
                max_step_rad=step,
                obstacles=tuple(ObstacleBox(b[:3], b[3:]) for b in boxes) + (self._torso_for(limits.margins),),
                clearances=tuple(Clearance(p, m) for p, m in limits.margins.items()),
                weights=replace(self.config.weights, l1_reference=self.config.replan_reference_weight),
                reference_rad=guess, obstacle_shifts_m=self._shifts(boxes, motion, W),
                rounded_obstacles=limits.rounded, clear_between_knots=self.config.clear_between_knots)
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
            return full if self._safe(np.vstack([window, tail[:1]]), boxes, limits.allowance_m) else None
        return full if self._safe(full, boxes, limits.allowance_m, motion) else None

    def _retreat_path(self, now: Observed, st: PolicyState) -> Optional[tuple[np.ndarray, np.ndarray, str]]:
        """The way back to the start, at ``retreat_speed_fraction`` of the speed limits, if it is
        safe to take now (``_retreat_is_safe``): (the path, its per-knot step limits, which way),
        or None.

        The whole region a moving box sweeps keeps clear of the start configuration (the env's
        guarantee, ``nao_reach_env.motion``), so going back there is a way out when a box comes at
        the arm and no plan forward is safe; holding still is not (the box may run into the arm).
        Two ways back are tried, in order: along the path travelled, its loops (a retreat, then
        forward again) cut, starting at the earliest configuration travelled that is as near to
        the arm as any (within a step); the straight joint-space line to the start (a box that
        moved on may now lie across the path travelled); and, if the box lies between the arm and
        the start, away from the boxes (``_escape``)."""
        if not st.visited:
            return None
        limits = self._limits(st)
        fast = np.maximum(limits.max_step_rad, self.retreat_step_rad)
        travelled = np.array(st.visited)
        # A moving arm brakes before it can turn back (``_braking``): every way starts where it
        # stops. Not an arm already on its way back (each moving joint going towards the start):
        # braking it would only let a box that comes on catch up with it.
        coast = self._braking(now)
        if self.config.coast_only_to_turn and now.qd_rad_s is not None and np.all(
                (np.abs(now.qd_rad_s) < 1e-3) | (np.sign(now.qd_rad_s) == np.sign(travelled[0] - now.q_rad))):
            coast = coast[:0]
        stop = coast[-1] if len(coast) else now.q_rad
        near = np.abs(travelled - stop).max(axis=1)
        first = int(np.argmax(near <= near.min() + fast.max()))
        ways = [(travelled[:first + 1][::-1], "along the path travelled"), (travelled[:1], "straight to the start")]
        for way, label in ways:
            path, step_rad = self._retreat_along(now.q_rad, coast, way, fast)
            if self._retreat_is_safe(path, now, limits.allowance_m):
                return path, step_rad, label
        path = self._escape(now, fast, stop)
        if path is not None:
            path = np.vstack([now.q_rad, coast, path[1:]])
            if self._retreat_is_safe(path, now, limits.allowance_m):
                return path, np.repeat(fast[None], len(path), axis=0), "away from the box"
        return None

    def _escape(self, now: Observed, fast: np.ndarray, q: np.ndarray, knots: int = 5) -> Optional[np.ndarray]:
        """From q, ``knots`` steps of at most ``fast`` along the joint-space direction in which the
        arm's capsules get away from the boxes fastest (where the boxes will be
        ``look_ahead_knots`` steps on), then held; None without boxes or where no direction gains
        clearance."""
        if len(now.boxes) == 0:
            return None
        later = now.boxes.copy()
        later[:, :3] = self._predicted(now.boxes, now.forecast, [self.config.look_ahead_knots])[0]
        h = 1e-4
        probes = q + np.vstack([np.zeros(N_JOINTS), h * np.eye(N_JOINTS), -h * np.eye(N_JOINTS)])
        c = arm_box_clearance(probes, later[:, :3], later[:, 3:]).min(axis=-1)
        grad = (c[1:1 + N_JOINTS] - c[1 + N_JOINTS:]) / (2 * h)
        if not np.any(grad):
            return None
        direction = grad / np.max(np.abs(grad) / fast)  # the fastest joint at its step limit
        path = [q]
        for _ in range(knots):
            path.append(np.clip(path[-1] + direction, LOWER_RAD, UPPER_RAD))
        return np.vstack(path + [path[-1]])

    def _retreat_along(self, q_now: np.ndarray, coast: np.ndarray, way: np.ndarray,
                       fast: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The retreat from q_now: braking through ``coast`` (``_braking``), then from where the arm
        stops through the configurations ``way`` (its last the start) at the step limit ``fast``,
        slowing to the planned speed over its last ``retreat_brake_knots`` knots: (the path from
        q_now, the step limit of each of its knots)."""
        q = coast[-1] if len(coast) else q_now
        slow = self.max_step_rad
        # Knots enough to reach the start at that speed, the last ones at the start.
        extra = int(np.ceil(np.max(np.abs(way[-1] - q) / slow)))
        back = np.vstack([way, np.repeat(way[-1:], extra, axis=0)])
        knots = self._within_steps(q, back, fast)
        # The last retreat_brake_knots before the start at the planned speed: the arm slows down
        # before it gets there (the start may be a few millimetres from the torso).
        there = np.flatnonzero(np.all(np.abs(knots - back[-1]) <= 1e-12, axis=1))
        brake = max((int(there[0]) if len(there) else len(knots)) - self.config.retreat_brake_knots, 0)
        head = knots[:brake]
        tail = self._within_steps(head[-1] if brake else q, back[brake:], slow)
        return (np.vstack([q_now, coast, head, tail]),
                np.vstack([np.repeat(fast[None], len(coast) + brake + 1, axis=0), np.repeat(slow[None], len(tail), axis=0)]))

    def _retreat_is_safe(self, full: np.ndarray, now: Observed, allowance_m: float) -> bool:
        """A retreat is taken if it keeps the collision margin from the torso and from the boxes
        where they are now, and over its next ``look_ahead_knots`` knots from the boxes where they will
        be (``_clearance_ahead``) either the collision margin plus ``allowance_m``, or the margin
        plus ``retreat_allowance_m`` and more than holding still would keep."""
        margin = self.config.collision_margin_m
        if not self._safe(full, now.boxes, 0.0, now.forecast):
            return False
        ahead = self._clearance_ahead(full, now)
        if ahead > margin + allowance_m:
            return True
        return (ahead > margin + self.config.retreat_allowance_m
                and ahead > self._clearance_ahead(self._hold_path(now), now))

    def _hold_path(self, now: Observed) -> np.ndarray:
        """Where an arm told to hold still goes: it brakes (``_braking``), then stays."""
        brake = self._braking(now)
        return np.vstack([now.q_rad, brake]) if len(brake) else np.repeat(now.q_rad[None], 2, axis=0)

    def _clearance_ahead(self, path: np.ndarray, now: Observed) -> float:
        """The smallest clearance (m) of the arm's capsules along the first ``look_ahead_knots`` knots
        of ``path`` (one knot per control step from now, densely between them) from the boxes
        where they will be then (``_predicted``); inf without boxes. With boxes that do not move it
        is the clearance from the boxes now."""
        if len(now.boxes) == 0:
            return np.inf
        n = self.config.look_ahead_knots
        path = path[:n + 1]
        if len(path) < n + 1:  # a path that ends sooner: the arm waits at its end
            path = np.vstack([path, np.repeat(path[-1:], n + 1 - len(path), axis=0)])
        s = self.config.check_samples
        a = np.arange(s) / s
        dense = np.vstack([(path[:-1, None, :] * (1 - a)[:, None] + path[1:, None, :] * a[:, None]).reshape(-1, 4),
                           path[-1:]])
        start, end = capsule_segments(dense)  # (samples, capsules, 3)
        centers = self._predicted(now.boxes, now.forecast, np.arange(len(dense)) / s).transpose(1, 0, 2)
        return least_clearance_m(start[None], end[None], centers[:, :, None, :], now.boxes[:, None, None, 3:],
                                 CAPSULE_RADII_M)

    def _braking(self, now: Observed) -> np.ndarray:
        """The configurations (k, 4), one per control step, the arm passes through if it brakes
        now: each joint's commanded speed falls by the env's acceleration limit of the velocity
        command (``ServoLimits.max_acceleration_rad_s2``) each step, to rest, and each step moves at
        its mean speed; empty at rest. (The servos lag the command: the arm stops a little short.)"""
        if now.qd_rad_s is None:
            return np.zeros((0, N_JOINTS))
        v = np.asarray(now.qd_rad_s, dtype=float)
        dv = _BRAKE_RAD_S2 * self.control_dt_s
        n = int(np.ceil(np.abs(v).max(initial=0.0) / dv - 1e-9))
        if n == 0:
            return np.zeros((0, N_JOINTS))
        speed = np.maximum(np.abs(v)[None] - dv * np.arange(n + 1)[:, None], 0.0) * np.sign(v)[None]
        move = 0.5 * (speed[:-1] + speed[1:]) * self.control_dt_s
        return np.clip(now.q_rad + np.cumsum(move, axis=0), LOWER_RAD, UPPER_RAD)

    def _can_brake(self, now: Observed) -> bool:
        """While a box moves: whether the arm, braking now from its present speed (``_braking``),
        keeps the collision margin plus ``brake_allowance_m`` from the boxes moving on. CHECK and
        REPLAN keep a plan only while this holds, so that a retreat (which begins by braking)
        stays possible should the plan stop being clear."""
        if not np.any(now.box_velocity_m_s):
            return True
        brake = self._braking(now)
        if len(brake) == 0:
            return True
        path = np.vstack([now.q_rad, brake])
        return self._clearance_ahead(path, now) > self.config.collision_margin_m + self.config.brake_allowance_m

    def _clear_ahead(self, path: np.ndarray, now: Observed, st: PolicyState) -> bool:
        """Whether ``path`` keeps the collision margin plus the plan's tracking allowance from the
        boxes over its next ``look_ahead_knots`` knots, the boxes moving on (``_clearance_ahead``).
        While a box moves the allowance is at least ``tracking_allowance_m`` (the tight tier's
        smaller one is for targets close to a box that stays where it is)."""
        if not np.any(now.box_velocity_m_s):
            # Boxes that stay: ahead is where they are now, which every caller has just checked
            # the path against at this allowance (``_safe``); nothing to add.
            return True
        allowance = max(self._limits(st).allowance_m, self.config.tracking_allowance_m)
        return self._clearance_ahead(path, now) > self.config.collision_margin_m + allowance

    def _moved(self, now: Observed, plan: Plan) -> bool:
        """Whether a box moved by more than ``moved_tolerance_m`` since the plan was made or last checked."""
        seen = plan.boxes if plan.seen_boxes is None else plan.seen_boxes
        return len(now.boxes) != len(seen) or bool(
            len(now.boxes) and np.abs(now.boxes - seen).max() > self.config.moved_tolerance_m)

    def _adopt(self, st: PolicyState, full: np.ndarray, now: Observed, fallback: Optional[Fallback] = None) -> None:
        """Follow ``full`` from its start, checked against the boxes now (under ``fallback``, if given)."""
        st.plan, st.goal_m = Plan(full, now.boxes.copy()), now.goal_m.copy()
        st.fallback = Fallback() if fallback is None else fallback

    # ------------------------------------------------------------------ the stages
    def _act(self, parsed: tuple[np.ndarray, np.ndarray, np.ndarray], goal: np.ndarray,
             st: PolicyState) -> np.ndarray:
        """One decision from the parsed observation (``_parse_all``): the stages from PLAN on, each
        deciding or handing over to the next."""
        st.decision_start_s = time.perf_counter()
        q, qd, boxes = parsed
        last = st.last_boxes
        velocity = (np.zeros((len(boxes), 3)) if last is None or len(last) != len(boxes)
                    else (boxes[:, :3] - last[:, :3]) / self.control_dt_s)
        now = Observed(q, np.asarray(goal, dtype=float), boxes, velocity, qd, *self._turning_points(velocity, st))
        step: Stage | Decision = Stage.PLAN
        while isinstance(step, Stage):
            step = self._stages[step](now, st)
        st.stage, st.reason = step.stage, step.reason
        st.visited.append(q.copy())
        st.last_boxes = boxes
        return step.action

    def _turning_points(self, velocity: np.ndarray,
                        st: PolicyState) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
        """Each box's two turning points (n, 2, 3) once both have been seen, else NaN (None if no
        box's have), and each box's greatest speed seen (n,). A box turns where its velocity
        reverses against its last velocity that was not zero (``oscillation_forecast``); the
        centre seen just before is taken as the turning point (within a step's travel of it).
        The speed is the greatest seen: a step in which the box turned shows less than its speed."""
        last, v_last = st.last_boxes, st.last_box_velocity
        if v_last is None or len(v_last) != len(velocity):
            v_last, st.box_speed_m_s = np.zeros_like(velocity), np.zeros(len(velocity))
            st.box_turns = [[] for _ in range(len(velocity))]
        speed = np.linalg.norm(velocity, axis=1)
        st.box_speed_m_s = np.maximum(st.box_speed_m_s, speed)
        st.last_box_velocity = np.where((speed > 0)[:, None], velocity, v_last)
        if last is None or not self.config.oscillation_forecast:
            return None, None
        for i in np.flatnonzero((velocity * v_last).sum(axis=1) < 0):
            if len(st.box_turns[i]) < 2:
                st.box_turns[i].append(last[i, :3].copy())
        if all(len(t) < 2 for t in st.box_turns):
            return None, None
        ends = np.array([np.vstack(t) if len(t) == 2 else np.full((2, 3), np.nan) for t in st.box_turns])
        return ends, st.box_speed_m_s.copy()

    def _plan(self, now: Observed, st: PolicyState) -> Stage | Decision:
        """PLAN: a plan from scratch (``_full_plan``) for a new target, holding still if there is
        none; while retreating or holding, a fresh plan every ``retry_every`` steps. A plan is
        taken only if it keeps clear of the boxes moving on (``_clear_ahead``). Hands a plan
        forward over to CHECK, a retreat to REPLAN, a hold to HOLD."""
        moving = bool(np.any(now.box_velocity_m_s))
        known = 0 if now.box_ends_m is None else int(np.isfinite(now.box_ends_m[:, 0, 0]).sum())
        seen_now = self.config.replan_on_motion and moving and (not st.motion_seen or known > st.ends_known)
        st.motion_seen |= moving
        st.ends_known = max(st.ends_known, known)
        if st.goal_m is None or not np.allclose(now.goal_m, st.goal_m, atol=1e-6):
            st.goal_m = now.goal_m.copy()
            if (full := self._fresh_plan(now, st)) is not None:
                self._adopt(st, full, now)
                return self._go(now, st, Stage.PLAN, "planned")
            return self._start_holding(st, Stage.PLAN, f"no safe plan ({st.last_status}): holding still")
        if seen_now and st.plan is not None and not st.fallback.stage:
            # The plan was made before the boxes' motion was seen: plan again where they are going
            # (if that fails, CHECK and REPLAN go on with the plan, as for any moved box).
            limits = st.limits
            if (full := self._fresh_plan(now, st)) is not None:
                self._adopt(st, full, now)
                return self._go(now, st, Stage.PLAN, "planned again for the boxes' motion")
            st.limits = limits
        fallback = st.fallback
        if fallback.stage is None:
            return Stage.CHECK
        fallback.steps += 1
        resume = st.search is not None and st.holding and st.search.matches(now)
        if fallback.steps % self.config.retry_every and not resume and not seen_now:
            return Stage.HOLD if st.holding else Stage.REPLAN
        if (full := self._fresh_plan(now, st)) is not None:
            after = "holding" if st.holding else "retreating"
            self._adopt(st, full, now)
            return self._go(now, st, Stage.PLAN, f"planned after {after}")
        return Stage.HOLD if st.holding else Stage.TRACK

    def _fresh_plan(self, now: Observed, st: PolicyState) -> Optional[np.ndarray]:
        """A first plan from where the arm is, or None. A search is not run again while the arm
        (within ``SEARCH_HOLD_TOL_RAD``), the target and the boxes, standing still, are those of
        the last one, among boxes standing still, that ended without a plan: it would end the same
        way (not with a back end whose answer depends on what it solved before,
        ``Backend.warm_started``)."""
        if st.futile is not None and st.futile.matches(now):  # it matches boxes standing only
            st.last_status = "no plan from here, and nothing has changed since the search"
            return None
        if self.config.planning_deadline_s is None and self.config.planning_budget_solves is None:
            full = self._full_plan(now.q_rad, now.goal_m, now.boxes, st, now.forecast)
            if full is None and not now.forecast.moving:
                self._note_futile(st, now.q_rad.copy(), now.goal_m.copy(), now.boxes.copy())
        else:
            full = self._timed_plan(now, st)
        if full is None or self._clear_ahead(full, now, st):
            return full
        st.last_status = "plan runs into a moving box"
        return None

    def _check(self, now: Observed, st: PolicyState) -> Stage | Decision:
        """CHECK: a box moved since the plan was made, but the way from where the arm is along the
        plan's next ``replan_knots`` knots (at least as far as the arm can follow before the
        scheduled replan, which checks the whole plan against the boxes as they are then) keeps
        clear of it where it is now and where it is going: keep the plan (the check is a few
        milliseconds, a replan ten). Otherwise hands over to REPLAN."""
        c, plan = self.config, st.plan
        if self._moved(now, plan) and plan.steps < c.replan_every:
            ahead = np.vstack([now.q_rad, plan.knots_rad[plan.index:plan.index + c.replan_knots + 1]])
            if (self._safe(ahead, now.boxes, self._limits(st).allowance_m, now.forecast)
                    and self._clear_ahead(ahead, now, st)
                    and self._can_brake(now)):
                plan.seen_boxes = now.boxes.copy()  # the whole plan was checked against plan.boxes
                return self._go(now, st, Stage.CHECK, "box moved; the plan is still clear")
        return Stage.REPLAN

    def _replan(self, now: Observed, st: PolicyState) -> Stage | Decision:
        """REPLAN, every ``replan_every`` steps and when a box moved: the window replan
        (``_replan_window``); if it fails, the rest of the plan if it is still clear; if not, the
        whole horizon (``_replan_horizon``); each only if it keeps clear of the boxes moving on
        (``_clear_ahead``). Hands over to TRACK when no replan is due, to RETREAT when all fail.
        A replan of a retreat goes on retreating."""
        moved = self._moved(now, st.plan)
        if not (moved or st.plan.steps >= self.config.replan_every):
            return Stage.TRACK
        why = " (box moved)" if moved else ""
        full = self._replan_window(now.q_rad, now.boxes, st, now.forecast)
        if full is not None and self._clear_ahead(full, now, st):
            retreating = st.retreating
            self._adopt(st, full, now, st.fallback if retreating else None)
            return self._go(now, st, Stage.REPLAN, ("replanned the retreat" if retreating else "replanned") + why)
        if full is not None:
            st.last_status = "replan runs into a moving box"
        plan = st.plan
        rest = plan.knots_rad[plan.index:]  # from the knot the arm should be at now
        # Boxes that move are checked from where the arm is (it may lag behind the plan).
        ahead = np.vstack([now.q_rad, rest]) if np.any(now.box_velocity_m_s) else rest
        if (self._safe(rest, now.boxes, self._limits(st).allowance_m, now.forecast)
                and self._clear_ahead(ahead, now, st)
                and self._can_brake(now)):
            plan.boxes, plan.seen_boxes, plan.steps = now.boxes.copy(), None, 0
            return self._go(now, st, Stage.REPLAN, f"replan failed ({st.last_status}): keeping the last safe plan")
        full = self._replan_horizon(now.q_rad, now.goal_m, now.boxes, st, now.forecast)
        if full is not None and self._clear_ahead(full, now, st):
            self._adopt(st, full, now)
            return self._go(now, st, Stage.REPLAN, "replanned the whole horizon" + why)
        if full is not None:
            st.last_status = "replan runs into a moving box"
        return Stage.RETREAT

    def _retreat(self, now: Observed, st: PolicyState) -> Stage | Decision:
        """RETREAT: back to the start along the path travelled (``_retreat_path``) if that is
        safe; otherwise hands over to HOLD."""
        return self._start_retreat(now, st, f"replan failed ({st.last_status}), last plan unsafe") or Stage.HOLD

    def _hold(self, now: Observed, st: PolicyState) -> Decision:
        """HOLD: stay still (PLAN retries), unless a box is coming at the arm: then retreat if
        that is safe (``_retreat_path``), or else move out of its way (``_evade``)."""
        hold = self._hold_path(now)
        coming = not self._clear_ahead(hold, now, st)
        if not st.holding:
            still = self._start_holding(st, Stage.HOLD,
                                        f"replan failed ({st.last_status}), last plan unsafe: holding still")
            # The caller has just found no safe way back.
            return (self._evade(now, hold) if coming else None) or still
        if coming:
            retreat = self._start_retreat(now, st, "a box is coming at the arm held still")
            if retreat is not None:
                return retreat
            if (evade := self._evade(now, hold)) is not None:
                return evade
        return Decision(Stage.HOLD, self._still(), st.fallback.reason or st.reason)

    def _evade(self, now: Observed, hold: np.ndarray) -> Optional[Decision]:
        """HOLD, when a box comes at the arm and no way back is safe (``SCPPolicyConfig.evade``): the
        speed command of the way out (``_evade_path``) that keeps farthest from the boxes as they
        come on, if it keeps farther than holding still (``hold``: ``_hold_path``); None otherwise."""
        if not self.config.evade or (way := self._evade_path(now, hold)) is None:
            return None
        return Decision(Stage.HOLD, np.clip(way / self.speed_scale, -1.0, 1.0).astype(np.float32),
                        "a box is coming at the arm and no way back is safe: moving out of its way")

    def _evade_path(self, now: Observed, hold: np.ndarray) -> Optional[np.ndarray]:
        """The joint speeds (4,) of the best way out of a box's way, or None. The candidates are
        straight moves at ``retreat_speed_fraction`` of the speed limits, each joint alone either
        way and all four at once in each of the 16 combinations of directions, reached from the
        arm's speed at the env's acceleration limit and stopped at the joint limits. Each is
        scored by its clearance from the boxes where they will be over the next
        ``look_ahead_knots`` steps (``_clearance_ahead``), and must keep clear of the torso; the
        best is taken if it beats braking to rest (``hold``: ``_hold_path``) by 1 mm."""
        dt, n = self.control_dt_s, self.config.look_ahead_knots
        dv = _BRAKE_RAD_S2 * dt
        v0 = np.zeros(N_JOINTS) if now.qd_rad_s is None else np.asarray(now.qd_rad_s, dtype=float)
        speed = self.config.retreat_speed_fraction * MAX_SPEED_RAD_S
        best, best_m = None, self._clearance_ahead(hold, now) + 1e-3
        for d in _EVADE_DIRECTIONS:
            target = d * speed
            v, q, path = v0.copy(), now.q_rad.astype(float), [now.q_rad.astype(float)]
            for _ in range(n):
                v_next = v + np.clip(target - v, -dv, dv)
                q_next = np.clip(q + 0.5 * (v + v_next) * dt, LOWER_RAD, UPPER_RAD)
                v = np.where((q_next == LOWER_RAD) | (q_next == UPPER_RAD), 0.0, v_next)
                q = q_next
                path.append(q)
            path = np.array(path)
            if not self._safe(path, np.zeros((0, 6))):  # the torso alone
                continue
            if (m := self._clearance_ahead(path, now)) > best_m:
                best, best_m = target, m
        return best

    def _track(self, now: Observed, st: PolicyState) -> Decision:
        """TRACK: follow the plan, for the reason it was made for."""
        return self._go(now, st, Stage.TRACK, st.reason)

    def _start_retreat(self, now: Observed, st: PolicyState, why: str) -> Optional[Decision]:
        if (retreat := self._retreat_path(now, st)) is None:
            return None
        full, step_rad, way = retreat
        self._adopt(st, full, now, Fallback(Stage.RETREAT))
        st.plan.step_rad = step_rad
        return self._go(now, st, Stage.RETREAT, f"{why}: retreating {way}")

    def _start_holding(self, st: PolicyState, stage: Stage, reason: str) -> Decision:
        if not st.holding:
            st.fallback = Fallback(Stage.HOLD, reason=reason)
        st.plan = None
        return Decision(stage, self._still(), reason)

    @staticmethod
    def _still() -> np.ndarray:
        return np.zeros(N_JOINTS, dtype=np.float32)

    def _go(self, now: Observed, st: PolicyState, stage: Stage, reason: str) -> Decision:
        """A decision to follow the plan: aim at the next knot only once the arm has caught up
        with the current one (a torque-limited arm lags; waiting keeps it on the checked path),
        and never faster than the plan (a lagging arm that sprints to catch up overshoots it)."""
        plan, step = st.plan, self._limits(st).max_step_rad
        if plan.step_rad is not None:
            step = plan.step_rad[plan.index]
        if np.all(np.abs(plan.knots_rad[plan.index] - now.q_rad) <= self.config.catch_up_fraction * step):
            plan.index = min(plan.index + 1, len(plan.knots_rad) - 1)
        plan.steps += 1
        if plan.step_rad is not None:
            step = plan.step_rad[plan.index]
        move = np.clip(plan.knots_rad[plan.index] - now.q_rad, -step, step)
        if self.config.brake_before_turns:
            move = self._braked(move, plan, now)
        return Decision(stage, np.clip(move / self.control_dt_s / self.speed_scale, -1.0, 1.0).astype(np.float32),
                        reason)

    def _braked(self, move: np.ndarray, plan: Plan, now: Observed) -> np.ndarray:
        """``move`` with each joint's step towards where the plan stops or turns that joint
        bounded so that it can brake there: the env lowers a joint's commanded speed by at most
        its acceleration limit each step, so a joint sent at speed to a knot where the plan turns
        it back runs past it (about 0.3 rad from 5 rad/s; 0.28 rad measured in seed 100,098).
        The stopping distance counts the step taken at the present speed (v^2 / 2a + v dt / 2:
        the bound must hold from the step being commanded), where ``_braking`` starts slowing at
        once. A joint that is at rest, or that moves away from its direction of travel, is left
        as it is."""
        if now.qd_rad_s is None:
            return move
        sign = np.sign(now.qd_rad_s)
        knots = plan.knots_rad[plan.index:]
        # The first knot from the present one after which the plan stops moving each joint on
        # in its direction of travel (the last knot if it never does).
        onward = (np.diff(knots, axis=0) * sign) > 1e-9  # (k - 1, 4)
        stop = np.where(onward.all(axis=0), len(knots) - 1, np.argmin(onward, axis=0)) if len(onward) else np.zeros(4, int)
        room = np.maximum((knots[stop, np.arange(N_JOINTS)] - now.q_rad) * sign, 0.0)  # rad left before it
        # The highest speed v from which braking by a = the acceleration limit, one step at a
        # time (v dt, then (v - a dt) dt, ...), stops within room: v^2 / 2a + v dt / 2 <= room.
        a, dt = _BRAKE_RAD_S2, self.control_dt_s
        v_max = -0.5 * a * dt + np.sqrt((0.5 * a * dt) ** 2 + 2.0 * a * room)
        onwards = (move * sign) > 0
        return np.where(onwards, sign * np.minimum(np.abs(move), v_max * dt), move)
