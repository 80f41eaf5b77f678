"""Scenarios: start configuration, target and box obstacles; seeded sampling and validation.

A sampled scenario needs avoidance: a box sits across the arm's straight joint-space path from
the start to the goal configuration, while the whole arm is clear of every box, by a margin, at
the start and at the goal, and the target is the hand position of that goal configuration (so
it is reachable). The goal configuration is used to build the scenario only; it is never shown
to a policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .geometry import (CAPSULE_RADII_M, arm_box_clearance, arm_torso_clearance, box_signed_distance,
                       capsule_segments, segments_clear)
from .checks import real_array
from .ik import solve_hand_ik
from .kinematics import ARM_POINTS, hand_position, joint_frames, point_position
from .paper import (PAPER_SPHERE_CENTER_M, PAPER_SPHERE_RADIUS_M, PAPER_SPHERE_SAFETY,
                    PAPER_THETA_FINAL_RAD, PAPER_THETA_INIT_RAD)
from .observation import MAX_BOX_HALF_EXTENT_M, WORKSPACE_HIGH_M, WORKSPACE_LOW_M
from .robot_spec import (JOINT_NAMES, LOWER_RAD, TORSO_CENTER_M, TORSO_CLEARANCE_M, TORSO_HALF_EXTENTS_M,
                         UPPER_RAD)
from .box import Box

__all__ = ["Scenario", "SamplerConfig", "sample_scenario", "sample_scenarios", "check_sampler", "paper_scenario", "scenario_from_options",
           "PAPER_THETA_INIT_RAD", "PAPER_THETA_FINAL_RAD"]

# IK residual above which a target counts as unreachable.
REACH_TOLERANCE_M = 1e-3


@dataclass(frozen=True)
class Scenario:
    """A start configuration (rad), a target hand position (m) and axis-aligned boxes."""

    start_rad: tuple[float, ...]
    goal_m: tuple[float, float, float]
    obstacles: tuple[Box, ...]
    name: str = "sampled"
    # The configuration the target was made from, when known (never observed by a policy).
    goal_rad: tuple[float, ...] | None = field(default=None, compare=False)


@dataclass(frozen=True)
class SamplerConfig:
    """Options of the scenario sampler."""

    n_obstacles: int = 1
    half_extent_range_m: tuple[float, float] = (0.02, 0.04)
    clearance_m: float = 0.02
    # The torso's own, smaller margin (robot_spec.TORSO_CLEARANCE_M, above the default collision margin).
    torso_clearance_m: float = TORSO_CLEARANCE_M
    min_goal_distance_m: float = 0.08
    max_tries: int = 4096

    def __post_init__(self) -> None:
        if int(self.n_obstacles) != self.n_obstacles or self.n_obstacles < 1:
            raise ValueError(f"n_obstacles={self.n_obstacles} must be a positive integer")
        if len(self.half_extent_range_m) != 2:
            raise ValueError(f"half_extent_range_m={self.half_extent_range_m} must be (low, high)")
        lo, hi = self.half_extent_range_m
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo <= hi):
            raise ValueError(f"half_extent_range_m={self.half_extent_range_m} must satisfy 0 < low <= high")
        if hi > MAX_BOX_HALF_EXTENT_M:
            raise ValueError(f"half_extent_range_m={self.half_extent_range_m} exceeds the largest half extent "
                             f"{MAX_BOX_HALF_EXTENT_M} m")
        if not (np.isfinite(self.clearance_m) and self.clearance_m >= 0):
            raise ValueError(f"clearance_m={self.clearance_m} must be non-negative")


def _lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a + np.asarray(t)[..., None] * (b - a)


def sample_scenario(rng: np.random.Generator, config: SamplerConfig = SamplerConfig()) -> Scenario:
    """Draw a scenario from ``rng`` (rejection sampling; deterministic for a seeded generator).

    Start/goal pairs are drawn and screened in batches (torso clearance at both ends, goal
    distance, a straight path that does not cross the torso); for the survivors in turn, boxes
    are placed across the path. The clearance tests are exact decisions (`geometry.segments_clear`).
    """
    lo, hi = config.half_extent_range_m
    batch = 32
    for _ in range(max(1, config.max_tries // batch)):
        ends = rng.uniform(LOWER_RAD, UPPER_RAD, size=(batch, 2, 4))
        start, end = capsule_segments(ends)  # (batch, 2, n_capsules, 3)
        ok = segments_clear(start, end, _TORSO_C, _TORSO_H, CAPSULE_RADII_M + config.torso_clearance_m).all(axis=(-2, -1))
        hands = hand_position(ends)
        ok &= np.linalg.norm(hands[:, 1] - hands[:, 0], axis=-1) >= config.min_goal_distance_m
        for i in np.flatnonzero(ok):
            q0, q1 = ends[i]
            if not _torso_clear(_lerp(q0, q1, _PATH_T), 0.0).all():  # the path must not cross the torso
                continue
            scenario = _place_boxes(rng, q0, q1, config, start[i], end[i], lo, hi)
            if scenario is not None:
                return scenario
    raise RuntimeError(f"no scenario found in {config.max_tries} tries; relax the sampler options {config}")


_PATH_T = np.linspace(0.0, 1.0, 21)
_WS_LOW, _WS_HIGH = np.asarray(WORKSPACE_LOW_M), np.asarray(WORKSPACE_HIGH_M)


def _torso_clear(q: np.ndarray, clearance_m: float) -> np.ndarray:
    """Whether each capsule (..., n_capsules) is at least ``clearance_m`` from the torso at ``q`` (..., 4)."""
    start, end = capsule_segments(q)
    return segments_clear(start, end, _TORSO_C, _TORSO_H, CAPSULE_RADII_M + clearance_m)


def _hand_and_wrist(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand and wrist points at ``q`` (..., 4), from one evaluation of the joint frames (`point_position`)."""
    rotation, origin = joint_frames(q)
    hand, wrist = ARM_POINTS["hand"], ARM_POINTS["wrist"]
    return (origin[..., hand.frame, :] + rotation[..., hand.frame, :, :] @ np.asarray(hand.offset_m),
            origin[..., wrist.frame, :] + rotation[..., wrist.frame, :, :] @ np.asarray(wrist.offset_m))


