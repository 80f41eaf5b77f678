"""Signed distances between the arm's collision capsules and axis-aligned boxes, in numpy.

The same shapes as the URDF's collision geometry (`robot_spec.LINK_CAPSULES`, the torso box),
for the scenario sampler and for planners: vectorised over configurations and boxes.
"""

from __future__ import annotations

import numpy as np

from .kinematics import joint_frames
from .robot_spec import (
    LINK_CAPSULES,
    TORSO_CENTER_M,
    TORSO_HALF_EXTENTS_M,
    WRIST_ORIGIN_M,
)

__all__ = ["CAPSULE_RADII_M", "capsule_segments", "box_signed_distance", "segment_box_distance",
           "segments_clear", "least_clearance_m", "arm_box_clearance", "arm_torso_clearance"]

# Frame carrying each capsule link and the link origin's offset in that frame.
_LINK_FRAMES = {"RBicep": (1, (0.0, 0.0, 0.0)), "RForeArm": (3, (0.0, 0.0, 0.0)), "RWrist": (3, WRIST_ORIGIN_M)}
_FRAME_IDX = np.array([_LINK_FRAMES[c.link][0] for c in LINK_CAPSULES])
_STARTS = np.array([np.add(_LINK_FRAMES[c.link][1], c.start_m) for c in LINK_CAPSULES])
_ENDS = np.array([np.add(_LINK_FRAMES[c.link][1], c.end_m) for c in LINK_CAPSULES])
CAPSULE_RADII_M: np.ndarray = np.array([c.radius_m for c in LINK_CAPSULES])


