"""A roadmap of the arm's joint space, built once and searched for every first plan.

A probabilistic roadmap (Kavraki et al., 1996): configurations drawn within the joint limits,
each joined to its nearest neighbours by straight segments, with the arm points' positions at
every node and every sample of every segment computed once, when it is built. A query then needs
no kinematics for the roadmap: it measures the clearance of all those positions from the boxes
in a few array operations (``Roadmap.sample_clear``), keeps the edges whose
samples are all clear, joins the start and the goals to their nearest clear nodes, and takes the
shortest path by Dijkstra's algorithm in the step-limit metric (the time the path takes), its
corners then cut (``guesses.shortcut``).

It is what the RRT-Connect search does, without growing a tree for each problem: the roadmap
knows nothing of boxes, so one serves every scenario.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from nao_reach_env.robot_spec import LOWER_RAD, MAX_SPEED_RAD_S, UPPER_RAD

from .fastkin import ARM_POINTS, arm_point_positions
from .guesses import PlannerClearance, segment_clearance_m, shortcut
from .terms import ObstacleRows

__all__ = ["Roadmap", "RoadmapSearch", "build_roadmap", "default_roadmap"]


class RoadmapSearch(NamedTuple):
    """What :meth:`Roadmap.search` found: the path (or None), and whether the start and any goal
    were joined to the roadmap's clear nodes (when both were and there is no path, the clear part
    of the roadmap has no way between them)."""

    path: np.ndarray | None
    start_joined: bool
    goal_joined: bool


@dataclass(frozen=True, eq=False)
class Roadmap:
    """Nodes (N, 4) joined by edges (E, 2), with the arm points' positions precomputed.

    ``samples`` (S, 4) are the nodes, then every edge's interior samples; ``sample_edge`` (S,)
    names the edge of each (-1 for a node); ``positions`` (P, S, 3) are the positions of the
    points ``points`` (every ``fastkin.ARM_POINTS``) at each sample. ``scale`` (4,) maps joint
    angles to the metric the neighbours were found in.
    """

    nodes: np.ndarray
    edges: np.ndarray
    samples: np.ndarray
    sample_edge: np.ndarray
    positions: np.ndarray
    points: tuple[str, ...]
    scale: np.ndarray
    resolution_rad: float

    def __post_init__(self) -> None:
        for array in (self.nodes, self.edges, self.samples, self.sample_edge, self.positions, self.scale):
            array.flags.writeable = False  # the kept values depend on them
        object.__setattr__(self, "_tree", cKDTree(self.nodes * self.scale))
        object.__setattr__(self, "_zero_margin", {})  # see _values_at_zero_margin

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    def sample_clear(self, clearance: PlannerClearance) -> np.ndarray:
        """Which samples (S,) keep ``clearance`` >= 0, row by row of its obstacle rows.

        A row's value at margin m is m plus its value at a zero margin (the depth inside the box,
        or less the distance outside it), which depends only on the point and the box: those
        values are measured at every sample once and kept for the rows to come
        (``_values_at_zero_margin``): the tiers of one first plan share their boxes.
        """
        ok = np.ones(len(self.samples), dtype=bool)
        for row in clearance.rows:  # clearance >= 0: the value at zero margin <= -(margin + room)
            ok &= self._values_at_zero_margin(row) <= -(row.margin_m + clearance.extra_m)
        return ok

    def _values_at_zero_margin(self, row: ObstacleRows) -> np.ndarray:
        """The values (S,) of ``row`` (a box that stays) at every sample with a zero margin; the
        40 points and boxes last used are kept (three boxes and the torso, as one tier's square and
        rounded rows of five points see them: the torso's box changes with the tier's margins)."""
        key = (row.point, row.box_lower.tobytes(), row.box_upper.tobytes(), row.rounded)
        values = self._zero_margin.pop(key, None)  # popped and put back: the newest come last
        if values is None:
            if len(self._zero_margin) >= 40:
                self._zero_margin.pop(next(iter(self._zero_margin)))
            at_zero = ObstacleRows(row.point, row.box_lower[0], row.box_upper[0], 0.0, 1, row.label,
                                   rounded=row.rounded)
            values = at_zero.values(self.positions[self.points.index(row.point)])
            values.flags.writeable = False
        self._zero_margin[key] = values
        return values

    def edge_clear(self, clearance: PlannerClearance) -> tuple[np.ndarray, np.ndarray]:
        """Which nodes (N,) and which edges (E,) keep ``clearance`` >= 0 at every sample."""
        ok = self.sample_clear(clearance)
        node_ok = ok[:self.n_nodes]
        blocked = np.zeros(len(self.edges), dtype=bool)
        blocked[self.sample_edge[~ok & (self.sample_edge >= 0)]] = True
        edge_ok = ~blocked & node_ok[self.edges[:, 0]] & node_ok[self.edges[:, 1]]
        return node_ok, edge_ok

    def search(self, q_start: np.ndarray, q_goals: np.ndarray, clearance: PlannerClearance,
               step_rad: np.ndarray, k_connect: int = 12) -> RoadmapSearch:
        """The shortest path (k, 4) from q_start to any of q_goals (m, 4) through the roadmap
        whose segments keep ``clearance`` >= 0 at their samples, its corners cut (None if the
        clear part of the roadmap does not join them), and whether the start and any goal were
        joined to the roadmap.

        The start and each clear goal are joined to their ``k_connect`` nearest clear nodes (and
        the start straight to each goal) by segments checked by kinematics. A start short of the
        clearance (an arm close to the torso) needs its segments only not to get closer. Lengths
        are the steps taken at the per-joint ``step_rad``.
        """
        q_start = np.asarray(q_start, dtype=float).reshape(4)
        step_rad = np.broadcast_to(np.asarray(step_rad, dtype=float), (4,))
        goals = np.asarray(q_goals, dtype=float).reshape(-1, 4)
        if len(goals):
            goals = goals[clearance(goals) >= 0.0]
        if len(goals) == 0:
            return RoadmapSearch(None, False, False)
        node_ok, edge_ok = self.edge_clear(clearance)
        start_floor = min(float(clearance(q_start)), 0.0) - 1e-9
        n, m = self.n_nodes, len(goals)
        ends = np.vstack([q_start[None], goals])  # graph vertices n (the start), n + 1 ... (goals)
        _, near = self._tree.query(ends * self.scale, k=min(4 * k_connect, n), p=np.inf)
        rows, cols = [], []
        for i, (q, floor) in enumerate(zip(ends, [start_floor] + [-1e-9] * m)):
            cand = near[i][node_ok[near[i]]][:k_connect]
            if len(cand) == 0:
                continue
            a, b = np.broadcast_arrays(q, self.nodes[cand])
            good = cand[segment_clearance_m(clearance, a, b, self.resolution_rad) >= floor]
            rows += [n + i] * len(good)
            cols += good.tolist()
        start_joined, goal_joined = n in rows, any(r > n for r in rows)
        direct = segment_clearance_m(clearance, *np.broadcast_arrays(q_start, goals), self.resolution_rad)
        for j in np.flatnonzero(direct >= start_floor):
            rows.append(n), cols.append(n + 1 + j)
        if not rows:
            return RoadmapSearch(None, start_joined, goal_joined)
        e = self.edges[edge_ok]
        src = np.concatenate([e[:, 0], rows])
        dst = np.concatenate([e[:, 1], cols])
        verts = np.vstack([self.nodes, ends])
        weight = np.abs((verts[dst] - verts[src]) / step_rad).max(axis=1) + 1e-9  # a zero weight is no edge
        graph = coo_matrix((weight, (src, dst)), shape=(n + 1 + m, n + 1 + m)).tocsr()
        dist, pred = dijkstra(graph, directed=False, indices=n, return_predecessors=True)
        best = n + 1 + int(np.argmin(dist[n + 1:]))
        if not np.isfinite(dist[best]):
            return RoadmapSearch(None, start_joined, goal_joined)
        chain = [best]
        while chain[-1] != n:
            chain.append(int(pred[chain[-1]]))
        return RoadmapSearch(shortcut(verts[chain[::-1]], clearance, self.resolution_rad), start_joined, goal_joined)


def build_roadmap(n_nodes: int = 2000, k_neighbours: int = 10, seed: int = 0,
                  resolution_rad: float = 0.05) -> Roadmap:
    """A roadmap of ``n_nodes`` configurations drawn uniformly within the joint limits (seeded),
    each joined to its ``k_neighbours`` nearest in the per-joint step metric (the largest joint
    move over that joint's speed limit), segments sampled every ``resolution_rad``."""
    for name, value in (("n_nodes", n_nodes), ("k_neighbours", k_neighbours)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 2:
            raise ValueError(f"{name}={value!r} must be an integer of at least 2")
    if not (np.isfinite(resolution_rad) and resolution_rad > 0):
        raise ValueError(f"resolution_rad={resolution_rad!r} must be positive and finite")
    rng = np.random.default_rng(seed)
    nodes = LOWER_RAD + rng.random((n_nodes, 4)) * (UPPER_RAD - LOWER_RAD)
    scale = 1.0 / np.broadcast_to(np.asarray(MAX_SPEED_RAD_S, dtype=float), (4,))
    _, near = cKDTree(nodes * scale).query(nodes * scale, k=min(k_neighbours + 1, n_nodes), p=np.inf)
    pairs = np.stack([np.repeat(np.arange(n_nodes), near.shape[1] - 1), near[:, 1:].ravel()], axis=1)
    pairs = np.sort(pairs, axis=1)  # each edge once, from its lower node
    edges = np.unique(pairs[pairs[:, 0] != pairs[:, 1]], axis=0)
    a, b = nodes[edges[:, 0]], nodes[edges[:, 1]]
    # Interior samples of each edge: no two neighbours further apart than the resolution.
    counts = np.maximum(np.ceil(np.abs(b - a).max(axis=1) / resolution_rad).astype(int), 1) - 1
    edge_of = np.repeat(np.arange(len(edges)), counts)
    step = np.arange(len(edge_of)) - np.repeat(np.cumsum(counts) - counts, counts) + 1
    frac = (step / (counts[edge_of] + 1))[:, None]
    interior = a[edge_of] * (1 - frac) + b[edge_of] * frac
    samples = np.vstack([nodes, interior])
    sample_edge = np.concatenate([np.full(n_nodes, -1), edge_of])
    points = tuple(ARM_POINTS)
    chunks = np.array_split(samples, max(1, len(samples) // 20000))
    positions = np.ascontiguousarray(np.concatenate([arm_point_positions(c, points) for c in chunks], axis=1))
    return Roadmap(nodes, edges, samples, sample_edge, positions, points, scale, float(resolution_rad))


@functools.cache
def default_roadmap(n_nodes: int = 2000, k_neighbours: int = 10) -> Roadmap:
    """The roadmap the policy's first plans search (built on first use, then shared)."""
    return build_roadmap(n_nodes, k_neighbours)