def _place_boxes(rng, q0, q1, config, start, end, lo, hi, tries: int = 4) -> Scenario | None:
    """Boxes across the straight path from q0 to q1, clear of the arm at both ends, or None.

    Each box is centred within half its size of the hand or wrist point at a configuration
    between 30 % and 70 % of the way, so that point lies inside it: the straight path runs
    through every box. Draws ``tries`` sets of boxes at once and keeps the first set that keeps
    ``clearance_m`` from the arm at both ends and from the torso, inside the workspace.
    ``start``, ``end``: the capsule axes (2, n_capsules, 3) at q0 and q1 (`capsule_segments`).
    """
    n = config.n_obstacles
    t = rng.uniform(0.3, 0.7, size=(tries, n))
    use_hand = rng.integers(2, size=(tries, n)) == 0
    anchor = np.where(use_hand[..., None], *_hand_and_wrist(_lerp(q0, q1, t)))
    halves = rng.uniform(lo, hi, size=(tries, n, 3))
    centers = anchor + rng.uniform(-0.5, 0.5, size=(tries, n, 3)) * halves
    flat_c, flat_h = centers.reshape(-1, 1, 3), halves.reshape(-1, 1, 3)
    end_clear = segments_clear(start[:, None], end[:, None], flat_c, flat_h, CAPSULE_RADII_M + config.clearance_m)
    end_clear = end_clear.all(axis=(0, 2)).reshape(tries, n)
    torso_clear = box_signed_distance(_TORSO_C, centers, halves + _TORSO_H)
    inside = ((centers >= _WS_LOW) & (centers <= _WS_HIGH)).all(-1)
    ok = (end_clear & (torso_clear >= config.clearance_m) & inside).all(-1)
    if not ok.any():
        return None
    k = int(np.argmax(ok))
    obstacles = tuple(Box(tuple(map(float, c)), tuple(map(float, h))) for c, h in zip(centers[k], halves[k]))
    return Scenario(tuple(map(float, q0)), tuple(map(float, hand_position(q1))), obstacles, "sampled",
                    tuple(map(float, q1)))


