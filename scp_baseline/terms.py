"""Constraint terms on arm points: their true values and their local models.

A term owns a fixed number of rows; row r constrains knot ``knots[r]`` by ``g_r(theta) <= 0``
(plus a penalised slack in the subproblem). :class:`ArmTerms` gives g under the true kinematics
(``values``) and, at the current iterate, g's value, gradient and Hessian with respect to the
knot's joint angles (``model``, a :class:`~scp_baseline.scp.RowModel` whose block is the knot).
The SCP loop (``scp.py``) turns those into the convex model; it knows nothing of arms, only of
rows. Robot specifics live here and in ``arm.py``.
"""

from __future__ import annotations

import itertools
from functools import lru_cache, reduce

import numpy as np

from nao_reach_env.robot_spec import LOWER_RAD, UPPER_RAD

from .fastkin import HESS_INDEX, JAC_INDEX, arm_point_positions, arm_point_table, bend_weights
from .problem import PlanningProblem
from .scp import RowModel

__all__ = ["PointBoundRows", "ObstacleRows", "ObstacleBatch", "ArmTerms", "RowModel", "build_terms", "FACES"]

# Obstacle faces by name: "-x" is the face at the box's lower x (pass with K_x <= lower), and so on.
FACES = ("-x", "-y", "-z", "+x", "+y", "+z")
# Face f bounds coordinate _FACE_COORD[f] of the point: K_c <= lower_c (sign +1) for the lower
# faces 0..2, K_c >= upper_c (sign -1) for the upper ones 3..5.
_FACE_COORD = np.array([0, 1, 2, 0, 1, 2])
_FACE_SIGN = np.array([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
# The value of a row over a step that repeats another (``ObstacleBatch.trajectory_rows``).
_INERT_M = -1.0


class PointBoundRows:
    """One-sided bounds sign * (K_coord(theta_t) - bound) <= 0 on one arm point, a fixed set of rows.

    sign = +1 is an upper bound K <= bound, sign = -1 a lower bound K >= bound.
    """

    def __init__(
        self, point: str, knots, coords, signs, bounds, label: str, weight: float = 1.0, soft: bool = False
    ) -> None:
        self.point = point
        self.weight = float(weight)
        self.soft = bool(soft)
        self.knots = np.asarray(knots, dtype=int)
        self.coords = np.asarray(coords, dtype=int)
        self.signs = np.asarray(signs, dtype=float)
        self.bounds = np.asarray(bounds, dtype=float)
        self.label = label
        self.n_rows = len(self.knots)

    def values(self, pos: np.ndarray) -> np.ndarray:
        """True g (R,) from the point's positions (T, 3)."""
        return self.signs * (pos[self.knots, self.coords] - self.bounds)

    def select(self, pos: np.ndarray, jac, theta: np.ndarray):
        """The coordinate, sign and bound (each (R,)) each row bounds at this iterate; no tangent rows."""
        return self.coords, self.signs, self.bounds, None


@lru_cache(maxsize=None)
def _knot_of_each_row(n_knots: int, paired: bool) -> np.ndarray:
    """The knot of each of an ``ObstacleRows``' rows: 0..T-1, then for rows over the steps between
    knots (``paired``) 0 (the first step's start) and 0..T-2 (the other steps' starts); read-only."""
    knots = np.concatenate([np.arange(n_knots), [0], np.arange(n_knots - 1)]) if paired else np.arange(n_knots)
    knots.setflags(write=False)
    return knots


class ObstacleRows:
    """Keep an arm point outside an axis-aligned box inflated by ``margin_m``: at each knot, and,
    with a start (below), on the steps between them.

    The true constraint is a disjunction (outside through at least one face); its value is the
    depth of penetration through the shallowest face, g = -max_f sep_f (rounded: below). The model picks, at the
    current iterate and knot, the face with the largest separation (the one that separates the
    point from the box, or the nearest exit when inside) and bounds that coordinate; a bound on
    one face implies the disjunction, so the model is conservative.

    ``shifts_m`` (T, 3) moves the box: at the t-th knot of theta_1..theta_T the point keeps clear
    of it displaced by ``shifts_m[t]`` (a moving box where it is predicted to be at that knot).

    ``rounded``: the point keeps the margin as a Euclidean distance from the box (the box inflated
    with rounded edges and corners, as a sphere round the point would see it), not along one axis.
    Off a face the row is that face's, as without rounding; off an edge or a corner it is the
    distance linearised at the iterate (``corner_rows``), which lets the point pass closer to
    the edge, as near as the margin.

    For a point inside, the exit is the face nearest in joint space: the depth divided by the norm
    of the face's separation gradient, with the components of joints at a limit that the exit
    would push further dropped. A face that the arm cannot move towards is then not chosen.

    ``start_rad`` and ``start_m`` (the problem's fixed start and the point's position there)
    make the rows keep the point clear between the knots as well, on the straight joint-space
    steps from knot to knot: each step's two ends clear one plane of the inflated box by the
    most the point can stray from a straight segment over that step, sum_j w_j d_j^2 for a step
    d with ``bend_m_per_rad2`` w (``fastkin.bend_weights``), so the whole step clears the box (the
    first step, from the start, no deeper than the start by more than its allowance). Then
    the term has 2T rows: the rows of the steps ending at knots 0..T-1, then those of the steps
    starting at the start and at knots 0..T-2 (``ObstacleBatch.trajectory_rows``, which
    ``ArmTerms`` uses for them). Without it, one row per knot. ``values``, ``select`` and the
    other per-point methods are the knots' own rows (T of them) either way.
    """

    def __init__(
        self,
        point: str,
        lower_m: np.ndarray,
        upper_m: np.ndarray,
        margin_m: float,
        n_knots: int,
        label: str,
        weight: float = 1.0,
        hint: str | None = None,
        shifts_m: np.ndarray | None = None,
        rounded: bool = False,
        start_rad: np.ndarray | None = None,
        start_m: np.ndarray | None = None,
        bend_m_per_rad2: np.ndarray | None = None,
    ) -> None:
        self.point = point
        self.weight = float(weight)
        self.soft = False
        self.rounded = bool(rounded)
        self.margin_m = float(margin_m)
        shift = np.zeros((1, 3)) if shifts_m is None else np.asarray(shifts_m, dtype=float)
        self.shift = shift
        # (1, 3) for a box that stays, (T, 3) for one that moves: one row of bounds per knot.
        self.box_lower = np.asarray(lower_m, dtype=float) + shift
        self.box_upper = np.asarray(upper_m, dtype=float) + shift
        self.lower = self.box_lower - margin_m
        self.upper = self.box_upper + margin_m
        self.n_knots = int(n_knots)
        # With the point's start position, the rows keep the motion between knots clear too
        # (ObstacleBatch.trajectory_rows): two rows per knot, one per segment the knot ends.
        self.start_m = None if start_m is None else np.asarray(start_m, dtype=float).reshape(3)
        self.start_rad = None if start_rad is None else np.asarray(start_rad, dtype=float).reshape(4)
        self.bend_m_per_rad2 = np.zeros(4) if bend_m_per_rad2 is None else np.asarray(bend_m_per_rad2, float).reshape(4)
        if (self.start_m is None) != (self.start_rad is None):
            raise ValueError("ObstacleRows needs both start_rad and start_m, or neither")
        self.knots = _knot_of_each_row(self.n_knots, self.start_m is not None)
        self.n_rows = int(self.knots.size)
        self.label = label
        self._face_bound = np.concatenate([self.lower, self.upper], axis=-1)  # (1 or T, 6)
        self.hint = None
        if hint is not None:
            if hint not in FACES:
                raise ValueError(f"face hint {hint!r} is not one of {FACES}")
            self.hint = FACES.index(hint)
            if not np.isfinite(self._face_bound[0, self.hint]):
                raise ValueError(f"face hint {hint!r} names a face at infinity of {label}")

        self._batch = None

    @property
    def _one(self) -> "ObstacleBatch":
        """This term as a batch of one (made when first needed: ArmTerms batches its terms itself)."""
        if self._batch is None:
            self._batch = ObstacleBatch([self])
        return self._batch

    # Each of these is ObstacleBatch's, for this one row's point and box.
    def separations(self, pos: np.ndarray) -> np.ndarray:
        """Signed distance (T, 6) of the point outside each face; infinite faces give -inf."""
        return self._one.separations(pos[None])[0]

    def values(self, pos: np.ndarray) -> np.ndarray:
        """True g (T,): the margin less the point's distance outside the box (rounded: Euclidean,
        else along its most separating axis), or plus its depth inside."""
        return self._one.values(pos[None])[0]

    def corner_rows(self, pos: np.ndarray, face: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rounded rows only: where the point lies off an edge or a corner of the box (outside it
        along two or three axes) and no hint forces a face, the knots (k,), and the linearised
        distance there: keep n . K >= n . c + margin, with c the nearest point of the box and n
        the unit vector from it to the point (k, 3) and that bound (k,). The distance to a box
        is convex, so this tangent row is conservative, like a face's."""
        _, knots, n, bound = self._one.corner_rows(pos[None], face[None])
        return knots, n, bound

    def choose_faces(self, pos: np.ndarray, jac: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The face (T,) bounded at each knot: the separating one outside, the nearest exit inside."""
        return self._one.choose_faces(pos[None], jac[None], theta)[0]

    def select(self, pos: np.ndarray, jac: np.ndarray, theta: np.ndarray):
        """The coordinate, sign and bound (each (T,)) of the face each knot's row bounds, and, for
        rounded rows, the knots whose row is a tangent instead (``corner_rows``; else None)."""
        c, sg, b, tangents = self._one.select(pos[None], jac[None], theta)
        return c[0], sg[0], b[0], None if tangents is None else tangents[1:]


class ObstacleBatch:
    """Many :class:`ObstacleRows` (each a point and a box, over the same knots) as one: their
    arrays stacked along a leading axis, so that each operation is a few array operations for all
    of them (the convexification's hot path). Arrays of points are (A, T, ...) for A rows' points
    at T knots (or T configurations, for boxes that stay)."""

    def __init__(self, rows: list[ObstacleRows]) -> None:
        if not rows or len({(r.n_knots, r.start_m is None) for r in rows}) != 1:
            raise ValueError("an ObstacleBatch needs one or more ObstacleRows over the same knots, "
                             "all with a start position or none")
        self.rows = rows
        self.n_knots = rows[0].n_knots
        self.n_rows = rows[0].n_rows
        self.paired = rows[0].start_m is not None
        k = max(r._face_bound.shape[0] for r in rows)  # 1 if every box stays, else T

        def stack(name: str) -> np.ndarray:
            arrays = [getattr(r, name) for r in rows]
            if any(a.shape[0] != k for a in arrays):  # boxes that stay beside boxes that move
                arrays = [np.broadcast_to(a, (k,) + a.shape[1:]) for a in arrays]
            return np.stack(arrays)

        self.margin = np.array([r.margin_m for r in rows])[:, None]  # (A, 1)
        self.box_lower, self.box_upper = stack("box_lower"), stack("box_upper")
        # (A, k, 3): the inflated boxes, as each row's (ObstacleRows: box -/+ its margin)
        self.lower, self.upper = self.box_lower - self.margin[:, :, None], self.box_upper + self.margin[:, :, None]
        self.face_bound = np.concatenate([self.lower, self.upper], axis=-1)  # (A, k, 6)
        # The inflated boxes with their faces at infinity moved to the far side: every
        # separation from such a face is -inf.
        finite = np.isfinite(self.face_bound)
        self._lower_open = np.where(finite[..., :3], self.lower, -np.inf)
        self._upper_open = np.where(finite[..., 3:], self.upper, np.inf)
        self.rounded = np.array([r.rounded for r in rows])
        self.hint = np.array([-1 if r.hint is None else r.hint for r in rows])  # (A,), -1: no hint
        self._hinted = self.hint >= 0
        self.shift = stack("shift")  # (A, k, 3): each box's displacement at each knot
        if self.paired:
            self.bend_m_per_rad2 = np.stack([r.bend_m_per_rad2 for r in rows])  # (A, 4)
            self.start_rad = rows[0].start_rad
            if not (np.stack([r.start_rad for r in rows]) == self.start_rad).all():
                raise ValueError("an ObstacleBatch's rows with a start need the same start_rad")
            # The boxes in their own frame (no displacement: where they are at the start).
            shift0 = self.shift[:, 0]  # (A, 3)
            self._face_bound0 = self.face_bound[:, 0] - np.concatenate([shift0, shift0], axis=-1)  # (A, 6)
            self._box0 = (self.box_lower[:, 0] - shift0, self.box_upper[:, 0] - shift0)
            self.start = np.stack([r.start_m for r in rows])  # (A, 3)
            lower0, upper0 = self._face_bound0[:, :3], self._face_bound0[:, 3:]
            self._lower0_open = np.where(np.isfinite(lower0), lower0, -np.inf)[:, None]  # (A, 1, 3)
            self._upper0_open = np.where(np.isfinite(upper0), upper0, np.inf)[:, None]
            q = self.start[:, None]
            self._start_sep = np.concatenate([self._lower0_open - q, q - self._upper0_open], axis=-1)  # (A, 1, 6)
            self._start_planes = self._start_plane()
            T = self.n_knots
            self._row_knots = _knot_of_each_row(T, True)
            self._row_before = np.concatenate([[0], np.arange(T - 1)])
            self._row_points = self._row_knots + 1  # into the start and the knots' points
            self._index_a = np.arange(len(rows))[:, None]
            self._index_k = np.arange(T + 1)[None]
            self._start_tangent = bool((self._start_planes[0] < 0).any())

    def separations(self, pos: np.ndarray) -> np.ndarray:
        """Signed distance (A, T, 6) of each row's point outside each face of its inflated box;
        infinite faces give -inf."""
        return np.concatenate([self._lower_open - pos, pos - self._upper_open], axis=-1)

    def values(self, pos: np.ndarray, sep: np.ndarray | None = None) -> np.ndarray:
        """True g (A, T) of every row (``ObstacleRows.values``); ``sep``: their separations, if known."""
        if sep is None:  # the largest separation without stacking all six (the searches' hot path)
            sep = np.maximum(self._lower_open - pos, pos - self._upper_open)
        # By coordinate, not a reduction over the last axis (numpy's are slow over so few): the
        # roadmap's queries take these of every sample.
        square = -reduce(np.maximum, [sep[..., i] for i in range(sep.shape[-1])])
        if not self.rounded.any():
            return square
        outside = pos - np.clip(pos, self.box_lower, self.box_upper)
        x, y, z = outside[..., 0], outside[..., 1], outside[..., 2]
        dist = np.sqrt(x * x + y * y + z * z)
        # Inside: the depth to the nearest face (that of the inflated box's, less the margin).
        return np.where(self.rounded[:, None] & (dist > 0), self.margin - dist, square)

    def corner_rows(self, pos: np.ndarray, face: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rounded rows' tangents (``ObstacleRows.corner_rows``): the rows a (k,) and knots t
        (k,) off an edge or a corner where no hint forces a face, their unit normals n (k, 3) and
        bounds (k,)."""
        nearest = np.clip(pos, self.box_lower, self.box_upper)
        outside = pos - nearest
        off = ((np.abs(outside) > 0).sum(axis=-1) >= 2) & self.rounded[:, None]
        off &= ~(self._hinted[:, None] & (face == self.hint[:, None]))
        a, t = np.nonzero(off)
        if len(a) == 0:
            return a, t, np.zeros((0, 3)), np.zeros(0)
        d = outside[a, t]
        n = d / np.sqrt((d * d).sum(axis=-1, keepdims=True))
        return a, t, n, (n * nearest[a, t]).sum(axis=-1) + self.margin[a, 0]

    def choose_faces(self, pos: np.ndarray, jac: np.ndarray, theta: np.ndarray,
                     sep: np.ndarray | None = None) -> np.ndarray:
        """The face (A, T) each row bounds at each knot: the separating one outside, the nearest
        exit inside (jac (A, T, 3, 4), theta (T, 4)); a hint's face wherever it separates the
        point or the point is inside."""
        sep = self.separations(pos) if sep is None else sep  # (A, T, 6)
        face = sep.argmax(axis=-1)
        inside = np.take_along_axis(sep, face[..., None], axis=-1)[..., 0] <= 0
        if inside.any():
            # d sep_f / d theta = -sign_f * dK_c / d theta.
            grad = -_FACE_SIGN[:, None] * jac[:, :, _FACE_COORD, :]  # (A, T, 6, 4)
            at_up = (theta >= UPPER_RAD - 1e-9)[None, :, None, :]
            at_lo = (theta <= LOWER_RAD + 1e-9)[None, :, None, :]
            blocked = (at_up & (grad > 0)) | (at_lo & (grad < 0))
            norm = np.sqrt(np.where(blocked, 0.0, grad * grad).sum(-1))  # (A, T, 6)
            with np.errstate(divide="ignore", invalid="ignore"):
                cost = np.where(np.isfinite(sep) & (norm > 1e-9), -sep / norm, np.inf)
            best = cost.argmin(axis=-1)
            ok = np.isfinite(np.take_along_axis(cost, best[..., None], axis=-1)[..., 0])
            face = np.where(inside & ok, best, face)
        if self._hinted.any():
            h = np.maximum(self.hint, 0)[:, None]  # (A, 1)
            at_hint = np.take_along_axis(sep, np.broadcast_to(h[..., None], sep.shape[:2] + (1,)), axis=-1)[..., 0]
            use = self._hinted[:, None] & (inside | (at_hint > 0))
            face = np.where(use, h, face)
        return face

    def select(self, pos: np.ndarray, jac: np.ndarray, theta: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple | None]:
        """The coordinate, sign and bound (each (A, T)) of the face each row bounds at each knot,
        and the rounded rows' tangents (``corner_rows``), or None if no row is rounded."""
        sep = self.separations(pos)
        face = self.choose_faces(pos, jac, theta, sep)
        tangents = self.corner_rows(pos, face) if self.rounded.any() else None
        bound = np.take_along_axis(np.broadcast_to(self.face_bound, face.shape + (6,)), face[..., None], axis=-1)[..., 0]
        return _FACE_COORD[face], _FACE_SIGN[face], bound, tangents

    # Rows over the steps between knots (paired batches: rows with a start position).
    #
    # A plane is kept by a point K at a knot where the box is displaced by s if it clears it:
    # sep = nu . (K - s) - beta >= 0 (outside the inflated box). A face f is the plane
    # nu = -sign_f e_c, beta = -sign_f bound_f (its separation, ``separations``); a rounded row's
    # tangent at an edge or a corner is nu = n, beta = n . c + margin, c the nearest point of the
    # box (``corner_rows``). Planes are kept by face index, tangents by their nu and beta.

    def _start_plane(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each row's plane at the start (A,): the face it clears most (its shallowest exit if
        inside), or, rounded and off an edge or a corner, the tangent there (face -1); with the
        tangents' nu (A, 3) and beta (A,) (zero for faces)."""
        q = self.start
        face = self._start_sep[:, 0].argmax(axis=-1)
        nu, beta = np.zeros((len(q), 3)), np.zeros(len(q))
        nearest = np.clip(q, *self._box0)
        outside = q - nearest
        off = ((np.abs(outside) > 0).sum(axis=-1) >= 2) & self.rounded
        if off.any():
            n = outside[off] / np.linalg.norm(outside[off], axis=-1, keepdims=True)
            face[off], nu[off], beta[off] = -1, n, (n * nearest[off]).sum(axis=-1) + self.margin[off, 0]
        return face, nu, beta

    def trajectory_rows(self, pos: np.ndarray, sep: np.ndarray, face: np.ndarray, tangents: tuple | None,
                        theta: np.ndarray, model: bool = False):
        """The rows of the steps between knots, from the points at the knots (A, T, 3), their
        separations from the faces (``separations``), the planes chosen there (``face``
        (A, T), and the rounded rows' ``tangents`` from ``corner_rows``) and the knots (T, 4).

        Step t runs from knot t - 1 to knot t, a joint-space step d. Its plane is the one of its
        two ends' planes that both ends clear most, and both ends keep sum_j w_j d_j^2 beyond it,
        as far as the point can stray from the straight segment between them (rows 0..T-1
        bound the steps' ends, rows T+1..2T-1 the starts of steps 1..T-1). Step 0 runs from the
        start, which is no variable and may lie within the margin, or nearer the plane than the
        allowance: knot 0 keeps beyond its own plane (row 0), and beyond the start's plane (its
        shallowest exit) by that allowance less the start's depth, if it is inside (row T), so
        that the first step goes no deeper than the start by more than its allowance. A start
        row on the plane of the end row at its knot (the same face, or the same knot's plane) is
        folded into it: the end row keeps the larger offset, and the start row is inert (g = -1
        m, no gradient), so that no row counts twice and the solvers screen it out. The
        allowance's curvature is left out of the rows' Hessians (the first-order models use none).

        Returns the rows' values (A, 2T); with ``model``, also what ``select`` gives: each row's
        coordinate, sign and bound (A, 2T) as a face row, the tangent rows (flat row indices,
        unit normals, bounds: g = bound - n . K), the inert rows' flat indices, and the
        allowance's gradient with respect to each row's own knot (A, 2T, 4), which the row's
        gradient adds (its dependence on the step's other end, like the plane's, is left out).
        """
        T, A = self.n_knots, len(face)
        steps = np.empty(theta.shape)  # (T, 4): each step's joint motion, the first from the start
        steps[0] = theta[0] - self.start_rad
        steps[1:] = theta[1:] - theta[:-1]
        allowance = self.bend_m_per_rad2 @ (steps * steps).T  # (A, T): sum_j w_j d_j^2 of each step
        moving = self.shift.shape[1] > 1
        S = np.concatenate([self._start_sep, sep], axis=1)  # (A, T + 1, 6): the start, then the knots
        F = np.empty((A, T + 1), dtype=np.intp)
        F[:, 0], F[:, 1:] = self._start_planes[0], face
        ia, ik = self._index_a, self._index_k  # (A, 1), (1, T + 1)
        has_tangents = tangents is not None and len(tangents[0])
        any_tangent = has_tangents or self._start_tangent
        if any_tangent:  # the tangent planes' nu and beta, and the points in the boxes' frames
            shift = np.broadcast_to(self.shift, pos.shape) if moving else None
            Q = np.empty((A, T + 1, 3))
            Q[:, 0] = self.start
            Q[:, 1:] = pos - shift if moving else pos
            nu = np.zeros((A, T + 1, 3))
            beta = np.zeros((A, T + 1))
            nu[:, 0], beta[:, 0] = self._start_planes[1], self._start_planes[2]
            if has_tangents:
                a, t, n, bound = tangents
                F[a, t + 1], nu[a, t + 1] = -1, n
                beta[a, t + 1] = bound - ((n * shift[a, t]).sum(axis=-1) if moving else 0.0)
            tangent = F < 0
            Fi = np.where(tangent, 0, F)
        else:
            Fi = F

        def patch(out: np.ndarray, planes: np.ndarray, points: np.ndarray) -> np.ndarray:
            """``out`` (A, K), the planes of knots ``planes`` at the points of ``points`` (A, K),
            with the tangent planes' separations in place of their placeholder face's."""
            hit = tangent[ia, planes]
            if hit.any():
                a, k = np.nonzero(hit)
                kp, kq = planes[a, k], points[a, k]
                out[a, k] = (nu[a, kp] * Q[a, kq]).sum(axis=-1) - beta[a, kp]
            return out

        own = S[ia, ik, Fi]  # (A, T + 1): each plane at its own point
        ahead = S[ia, ik[:, 2:], Fi[:, 1:T]]  # knots 0..T-2's planes at the next knots' points
        behind = S[ia, ik[:, 1:T], Fi[:, 2:]]  # knots 1..T-1's at the previous ones'
        if any_tangent:
            every = np.broadcast_to(ik, (A, T + 1))
            own = patch(own, every, every)
            ahead = patch(ahead, every[:, 1:T], every[:, 2:])
            behind = patch(behind, every[:, 2:], every[:, 1:T])
        earlier = np.minimum(own[:, 1:-1], ahead) > np.minimum(own[:, 2:], behind)  # (A, T - 1)
        # Each row's plane, an index into the T + 1: step 0 ends on knot 0's own plane and
        # starts on the start's; steps 1..T-1 on the better of their ends' planes.
        plane = np.empty((A, 2 * T), dtype=np.intp)
        plane[:, 0], plane[:, T] = 1, 0
        plane[:, 1:T] = plane[:, T + 1:] = ik[:, 2:] - earlier
        face_r = Fi[ia, plane]
        sep_r = S[ia, self._row_points, face_r]
        if any_tangent:
            sep_r = patch(sep_r, plane, np.broadcast_to(self._row_points, (A, 2 * T)))
        offset = np.empty((A, 2 * T))
        offset[:, :T], offset[:, T + 1:] = allowance, allowance[:, 1:]
        offset[:, T] = allowance[:, 0] + np.minimum(own[:, 0], 0.0)  # as deep as the start, if it is inside
        if model:
            # d allowance / d knot: 2 w d, for the step's end; minus that for its start.
            slope = 2.0 * self.bend_m_per_rad2[:, None, :] * steps[None]  # (A, T, 4)
            extra = np.concatenate([slope, slope[:, :1], -slope[:, 1:]], axis=1)  # (A, 2T, 4)
        before = self._row_before  # the end row at each start row's knot
        inert = face_r[:, before] == face_r[:, T:]
        if any_tangent:
            tan_r = tangent[ia, plane]
            inert &= ~(tan_r[:, before] | tan_r[:, T:]) | (plane[:, before] == plane[:, T:])
        # A start row on the plane of the end row at its knot: the end row keeps the larger of
        # their offsets (and its slope), and the start row is inert. Rows T and T + 1 both meet
        # row 0 at knot 0: one after the other.
        for starts, ends in ((slice(T, T + 1), slice(0, 1)), (slice(T + 1, 2 * T), slice(0, T - 1))):
            larger = inert[:, starts.start - T:starts.stop - T] & (offset[:, starts] > offset[:, ends])
            offset[:, ends] = np.where(larger, offset[:, starts], offset[:, ends])
            if model:
                extra[:, ends] = np.where(larger[..., None], extra[:, starts], extra[:, ends])
        value = offset - sep_r
        value[:, T:][inert] = _INERT_M
        if not model:
            return value
        at = self._row_knots
        sign = _FACE_SIGN[face_r]
        bounds = self.face_bound
        bound = bounds[ia, (at if bounds.shape[1] > 1 else 0), face_r] - sign * offset
        inert_rows = np.nonzero(inert)
        flat_inert = inert_rows[0] * (2 * T) + inert_rows[1] + T
        if any_tangent:
            tan_r[:, T:][inert] = False
            flat_tan = np.flatnonzero(tan_r)
            a, r = np.unravel_index(flat_tan, tan_r.shape)
            n = nu[a, plane[a, r]]
            tan_bound = beta[a, plane[a, r]] + offset[a, r]
            if moving:
                tan_bound = tan_bound + (n * shift[a, at[r]]).sum(axis=-1)
        else:
            flat_tan, n, tan_bound = np.zeros(0, dtype=np.intp), np.zeros((0, 3)), np.zeros(0)
        extra[:, T:][inert] = 0.0
        return value, (_FACE_COORD[face_r], sign, bound, (flat_tan, n, tan_bound), flat_inert, extra)

    def trajectory_values(self, pos: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """True g (A, 2T) of the rows over the steps (``trajectory_rows``), with each knot's plane
        the one its point clears most (as ``values``: no hint, no Jacobian)."""
        sep = self.separations(pos)
        face = sep.argmax(axis=-1)
        tangents = self.corner_rows(pos, face) if self.rounded.any() else None
        return self.trajectory_rows(pos, sep, face, tangents, theta)

    def trajectory_select(self, pos: np.ndarray, jac: np.ndarray, theta: np.ndarray) -> tuple:
        """The rows over the steps as ``select`` gives the knots' rows: coordinate, sign and bound
        (A, 2T) of the face rows, the tangent rows (flat row indices, normals, bounds), the
        inert rows' flat indices and the allowance's gradients (``trajectory_rows``); each knot's
        plane chosen as ``select`` chooses it."""
        sep = self.separations(pos)
        face = self.choose_faces(pos, jac, theta, sep)
        tangents = self.corner_rows(pos, face) if self.rounded.any() else None
        return self.trajectory_rows(pos, sep, face, tangents, theta, model=True)[1]


class ArmTerms:
    """The kinematic rows of a problem; evaluates each needed arm point once per iterate."""

    def __init__(self, terms: list) -> None:
        self.terms = terms
        self.points = tuple(sorted({t.point for t in terms}))
        self._index = {p: i for i, p in enumerate(self.points)}
        self.knots = np.concatenate([t.knots for t in terms]) if terms else np.zeros(0, dtype=int)
        self.n_rows = int(self.knots.size)
        counts = [t.n_rows for t in terms]
        self._row_point = np.repeat(np.array([self._index[t.point] for t in terms], dtype=int), counts)
        # Rows that count in a plan's feasibility (soft rows count in the merit only).
        self.row_hard = np.repeat(np.array([not t.soft for t in terms], dtype=bool), counts)
        # Relative slack weight of every row.
        self.row_weights = np.repeat(np.array([t.weight for t in terms], dtype=float), counts)
        # The terms in order, each run of obstacle rows over the same knots as one ObstacleBatch:
        # (first row, the term or batch, the index of its point or (A,) of its rows' points).
        self._parts: list[tuple[int, object, object]] = []
        first = 0
        def run_key(t) -> object:
            return (t.n_rows, t.start_m is None) if isinstance(t, ObstacleRows) else id(t)

        for _, run in itertools.groupby(terms, key=run_key):
            run = list(run)
            if isinstance(run[0], ObstacleRows):
                self._parts.append((first, ObstacleBatch(run), np.array([self._index[r.point] for r in run])))
            else:
                self._parts.append((first, run[0], self._index[run[0].point]))
            first += sum(t.n_rows for t in run)
        self._batches = [(b, i) for _, b, i in self._parts if isinstance(b, ObstacleBatch)]

    def values(self, theta: np.ndarray) -> np.ndarray:
        """True g (R,) at a trajectory theta (T, 4)."""
        if not self.terms:
            return np.zeros(0)
        pos = arm_point_positions(theta, self.points)
        return np.concatenate([(t.trajectory_values(pos[i], theta) if isinstance(t, ObstacleBatch) and t.paired
                                else t.values(pos[i])).ravel()
                               for _, t, i in self._parts])

    def model(self, theta: np.ndarray) -> RowModel:
        """Value, gradient and Hessian of every row at theta (T, 4); each row's block is its knot."""
        if not self.terms:
            return RowModel(np.zeros(0), np.zeros((0, 4)), np.zeros((0, 4, 4)), self.knots)
        table = arm_point_table(theta, self.points)  # (P, 3, 15, T)
        pos = table[:, :, 0, :].transpose(0, 2, 1)  # (P, T, 3)
        jac = None
        if self._batches:
            jac = table[:, :, JAC_INDEX, :].transpose(0, 3, 1, 2)  # (P, T, 3, 4)
        coords, signs, bounds, corners, inert, allowances = [], [], [], [], [], []
        for first, t, i in self._parts:
            if isinstance(t, ObstacleBatch) and t.paired:
                c, s, b, (flat, n, bound), flat_inert, extra = t.trajectory_select(pos[i], jac[i], theta)
                if len(flat):  # the tangent rows: their indices in the batch's rows, normals, bounds
                    corners.append((first + flat, n, bound))
                inert.append(first + flat_inert)
                allowances.append((first, extra.reshape(-1, 4)))
            else:
                c, s, b, tangents = t.select(pos[i], None if jac is None else jac[i], theta)
                if tangents is not None and len(tangents[0]):  # (rows a, knots t, normals, bounds)
                    corners.append((first + tangents[0] * t.n_knots + tangents[1], tangents[2], tangents[3]))
            coords.append(np.ravel(c))
            signs.append(np.ravel(s))
            bounds.append(np.ravel(b))
        c, s, b = np.concatenate(coords), np.concatenate(signs), np.concatenate(bounds)
        rows = table[self._row_point, c, :, self.knots]  # (R, 15)
        value, grad, hess = s * (rows[:, 0] - b), s[:, None] * rows[:, JAC_INDEX], s[:, None, None] * rows[:, HESS_INDEX]
        if inert:  # rows that repeat others: a constant -1 m
            r = np.concatenate(inert)
            value[r], grad[r], hess[r] = _INERT_M, 0.0, 0.0
        for r, n, bound in corners:  # g = bound - n . K, from all three coordinates of the point
            point = table[self._row_point[r], :, :, self.knots[r]]  # (k, 3, 15)
            value[r] = bound - np.einsum("kc,kc->k", n, point[:, :, 0])
            grad[r] = -np.einsum("kc,kcj->kj", n, point[:, :, JAC_INDEX])
            hess[r] = -np.einsum("kc,kcij->kij", n, point[:, :, HESS_INDEX])
        for first, extra in allowances:  # the rows over steps: their allowances' slopes
            grad[first:first + len(extra)] += extra
        return RowModel(value, grad, hess, self.knots)

    def _between_knots(self, theta_init: np.ndarray, theta: np.ndarray, samples: int):
        """Each batch's penetrations (A, T) at each of ``samples`` interior fractions of the
        straight steps (from theta_init to knot 0, then from knot to knot), the first step's
        counted beyond the start's own (the start is not the plan's to choose). A moving box
        moves on a straight line between where it is at the knots (and now, at the start)."""
        full = np.vstack([theta_init, theta])
        fractions = np.arange(1, samples + 1) / (samples + 1)
        a = fractions[:, None, None]
        mid = ((1 - a) * full[:-1] + a * full[1:]).reshape(-1, 4)  # (samples * T, 4), sample-major
        pos = arm_point_positions(mid, self.points).reshape(len(self.points), samples, -1, 3)
        start = arm_point_positions(np.asarray(theta_init, dtype=float)[None], self.points)  # (P, 1, 3)
        for batch, i in self._batches:
            # Each step's box is where it is at the step's end (``values``): a point at fraction f
            # of the step is moved by the box's motion over the rest of the step, (1 - f) * that
            # step's displacement, to stand where it stands from the box in between.
            step = np.diff(batch.shift, axis=1, prepend=0.0) if batch.shift.shape[1] > 1 else None
            here = np.broadcast_to(start[i], (len(i), len(theta), 3))
            here = here if step is None else here + batch.shift[:, :1]
            at_start = np.maximum(batch.values(here)[:, 0], 0.0)
            for k, f in enumerate(fractions):
                v = batch.values(pos[i, k] if step is None else pos[i, k] + (1 - f) * step)
                v[:, 0] -= at_start
                yield v

    def obstacle_violation_between_knots(
        self, theta_init: np.ndarray, theta: np.ndarray, samples: int = 3
    ) -> float:
        """Sum of obstacle penetrations at configurations interpolated between consecutive knots.

        A large step can carry a point through an obstacle between two knots where the rows hold
        at the knots only (``PlanningProblem.clear_between_knots=False``). This measures that at
        ``samples`` evenly spaced interior fractions; the first step's below the start's own depth.
        """
        if not self._batches:
            return 0.0
        return float(sum(np.maximum(v, 0).sum() for v in self._between_knots(theta_init, theta, samples)))

    def deepest_between_knots(self, theta_init: np.ndarray, theta: np.ndarray,
                              samples: int = 15) -> np.ndarray:
        """The deepest penetration (T,) of any point into any inflated box on each straight step
        (from theta_init to knot 0, then from knot to knot), at ``samples`` evenly spaced interior
        fractions, the first step's below the start's own depth; 0 where a step keeps clear."""
        deepest = np.zeros(len(theta))
        for v in self._between_knots(theta_init, theta, samples) if self._batches else ():
            deepest = np.maximum(deepest, v.max(axis=0))
        return deepest

    def violation_by_term(self, theta: np.ndarray) -> dict[str, float]:
        """True violation summed per term label (metres)."""
        out: dict[str, float] = {}
        if not self.terms:
            return out
        g = np.maximum(self.values(theta), 0)
        # Each term's rows summed in order, as one pass over the rows would (np.bincount adds them
        # one by one), then the terms of one label.
        term_of_row = np.repeat(np.arange(len(self.terms)), [t.n_rows for t in self.terms])
        for t, v in zip(self.terms, np.bincount(term_of_row, weights=g, minlength=len(self.terms))):
            out[t.label] = out.get(t.label, 0.0) + float(v)
        return out

    def labels(self) -> list[str]:
        return [t.label for t in self.terms for _ in range(t.n_rows)]


def build_terms(problem: PlanningProblem, face_hints: tuple | None = None) -> ArmTerms:
    """The rows of a problem: corridor bounds, the terminal hand target, obstacle clearances.

    ``face_hints`` (one entry per obstacle, None or a name in FACES) makes the clearance rows of
    an obstacle pass by that face wherever it separates the point or the point is inside.
    """
    if face_hints is not None and len(face_hints) != len(problem.obstacles):
        raise ValueError(
            f"face_hints has {len(face_hints)} entries; expected one per obstacle ({len(problem.obstacles)})"
        )
    T = problem.n_knots
    terms: list = []
    for i, box in enumerate(problem.corridors):
        for sign, arr in ((1.0, box.upper_m), (-1.0, box.lower_m)):
            t, c = np.nonzero(np.isfinite(arr))
            if t.size:
                side = "upper" if sign > 0 else "lower"
                terms.append(
                    PointBoundRows(
                        box.point,
                        t,
                        c,
                        np.full(t.size, sign),
                        arr[t, c],
                        f"corridor[{i}].{box.point}.{side}",
                        box.weight,
                        box.soft,
                    )
                )
    if problem.target_m is not None:
        tol = problem.target_tolerance_m
        tgt = problem.target_m
        terms.append(
            PointBoundRows(
                "hand",
                [T - 1] * 6,
                [0, 1, 2, 0, 1, 2],
                [1, 1, 1, -1, -1, -1],
                np.concatenate([tgt + tol, tgt - tol]),
                "target.hand",
                problem.target_weight,
            )
        )
    starts = {}
    if problem.clear_between_knots and problem.obstacles and problem.clearances:
        points = tuple(sorted({c.point for c in problem.clearances}))
        starts = dict(zip(points, arm_point_positions(problem.theta_init_rad[None], points)[:, 0]))
    for j, obs in enumerate(problem.obstacles):
        for c in problem.clearances:
            terms.append(
                ObstacleRows(
                    c.point,
                    obs.lower_m,
                    obs.upper_m,
                    c.margin_m,
                    T,
                    f"obstacle[{j}].{c.point}",
                    c.weight,
                    None if face_hints is None else face_hints[j],
                    None if problem.obstacle_shifts_m is None else problem.obstacle_shifts_m[j],
                    problem.rounded_obstacles,
                    problem.theta_init_rad if starts else None,
                    starts.get(c.point),
                    bend_weights(c.point) if starts else None,
                )
            )
    return ArmTerms(terms)
