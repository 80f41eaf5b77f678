"""Initial guesses that go round the boxes: joint-space paths through via configurations, or grown
by RRT-Connect.

SCP is a local method: from a straight joint-space line that passes through a box it can stall
against the box's faces (every way round looks uphill). A guess that already goes round gives it
a feasible neighbourhood to start from, the way TrajOpt is seeded from a sampling-based path. The
vias are tried in two families, both checked with the arm's exact capsules:

- *ways round*: the hand put beside each face of each box (over, under, left, right, in front,
  behind), by inverse kinematics from the midway configuration;
- *samples*: configurations drawn uniformly within the joint limits (seeded, so deterministic).

A path is kept if its straight segments (start to via to goal, or through two vias when no
single one will do) keep a clearance function non-negative: :func:`planner_clearance` measures
it with the planner's own obstacle rows (each constrained point outside each box inflated by
its margin, along at least one axis, or as a Euclidean distance), so the guess is feasible for the
planner at every sample (the first segment only as feasible as the start, if the start itself
is short of it). Paths come back shortest first (in the per-joint step-limit metric, which is
the time the path takes).

Where no via path is clear, :func:`rrt_connect` grows trees from the start and from the target's
IK solutions through random configurations until they join, in the same clearance, and
:func:`shortcut` then cuts the corners of the path it finds.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator

import numpy as np

from nao_reach_env.geometry import CAPSULE_RADII_M
from nao_reach_env.ik import solve_hand_ik_batch
from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD

from .fastkin import arm_point_positions
from .problem import PlanningProblem
from .scp import run_to_end
from .terms import ObstacleBatch, ObstacleRows, build_terms

__all__ = ["PlannerClearance", "face_vias", "path_knots", "path_steps", "planner_clearance", "rrt_connect",
           "rrt_connect_steps", "segment_clearance_m", "shortcut", "via_paths"]

ClearanceFn = Callable[[np.ndarray], np.ndarray]

# Faces as (axis, sign): -x, +x, -y, +y, -z, +z.
_FACES = [(a, s) for a in range(3) for s in (-1.0, 1.0)]


class PlannerClearance:
    """How far (m) configurations are inside a problem's obstacle-free set, measured by its own
    obstacle rows (``terms.ObstacleRows``): a :data:`ClearanceFn`, made by :func:`planner_clearance`.

    Called on configurations theta (..., 4), it computes the rows' arm points by kinematics;
    ``rows`` and ``extra_m`` let a roadmap measure it from positions it computed once
    (``roadmap.Roadmap.sample_clear``).
    """

    def __init__(self, problem: PlanningProblem, extra_m: float = 0.0) -> None:
        if problem.obstacle_shifts_m is not None:
            raise ValueError("planner_clearance measures configurations at no particular time: give a problem whose "
                             "obstacles stay (obstacle_shifts_m=None)")
        rows = [t for t in build_terms(problem).terms if isinstance(t, ObstacleRows)]
        self.rows: list[ObstacleRows] = rows  # each a point and a box that stays (one knot of bounds)
        self.points: tuple[str, ...] = tuple(sorted({r.point for r in rows}))
        self._batch = ObstacleBatch(rows) if rows else None  # every row at once: the searches' hot path
        self._index = np.array([self.points.index(r.point) for r in rows], dtype=int)
        self.extra_m = float(extra_m)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        if self._batch is None:
            return np.full(theta.shape[:-1], np.inf)
        pos = arm_point_positions(theta.reshape(-1, 4), self.points)[self._index]  # (A, K, 3)
        inside = self._batch.values(pos).max(axis=0)  # depth past the margin
        return (-inside - self.extra_m).reshape(theta.shape[:-1])


def planner_clearance(problem: PlanningProblem, extra_m: float = 0.0) -> PlannerClearance:
    """A function of configurations theta (..., 4): how far (m) they are inside the planner's
    obstacle-free set, measured by the problem's own obstacle rows (``terms.ObstacleRows``).

    For every constrained point and obstacle: how far the point is outside the obstacle's box
    inflated by the point's margin (along its most separating axis, as the rows ask for one face
    to be cleared; as a Euclidean distance if the problem's ``rounded_obstacles``), less
    ``extra_m``; the least of these over points and obstacles. Positive: feasible
    with room; +inf without obstacles. The rows are built once, for every call. The obstacles
    must stay where they are (a ValueError otherwise): the initial guesses round moving boxes are
    searched for against where the boxes are now.
    """
    return PlannerClearance(problem, extra_m)


def path_steps(path: np.ndarray, step_rad: np.ndarray) -> float:
    """Steps a piecewise-linear joint path (k, 4) takes at the per-joint step limits."""
    return float(sum(np.max(np.abs(b - a) / step_rad) for a, b in itertools.pairwise(path)))


def segment_clearance_m(clearance: ClearanceFn, q_from: np.ndarray, q_to: np.ndarray,
                        resolution_rad: float = 0.05) -> np.ndarray:
    """The least of ``clearance`` along straight joint segments q_from -> q_to ((..., 4) each).

    The segments are sampled every ``resolution_rad`` of the largest joint move (the same count
    for all, the longest's).
    """
    q_from, q_to = np.broadcast_arrays(np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float))
    n = max(int(np.ceil(np.abs(q_to - q_from).max(initial=0.0) / resolution_rad)), 1)
    a = np.linspace(0.0, 1.0, n + 1)[:, None]
    samples = q_from[..., None, :] * (1 - a) + q_to[..., None, :] * a  # (..., n + 1, 4)
    return clearance(samples).min(axis=-1)


# How far beyond a box face (and the largest capsule radius) the via paths' ways round put the hand.
FACE_VIA_OFFSET_M = 0.02


def face_vias(q_start: np.ndarray, q_goal: np.ndarray, boxes: np.ndarray,
              offset_m: float = FACE_VIA_OFFSET_M) -> np.ndarray:
    """Configurations (k, 4) that put the hand ``offset_m`` beyond the middle of each box face.

    The IK starts from the configuration midway between start and goal, so each via is a way
    round on the way, not a detour to another arm posture.
    """
    mid = 0.5 * (np.asarray(q_start, dtype=float) + np.asarray(q_goal, dtype=float))
    seeds = np.vstack([mid, q_start, q_goal])
    points = []
    for box in np.asarray(boxes, dtype=float).reshape(-1, 6):
        for axis, sign in _FACES:
            point = box[:3].copy()
            point[axis] += sign * (box[3 + axis] + CAPSULE_RADII_M.max() + offset_m)
            points.append(point)
    # Every face's IK in one batch, each as it would be alone (``solve_hand_ik_batch``).
    q, err = solve_hand_ik_batch(np.array(points).reshape(-1, 3), seeds, iterations=40)
    return q[err < 0.02].reshape(-1, 4)  # the hand may not reach every face; near enough is a way round too


def via_paths(q_start: np.ndarray, q_goal: np.ndarray, clearance: ClearanceFn, boxes: np.ndarray,
              step_rad: np.ndarray, n_samples: int = 200, max_paths: int = 3,
              seed: int = 0, chunk: int = 32, n_pairs: int = 12,
              face_vias_rad: np.ndarray | None = None) -> list[np.ndarray]:
    """Collision-free paths start -> via(s) -> goal, shortest first, at most ``max_paths``.

    Paths through one via (3, 4) are searched first; if there is none, paths through two (4, 4):
    the ``n_pairs`` shortest vias clear from the start joined to those clear to the goal.
    clearance: maps configurations (..., 4) to a clearance (...), which must be >= 0 along every
    segment (e.g. :func:`planner_clearance`). boxes (n, 6), centres and half extents: for the
    ways round (:func:`face_vias`). step_rad: per-joint step limits; a path's length is the
    number of steps it takes. The random vias are drawn with ``seed``. A via closer than 0.2 rad
    (per joint) to a kept path's first via is dropped, so the paths are different ways round.
    face_vias_rad: ``face_vias(q_start, q_goal, boxes)`` if already computed (it depends on
    neither the clearance nor the step limits, so searches with other margins can share it).
    """
    q_start, q_goal = np.asarray(q_start, dtype=float), np.asarray(q_goal, dtype=float)
    step_rad = np.broadcast_to(np.asarray(step_rad, dtype=float), (4,))
    rng = np.random.default_rng(seed)
    if face_vias_rad is None:
        face_vias_rad = face_vias(q_start, q_goal, boxes)
    vias = np.vstack([face_vias_rad, LOWER_RAD + rng.random((n_samples, 4)) * (UPPER_RAD - LOWER_RAD)])

    def steps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return (np.abs(b - a) / step_rad).max(axis=-1)

    # A start that is itself short of the clearance (an arm that starts close to the torso)
    # only needs its first segment not to get closer.
    start_floor = min(float(clearance(q_start)), 0.0) - 1e-9

    def clear(a: np.ndarray, b: np.ndarray, floor: float = 0.0) -> np.ndarray:
        a, b = np.broadcast_arrays(a, b)
        return segment_clearance_m(clearance, a, b) >= floor

    vias = vias[clearance(vias) >= 0.0]
    vias = vias[np.argsort(steps(q_start, vias) + steps(vias, q_goal), kind="stable")]
    paths: list[np.ndarray] = []
    from_start = np.zeros(len(vias), dtype=bool)
    to_goal = np.zeros(len(vias), dtype=bool)
    # In chunks, shortest first, stopping once enough paths are found: most of the cost is here.
    for lo in range(0, len(vias), chunk):
        part = vias[lo:lo + chunk]
        from_start[lo:lo + chunk] = clear(q_start, part, start_floor)
        to_goal[lo:lo + chunk] = clear(part, q_goal)
        for via in vias[lo:lo + chunk][from_start[lo:lo + chunk] & to_goal[lo:lo + chunk]]:
            if all(np.abs(via - p[1]).max() > 0.2 for p in paths):
                paths.append(np.vstack([q_start, via, q_goal]))
        if len(paths) >= max_paths:
            return paths[:max_paths]
    if paths:
        return paths
    a_vias, b_vias = vias[from_start][:n_pairs], vias[to_goal][:n_pairs]  # vias are sorted already
    if len(a_vias) == 0 or len(b_vias) == 0:
        return []
    a_all, b_all = np.repeat(a_vias, len(b_vias), axis=0), np.tile(b_vias, (len(a_vias), 1))
    joined = clear(a_all, b_all)
    length = steps(q_start, a_all) + steps(a_all, b_all) + steps(b_all, q_goal)
    for i in np.argsort(np.where(joined, length, np.inf), kind="stable"):
        if not joined[i] or len(paths) >= max_paths:
            break
        if all(np.abs(a_all[i] - p[1]).max() > 0.2 for p in paths):
            paths.append(np.vstack([q_start, a_all[i], b_all[i], q_goal]))
    return paths


def shortcut(path: np.ndarray, clearance: ClearanceFn, resolution_rad: float = 0.05) -> np.ndarray:
    """``path`` (k, 4) with its corners cut: from each kept vertex, straight on to the furthest later
    vertex the segment to which keeps ``clearance`` >= 0, or, from a vertex short of it, gets no
    closer than that vertex (segments sampled every ``resolution_rad``). The path's own segments
    are taken as checked already. The first and last vertices stay; the path only gets shorter."""
    path = np.asarray(path, dtype=float)
    if path.ndim != 2 or path.shape[1] != 4 or len(path) == 0:
        raise ValueError(f"path has shape {path.shape}; expected (k >= 1, 4)")
    kept, i = [path[0]], 0
    while i < len(path) - 1:
        floor = min(float(clearance(path[i])), 0.0) - 1e-9
        ok = segment_clearance_m(clearance, path[i], path[i + 1:], resolution_rad) >= floor
        ok[0] = True  # the path's own segment (already checked)
        i += int(np.flatnonzero(ok)[-1]) + 1
        kept.append(path[i])
    return np.array(kept)


def rrt_connect(q_start: np.ndarray, q_goals: np.ndarray, clearance: ClearanceFn, step_rad: np.ndarray,
                seed: int = 0, max_samples: int = 1500, extend_steps: float = 2.0,
                resolution_rad: float = 0.05) -> np.ndarray | None:
    """A path (k, 4) from q_start to one of q_goals (m, 4) by RRT-Connect, or None: what
    :func:`rrt_connect_steps` returns, run to its end."""
    return run_to_end(rrt_connect_steps(q_start, q_goals, clearance, step_rad, seed, max_samples, extend_steps,
                                        resolution_rad))


def rrt_connect_steps(q_start: np.ndarray, q_goals: np.ndarray, clearance: ClearanceFn, step_rad: np.ndarray,
                      seed: int = 0, max_samples: int = 1500, extend_steps: float = 2.0,
                      resolution_rad: float = 0.05, pause_every: int = 25) -> Iterator[None]:
    """A path (k, 4) from q_start to one of q_goals (m, 4) whose straight segments keep
    ``clearance`` >= 0 at their samples, by RRT-Connect (Kuffner and LaValle, 2000), with its
    corners cut (:func:`shortcut`); None if ``max_samples`` random configurations grow none.

    Two trees, one rooted at the start and one at every goal that is clear, grow in turn: one
    extends a step of ``extend_steps`` control steps (per-joint ``step_rad``, the metric the
    path's time is measured in) towards a configuration drawn within the joint limits, the other
    then reaches straight for the new node, as far as it stays clear. Segments are sampled every
    ``resolution_rad`` of the largest joint move (between samples the clearance may dip: give it
    some room). A segment from a configuration short of the clearance (a start near the torso)
    only needs not to get closer than it, so nodes grown from such a start may be short of it too,
    never more than the start. Seeded: the same inputs give the same path.

    A generator, checked when called: it yields None after every ``pause_every`` samples (where a
    caller with a deadline may pause it) and returns the path, or None.
    """
    q_start = np.asarray(q_start, dtype=float)
    step_rad = np.broadcast_to(np.asarray(step_rad, dtype=float), (4,))
    if isinstance(max_samples, bool) or not isinstance(max_samples, (int, np.integer)) or max_samples < 0:
        raise ValueError(f"max_samples={max_samples!r} must be a non-negative integer")
    for name, value in (("extend_steps", extend_steps), ("resolution_rad", resolution_rad)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}={value!r} must be positive and finite")
    if not (np.all(np.isfinite(step_rad)) and np.all(step_rad > 0)):
        raise ValueError(f"step_rad={step_rad.tolist()} must be positive and finite")
    if isinstance(pause_every, bool) or not isinstance(pause_every, (int, np.integer)) or pause_every < 1:
        raise ValueError(f"pause_every={pause_every!r} must be a positive integer")
    return _rrt_connect(q_start, np.asarray(q_goals, dtype=float), clearance, step_rad, seed, max_samples,
                        extend_steps, resolution_rad, int(pause_every))


def _rrt_connect(q_start: np.ndarray, q_goals: np.ndarray, clearance: ClearanceFn, step_rad: np.ndarray,
                 seed: int, max_samples: int, extend_steps: float, resolution_rad: float,
                 pause_every: int) -> Iterator[None]:
    """:func:`rrt_connect_steps`' search, its inputs checked."""
    goals = np.asarray(q_goals, dtype=float).reshape(-1, 4)
    goals = goals[clearance(goals) >= 0.0]
    if len(goals) == 0:
        return None
    rng = np.random.default_rng(seed)
    scale = 1.0 / step_rad  # joint angles -> control steps
    # A tree: its nodes (n, 4), their parents (n,) and clearances (n,), in growing buffers.
    cap = 2 * max_samples + len(goals) + 2
    nodes = [np.empty((cap, 4)), np.empty((cap, 4))]
    parent = [np.full(cap, -1), np.full(cap, -1)]
    floor = [np.empty(cap), np.empty(cap)]  # how close a segment from the node may get
    size = [1, len(goals)]
    nodes[0][0], nodes[1][:len(goals)] = q_start, goals
    floor[0][0], floor[1][:len(goals)] = min(float(clearance(q_start)), 0.0) - 1e-9, -1e-9

    def reach(t: int, k: int, target: np.ndarray, max_steps: float) -> tuple[int, bool]:
        """Straight from node k of tree t towards target, at most ``max_steps`` steps, as far as it
        keeps the node's floor: (the furthest node added, or -1; whether it is the target)."""
        a = nodes[t][k]
        gap = float(np.abs((target - a) * scale).max())
        end = target if gap <= max_steps else a + (target - a) * (max_steps / gap)
        n = max(int(np.ceil(np.abs(end - a).max() / resolution_rad)), 1)
        line = a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (end - a)
        c = clearance(line)
        blocked = np.flatnonzero(c < floor[t][k])
        last = n - 1 if len(blocked) == 0 else int(blocked[0]) - 1
        if last < 0:
            return -1, False
        i = size[t]
        nodes[t][i], parent[t][i], floor[t][i] = line[last], k, min(float(c[last]), 0.0) - 1e-9
        size[t] += 1
        return i, last == n - 1 and gap <= max_steps

    def nearest(t: int, x: np.ndarray) -> int:
        return int(np.argmin(np.abs((nodes[t][:size[t]] - x) * scale).max(axis=1)))

    def branch(t: int, k: int) -> list[np.ndarray]:
        out = []
        while k >= 0:
            out.append(nodes[t][k])
            k = int(parent[t][k])
        return out

    grow = 0  # the tree that extends this time (0: the start's)
    for sample in range(max_samples):
        if sample and sample % pause_every == 0:
            yield None
        x = LOWER_RAD + rng.random(4) * (UPPER_RAD - LOWER_RAD)
        new, _ = reach(grow, nearest(grow, x), x, extend_steps)
        if new >= 0:
            other = 1 - grow
            k, joined = reach(other, nearest(other, nodes[grow][new]), nodes[grow][new], np.inf)
            if joined:
                ends = (new, k) if grow == 0 else (k, new)
                path = branch(0, ends[0])[::-1] + branch(1, ends[1])[1:]
                return shortcut(np.array(path), clearance, resolution_rad)
        grow = 1 - grow
    return None


def path_knots(path: np.ndarray, step_rad: np.ndarray, n_knots: int) -> np.ndarray | None:
    """The knots (n_knots, 4) that follow a piecewise-linear joint path at the step limits,
    then hold at its end; None if the path takes more than ``n_knots`` steps."""
    knots = []
    for q_a, q_b in itertools.pairwise(path):
        n = max(int(np.ceil(np.max(np.abs(q_b - q_a) / step_rad) - 1e-9)), 1)
        a = np.arange(1, n + 1)[:, None] / n
        knots.append(q_a + a * (q_b - q_a))
    knots = np.vstack(knots)
    if len(knots) > n_knots:
        return None
    return np.vstack([knots, np.repeat(knots[-1:], n_knots - len(knots), axis=0)])