def sample_scenarios(rng: np.random.Generator, config: SamplerConfig = SamplerConfig(),
                     batch: int = 256) -> list[Scenario]:
    """Draw scenarios from ``rng`` in one vectorised batch: a non-empty list (deterministic for a seed).

    The same distribution as `sample_scenario` (another stream of draws from ``rng``), at a
    fraction of the cost per scenario for a large batch.

    ``batch`` start/goal pairs are drawn and screened at once (torso clearance at both ends, goal
    distance, a straight path that does not cross the torso); for every survivor four sets of
    boxes are placed across its path (`_place_boxes`) and the first set that fits is kept. Each
    surviving pair gives one scenario, in the order drawn. Batches are drawn until one gives a
    scenario, up to ``config.max_tries`` pairs in all.
    """
    if int(batch) != batch or batch < 1:
        raise ValueError(f"batch={batch} must be a positive integer")
    batch = int(min(batch, max(config.max_tries, 1)))
    lo, hi = config.half_extent_range_m
    for _ in range(max(1, config.max_tries // batch)):
        ends = rng.uniform(LOWER_RAD, UPPER_RAD, size=(batch, 2, 4))
        ok = _torso_clear(ends, config.torso_clearance_m).all(axis=(-2, -1))
        hands = hand_position(ends)
        ok &= np.linalg.norm(hands[:, 1] - hands[:, 0], axis=-1) >= config.min_goal_distance_m
        ends, hands = ends[ok], hands[ok]
        if len(ends):  # the path must not cross the torso
            q0, q1 = ends[:, 0], ends[:, 1]
            path = q0[:, None, :] + _PATH_T[:, None] * (q1 - q0)[:, None, :]
            ok = _torso_clear(path, 0.0).all(axis=(-2, -1))
            ends, hands = ends[ok], hands[ok]
        if not len(ends):
            continue
        found = _place_boxes_batch(rng, ends, config, lo, hi)
        scenarios = [Scenario(tuple(q[0].tolist()), tuple(h[1].tolist()), boxes, "sampled", tuple(q[1].tolist()))
                     for q, h, boxes in zip(ends, hands, found) if boxes is not None]
        if scenarios:
            return scenarios
    raise RuntimeError(f"no scenario found in {config.max_tries} tries; relax the sampler options {config}")


def check_sampler(config: SamplerConfig, seed: int = 0) -> None:
    """``ValueError`` naming the options unless the sampler finds a scenario with them: a probe from
    its own generator (seeded ``seed``), so that no env's stream of scenarios is touched. Options
    that leave no room (too many or too large boxes for the clearance) fail here, not at every reset."""
    try:
        sample_scenarios(np.random.default_rng(seed), config, batch=64)
    except RuntimeError:
        raise ValueError(f"n_obstacles={config.n_obstacles}, obstacle_half_extent_range_m={config.half_extent_range_m}, "
                         f"clearance_m={config.clearance_m}: the scenario sampler finds no scenario with these options "
                         f"in {config.max_tries} tries; use fewer or smaller boxes, or a smaller clearance") from None


def _place_boxes_batch(rng, ends: np.ndarray, config: SamplerConfig, lo: float, hi: float,
                 tries: int = 4) -> list[tuple[Box, ...] | None]:
    """For each (start, goal) pair of ``ends`` (k, 2, 4): boxes across its straight path, or None.

    Each box is centred within half its size of the hand or wrist point at a configuration
    between 30 % and 70 % of the way, so that point lies inside it: the straight path runs
    through every box. Draws ``tries`` sets of boxes per pair at once and keeps the first set
    that keeps ``clearance_m`` from the arm at both ends and from the torso, inside the workspace.
    """
    k, n = len(ends), config.n_obstacles
    q0, q1 = ends[:, 0], ends[:, 1]
    t = rng.uniform(0.3, 0.7, size=(k, tries, n))
    use_hand = rng.integers(2, size=(k, tries, n)) == 0
    q_mid = q0[:, None, None, :] + t[..., None] * (q1 - q0)[:, None, None, :]
    anchor = np.where(use_hand[..., None], point_position(q_mid, ARM_POINTS["hand"]),
                      point_position(q_mid, ARM_POINTS["wrist"]))
    halves = rng.uniform(lo, hi, size=(k, tries, n, 3))
    centers = anchor + rng.uniform(-0.5, 0.5, size=(k, tries, n, 3)) * halves
    # Clearance of every box from the arm at both ends of its own pair: (k, 2, tries * n).
    start, end = capsule_segments(ends)  # (k, 2, n_capsules, 3)
    flat_c = centers.reshape(k, 1, tries * n, 1, 3)
    flat_h = halves.reshape(k, 1, tries * n, 1, 3)
    end_clear = segments_clear(start[:, :, None], end[:, :, None], flat_c, flat_h, CAPSULE_RADII_M + config.clearance_m)
    end_clear = end_clear.all(axis=(1, 3)).reshape(k, tries, n)
    torso_clear = box_signed_distance(_TORSO_C, centers, halves + _TORSO_H) >= config.clearance_m
    inside = ((centers >= _WS_LOW) & (centers <= _WS_HIGH)).all(-1)
    ok = (end_clear & torso_clear & inside).all(-1)  # (k, tries)
    first = np.argmax(ok, axis=1)
    found: list[tuple[Box, ...] | None] = []
    for i in range(k):
        if not ok[i, first[i]]:
            found.append(None)
            continue
        c, h = centers[i, first[i]].tolist(), halves[i, first[i]].tolist()
        found.append(tuple(Box(tuple(cj), tuple(hj)) for cj, hj in zip(c, h)))
    return found


def paper_scenario() -> Scenario:
    """The paper's case: its start, the hand position of its final configuration, its obstacle as a box.

    The paper's obstacle is a sphere of radius 0.08 m inflated by 1.2 (0.096 m) at
    (0.11, -0.06, 0.10) m, treated in the y-z plane only (unbounded along x). Here it is a box
    with that y-z square, y in [-0.156, 0.036] and z in [0.004, 0.196], and x in [0.17, 0.30].
    The upper arm and elbow lie inside the y-z square near x = 0.06 m at both ends, and at the
    final configuration the forearm and hand pass just above z = 0.196 up to x = 0.16 m, so
    x = 0.17 m is the smallest start (on a 1 cm grid) that leaves the whole arm at least 1 cm clear
    at the start (7.6 cm) and the final configuration (1.5 cm); the hand's straight-line path is
    then inside the box from 37 % to 80 % of the way, up to 1.6 cm deep. The box reaches
    x = 0.30 m, past the arm's reach in front of the shoulder.
    """
    radius = PAPER_SPHERE_RADIUS_M * PAPER_SPHERE_SAFETY
    _, cy, cz = PAPER_SPHERE_CENTER_M
    x_lo, x_hi = 0.17, 0.30
    center = ((x_lo + x_hi) / 2.0, cy, cz)
    half = ((x_hi - x_lo) / 2.0, radius, radius)
    goal = tuple(map(float, hand_position(np.array(PAPER_THETA_FINAL_RAD))))
    return Scenario(PAPER_THETA_INIT_RAD, goal, (Box(center, half),), "paper", PAPER_THETA_FINAL_RAD)


def _vector(value, name: str, size: int) -> np.ndarray:
    arr = real_array(name, value)  # refuses strings, booleans, None and complex numbers, naming the field
    if arr.shape != (size,):
        raise ValueError(f"{name} has shape {arr.shape}; expected ({size},)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}={arr.tolist()} contains NaN or infinity")
    return arr


def scenario_from_options(options: dict, rng: np.random.Generator, config: SamplerConfig,
                          collision_margin_m: float = 0.0, sample: Any = None) -> Scenario:
    """The scenario a `reset(options=...)` asks for, validated; raises ValueError naming the field.

    A start closer than ``collision_margin_m`` to the torso or a box (a collision at once) is
    rejected, and so are a box that overlaps the torso, a target inside the torso or a box, box
    centres and targets outside `WORKSPACE_LOW_M`..`WORKSPACE_HIGH_M` and half extents above
    `MAX_BOX_HALF_EXTENT_M`. Given parts are checked before anything is drawn from ``rng``; only
    when sampled parts never fit the given ones (32 draws) is the error raised after drawing.

    Keys: ``"scenario"`` ("paper" or "random"), or any of ``"start"`` (rad), ``"goal"`` (m),
    ``"obstacles"`` (a list of {"center": xyz, "half_extents": xyz}); missing parts are sampled.
    ``sample``: what "random" draws (a callable returning the next sampled scenario, as a reset
    without options would; default: `sample_scenario` from ``rng``).
    """
    known = {"scenario", "start", "goal", "obstacles"}
    unknown = set(options) - known
    if unknown:
        raise ValueError(f"options has unknown keys {sorted(unknown)}; known keys are {sorted(known)}")
    if "scenario" in options:
        name = options["scenario"]
        if not isinstance(name, str) or name not in ("paper", "random"):
            raise ValueError(f"options['scenario']={name!r} is not 'paper' or 'random'")
        if len(options) > 1:
            raise ValueError("options['scenario'] cannot be combined with start, goal or obstacles")
        if name == "paper":
            return paper_scenario()
        return sample() if sample is not None else sample_scenario(rng, config)
    # Every given part is validated, alone and against the other given parts, before anything
    # is drawn from ``rng``: a rejected option consumes none of the random stream.
    start_given = goal_given = obstacles_given = None
    if "start" in options:
        start_given = _vector(options["start"], "options['start']", 4)
        for i, (value, low, high) in enumerate(zip(start_given, LOWER_RAD, UPPER_RAD)):
            if value < low:
                raise ValueError(f"options['start'][{i}]={value} is below {JOINT_NAMES[i]}'s lower limit {low} rad")
            if value > high:
                raise ValueError(f"options['start'][{i}]={value} is above {JOINT_NAMES[i]}'s upper limit {high} rad")
        torso = float(arm_torso_clearance(start_given))
        if torso <= collision_margin_m:
            raise ValueError(f"options['start']={start_given.tolist()} puts the arm {torso:.4f} m from the torso "
                             f"(inside the torso or within the collision margin {collision_margin_m} m)")
    if "goal" in options:
        goal = _vector(options["goal"], "options['goal']", 3)
        _check_in_workspace(goal, "options['goal']")
        if box_signed_distance(goal, _TORSO_C, _TORSO_H) < 0.0:
            raise ValueError(f"options['goal']={goal.tolist()} lies inside the torso (centre {list(TORSO_CENTER_M)}, "
                             f"half extents {list(TORSO_HALF_EXTENTS_M)})")
        goal_rad, residual = solve_hand_ik(goal)
        if residual > REACH_TOLERANCE_M:
            raise ValueError(f"options['goal']={goal.tolist()} is unreachable: the hand gets no closer "
                             f"than {residual:.4f} m")
        goal_given = (goal, goal_rad)
    if "obstacles" in options:
        obstacles_given = _boxes_from_options(options["obstacles"])
        for i, box in enumerate(obstacles_given):
            if start_given is not None:
                _check_clear_of_start(box, i, start_given, collision_margin_m)
            if goal_given is not None:
                _check_goal_outside(goal_given[0], box, i)
    # Parts left out are sampled: start and goal from a sampled scenario, boxes across the
    # straight path between the start and the goal configuration, as the sampler places them;
    # sampled parts are drawn again until they fit the given ones.
    for _ in range(32):
        base = None if (start_given is not None and goal_given is not None) else sample_scenario(rng, config)
        start = start_given if start_given is not None else np.asarray(base.start_rad)
        goal, goal_rad = goal_given if goal_given is not None else (np.asarray(base.goal_m), base.goal_rad)
        obstacles = obstacles_given if obstacles_given is not None else _boxes_across(rng, start, goal_rad, config)
        if obstacles is None:
            continue
        try:
            for i, box in enumerate(obstacles):
                _check_clear_of_start(box, i, start, collision_margin_m)
                _check_goal_outside(goal, box, i)
        except ValueError:
            continue
        break
    else:
        raise ValueError(f"options {sorted(options)} leave parts to sample, and none of 32 draws fits the given "
                         f"parts with the sampler's clearance {config.clearance_m} m and the collision margin "
                         f"{collision_margin_m} m; give the missing parts")
    return Scenario(tuple(map(float, start)), tuple(map(float, goal)), obstacles, "custom",
                    None if goal_rad is None else tuple(map(float, goal_rad)))


_TORSO_C, _TORSO_H = np.asarray(TORSO_CENTER_M), np.asarray(TORSO_HALF_EXTENTS_M)


def _check_in_workspace(point: np.ndarray, name: str) -> None:
    """ValueError naming ``name`` unless ``point`` lies within WORKSPACE_LOW_M..WORKSPACE_HIGH_M."""
    if np.any(point < _WS_LOW) or np.any(point > _WS_HIGH):
        raise ValueError(f"{name}={np.asarray(point).tolist()} lies outside the workspace "
                         f"{list(WORKSPACE_LOW_M)}..{list(WORKSPACE_HIGH_M)} m")


def _check_clear_of_start(box: Box, i: int, start: np.ndarray, margin_m: float) -> None:
    clearance = float(arm_box_clearance(start, box.center, box.half_extents)[0])
    if clearance <= margin_m:
        raise ValueError(f"options['obstacles'][{i}] (center {list(box.center_m)}, half_extents "
                         f"{list(box.half_extents_m)}) is {clearance:.4f} m from the arm at the start "
                         f"configuration: it overlaps it or lies within the collision margin {margin_m} m")


def _check_goal_outside(goal: np.ndarray, box: Box, i: int) -> None:
    if box_signed_distance(goal, box.center, box.half_extents) < 0.0:
        raise ValueError(f"options['goal']={np.asarray(goal).tolist()} lies inside options['obstacles'][{i}]")


def _boxes_from_options(boxes: Any) -> tuple[Box, ...]:
    if not isinstance(boxes, (list, tuple)):
        raise ValueError(f"options['obstacles']={boxes!r} must be a list of dicts with center and half_extents")
    obstacles = []
    for i, box in enumerate(boxes):
        if not isinstance(box, dict) or set(box) != {"center", "half_extents"}:
            raise ValueError(f"options['obstacles'][{i}]={box!r} must be a dict with keys center, half_extents")
        c = _vector(box["center"], f"options['obstacles'][{i}]['center']", 3)
        h = _vector(box["half_extents"], f"options['obstacles'][{i}]['half_extents']", 3)
        if np.any(h <= 0):
            raise ValueError(f"options['obstacles'][{i}]['half_extents']={h.tolist()} must all be positive")
        if np.any(h > MAX_BOX_HALF_EXTENT_M):
            raise ValueError(f"options['obstacles'][{i}]['half_extents']={h.tolist()} exceeds the largest half "
                             f"extent {MAX_BOX_HALF_EXTENT_M} m")
        _check_in_workspace(c, f"options['obstacles'][{i}]['center']")
        box_ = Box(tuple(map(float, c)), tuple(map(float, h)))
        if box_signed_distance(_TORSO_C, box_.center, box_.half_extents + _TORSO_H) < 0.0:
            raise ValueError(f"options['obstacles'][{i}] (center {list(box_.center_m)}, half_extents "
                             f"{list(box_.half_extents_m)}) overlaps the torso")
        obstacles.append(box_)
    return tuple(obstacles)


def _boxes_across(rng: np.random.Generator, q0: np.ndarray, q1, config: SamplerConfig,
                  tries: int = 16) -> tuple[Box, ...] | None:
    """Boxes across the straight path from q0 to q1 (clear of both ends), or None."""
    q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    start, end = capsule_segments(np.stack([q0, q1]))
    for _ in range(tries):
        found = _place_boxes(rng, q0, q1, config, start, end, *config.half_extent_range_m)
        if found is not None:
            return found.obstacles
    return None