def capsule_segments(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (..., n_capsules, 3) of the arm's capsule axes in the torso frame."""
    rotation, origin = joint_frames(q)
    r = rotation[..., _FRAME_IDX, :, :]
    o = origin[..., _FRAME_IDX, :]
    start = o + (r @ _STARTS[..., None])[..., 0]
    end = o + (r @ _ENDS[..., None])[..., 0]
    return start, end


def box_signed_distance(points: np.ndarray, center: np.ndarray, half_extents: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points (..., 3) to a box: positive outside, negative inside."""
    d = np.abs(points - center) - half_extents
    # By coordinate, not as reductions over the last axis of 3 (numpy's reductions over so short an
    # axis cost several times the arithmetic); the same sums in the same order, bit for bit.
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    ox, oy, oz = np.maximum(x, 0.0), np.maximum(y, 0.0), np.maximum(z, 0.0)
    outside = np.sqrt(ox * ox + oy * oy + oz * oz)
    inside = np.minimum(np.maximum(np.maximum(x, y), z), 0.0)
    return outside + inside


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Sum over the last axis (of 3) of a * b, by coordinate (as ``box_signed_distance``)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


# The 12 (pair, sign) combinations of coordinates i < j with signs si, sj.
_PI, _PJ, _SI, _SJ = (np.array(v) for v in zip(*[(i, j, si, sj) for i, j in ((0, 1), (0, 2), (1, 2))
                                                   for si in (1.0, -1.0) for sj in (1.0, -1.0)]))


def _segment_candidates(start: np.ndarray, seg: np.ndarray, center: np.ndarray,
                        half_extents: np.ndarray) -> np.ndarray:
    """Parameters t in [0, 1] (..., 30) among which the signed distance along a segment is smallest.

    Outside the box the squared distance is piecewise quadratic in t, with breaks where a
    coordinate crosses a face plane: its minimum is a break or a piece's stationary point. Inside,
    the distance is the largest of |x_i - c_i| - h_i, piecewise linear: its minimum is where two
    of these are equal or where a coordinate crosses the centre.
    """
    rel = start - center  # (..., 3); center and half_extents broadcast against start
    rel, seg, half_extents = np.broadcast_arrays(rel, seg, half_extents)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(seg != 0.0, 1.0 / seg, np.inf)
        planes = np.concatenate([(-half_extents - rel) * inv, (half_extents - rel) * inv], axis=-1)  # (..., 6)
        mid_cross = -rel * inv  # (..., 3)
        # |x_i| - h_i = |x_j| - h_j for the three pairs and four sign combinations.
        si_seg = _SI * seg[..., _PI] - _SJ * seg[..., _PJ]
        num = half_extents[..., _PI] - half_extents[..., _PJ] - _SI * rel[..., _PI] + _SJ * rel[..., _PJ]
        equal = np.where(si_seg != 0.0, num / np.where(si_seg != 0.0, si_seg, 1.0), 0.0)  # (..., 12)
        # Plane crossings in [0, 1]: +inf to 1, -inf and NaN (a segment in a face's plane) to 0.
        crossing = np.clip(planes, 0.0, 1.0)
        crossing[np.isnan(crossing)] = 0.0
        breaks = np.sort(np.concatenate([np.zeros(rel.shape[:-1] + (1,)), np.ones(rel.shape[:-1] + (1,)), crossing],
                                        axis=-1), axis=-1)  # (..., 8)
        # Stationary point of each piece between consecutive breaks.
        mids = 0.5 * (breaks[..., 1:] + breaks[..., :-1])  # (..., 7)
        x_mid = rel[..., None, :] + mids[..., None] * seg[..., None, :]  # (..., 7, 3)
        bound = np.clip(x_mid, -half_extents[..., None, :], half_extents[..., None, :])
        active = x_mid != bound
        d = np.where(active, seg[..., None, :], 0.0)
        target = np.where(active, bound - rel[..., None, :], 0.0)
        dd = _dot3(d, d)
        t_star = np.where(dd > 0.0, _dot3(d, target) / np.where(dd > 0.0, dd, 1.0), mids)
        t_star = np.clip(t_star, breaks[..., :-1], breaks[..., 1:])
        # The centre crossings and the equalities in [0, 1]; none where not finite.
        extra = np.concatenate([mid_cross, equal], axis=-1)
        finite = np.isfinite(extra)
        extra = np.clip(extra, 0.0, 1.0)
        extra[~finite] = 0.0
    return np.concatenate([breaks, t_star, extra], axis=-1)


def segment_box_distance(start: np.ndarray, end: np.ndarray, center: np.ndarray,
                         half_extents: np.ndarray) -> np.ndarray:
    """Smallest signed distance (m) from segments (start, end: (..., 3)) to boxes, exact.

    ``center`` and ``half_extents`` (..., 3) broadcast against the segments.
    """
    center, half_extents = np.asarray(center, dtype=float), np.asarray(half_extents, dtype=float)
    seg = end - start
    t = _segment_candidates(start, seg, center, half_extents)
    points = start[..., None, :] + t[..., None] * seg[..., None, :]
    return box_signed_distance(points, center[..., None, :], half_extents[..., None, :]).min(axis=-1)


# Pieces a segment is cut into for the bounds of `segments_clear`.
_PIECES = 16
_PIECE_T = np.linspace(0.0, 1.0, _PIECES + 1)


def segments_clear(start: np.ndarray, end: np.ndarray, center: np.ndarray, half_extents: np.ndarray,
                   min_distance_m: np.ndarray | float) -> np.ndarray:
    """Whether each segment's signed distance to its box is at least ``min_distance_m``: exact decisions.

    The same answer as ``segment_box_distance(...) >= min_distance_m``, cheaper: the signed
    distance sd is 1-Lipschitz, so a segment of length l with midpoint m is at least sd(m) - l / 2
    away and at most min(sd(start), sd(m), sd(end)); a segment these leave undecided is cut into
    `_PIECES` pieces, on each of which [a, b] of length l' (sd(a) + sd(b) - l') / 2 <= distance <=
    min(sd(a), sd(b)); only segments those bounds leave undecided get the exact distance. All
    arguments broadcast (..., 3), ``min_distance_m`` (...).
    """
    start, end, center, half_extents = np.broadcast_arrays(
        np.asarray(start, dtype=float), np.asarray(end, dtype=float),
        np.asarray(center, dtype=float), np.asarray(half_extents, dtype=float))
    need = np.broadcast_to(np.asarray(min_distance_m, dtype=float), start.shape[:-1])
    seg = end - start
    length = np.sqrt(_dot3(seg, seg))
    coarse = box_signed_distance(np.stack([start, start + 0.5 * seg, end], axis=-2), center[..., None, :],
                                 half_extents[..., None, :])  # (..., 3): start, middle, end
    clear = coarse[..., 1] - 0.5 * length >= need
    open_ = ~clear & (coarse.min(axis=-1) >= need)
    if open_.any():
        s, g, c, h, n = start[open_], seg[open_], center[open_], half_extents[open_], need[open_]
        points = s[:, None, :] + _PIECE_T[:, None] * g[:, None, :]
        sd = box_signed_distance(points, c[:, None, :], h[:, None, :])  # (open, pieces + 1)
        piece = length[open_] * (1.0 / _PIECES)
        sub_clear = 0.5 * ((sd[:, 1:] + sd[:, :-1]).min(axis=-1) - piece) >= n
        undecided = ~sub_clear & (sd.min(axis=-1) >= n)
        if undecided.any():
            sub_clear[undecided] = segment_box_distance(s[undecided], s[undecided] + g[undecided], c[undecided],
                                                        h[undecided]) >= n[undecided]
        clear[open_] = sub_clear
    return clear


def least_clearance_m(start: np.ndarray, end: np.ndarray, center: np.ndarray, half_extents: np.ndarray,
                      radius_m: np.ndarray | float) -> float:
    """``(segment_box_distance(start, end, center, half_extents) - radius_m).min()``, the same value,
    cheaper: the exact distance only for the segments that can hold the least. A segment's lower
    bound (from its midpoint, then from `_PIECES` pieces, as in `segments_clear`; the signed
    distance is 1-Lipschitz) must come within a slack of the least upper bound (the distance at a
    point of any segment): 1e-9 m, times the largest coordinate where that exceeds 1 m, so that
    rounding cannot exclude the segment that holds the least. All arguments broadcast (..., 3),
    ``radius_m`` (...); inf for no segments, NaN if any distance is NaN."""
    start, end, center, half_extents = (np.asarray(a, dtype=float) for a in (start, end, center, half_extents))
    radius = np.asarray(radius_m, dtype=float)
    shape = np.broadcast_shapes(start.shape[:-1], end.shape[:-1], center.shape[:-1], half_extents.shape[:-1],
                                radius.shape)
    start, end, center, half_extents = (np.broadcast_to(a, shape + (3,)) for a in (start, end, center, half_extents))
    radius = np.broadcast_to(radius, shape)
    if start.size == 0:
        return float("inf")
    seg = end - start
    length = np.sqrt(_dot3(seg, seg))
    coarse = box_signed_distance(np.stack([start, start + 0.5 * seg, end], axis=-2), center[..., None, :],
                                 half_extents[..., None, :])  # (..., 3): start, middle, end
    best = (coarse.min(axis=-1) - radius).min()
    if np.isnan(best):
        return float("nan")
    scale = max(1.0, float(np.abs(start).max()), float(np.abs(end).max()),
                float((np.abs(center) + half_extents).max()))
    slack = 1e-9 * scale
    near = coarse[..., 1] - 0.5 * length - radius <= best + slack
    s, g, c, h, r = start[near], seg[near], center[near], half_extents[near], radius[near]
    # The segments left, cut into pieces: a tighter bound on each, and more points for the upper one.
    sd = box_signed_distance(s[:, None, :] + _PIECE_T[:, None] * g[:, None, :], c[:, None, :],
                             h[:, None, :])  # (near, pieces + 1)
    best = min(best, (sd.min(axis=-1) - r).min())
    near = 0.5 * ((sd[:, 1:] + sd[:, :-1]).min(axis=-1) - length[near] * (1.0 / _PIECES)) - r <= best + slack
    exact = segment_box_distance(s[near], s[near] + g[near], c[near], h[near])
    return float((exact - r[near]).min())


def arm_box_clearance(q: np.ndarray, centers: np.ndarray, half_extents: np.ndarray) -> np.ndarray:
    """Clearance (m) between the arm's capsules and each box: (..., n_boxes); negative = overlap."""
    start, end = capsule_segments(q)  # (..., n_capsules, 3)
    centers = np.atleast_2d(np.asarray(centers, dtype=float))[:, None, :]  # (n_boxes, 1, 3)
    half_extents = np.atleast_2d(np.asarray(half_extents, dtype=float))[:, None, :]
    dist = segment_box_distance(start[..., None, :, :], end[..., None, :, :], centers, half_extents)
    return (dist - CAPSULE_RADII_M).min(axis=-1)


def arm_torso_clearance(q: np.ndarray) -> np.ndarray:
    """Clearance (m) between the arm's capsules and the torso box: (...,); negative = overlap."""
    return arm_box_clearance(q, np.array([TORSO_CENTER_M]), np.array([TORSO_HALF_EXTENTS_M]))[..., 0]
