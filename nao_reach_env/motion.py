"""Moving boxes: back-and-forth motion of a box centre along a segment, seeded and bounded.

A box moves along a straight segment ``center +- amplitude * direction`` at constant speed,
turning at the ends (a triangle wave). With an amplitude at least the distance it can travel in
an episode it never turns: constant velocity. The whole segment swept by the box is kept clear
of the arm at the start and at the goal configuration (and of the torso), so the arm is never
hit while it waits at the start, and the goal configuration is never blocked for good.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import real_array
from .geometry import arm_box_clearance, box_signed_distance
from .observation import WORKSPACE_HIGH_M, WORKSPACE_LOW_M
from .robot_spec import TORSO_CENTER_M, TORSO_HALF_EXTENTS_M
from .box import Box

_WS_LOW, _WS_HIGH = np.asarray(WORKSPACE_LOW_M), np.asarray(WORKSPACE_HIGH_M)

__all__ = ["BoxMotion", "box_center_at", "swept_box", "sample_motions", "motion_from_options"]


@dataclass(frozen=True)
class BoxMotion:
    """Motion of one box: unit ``direction``, ``speed_m_s``, ``amplitude_m`` and start offset ``phase_m``.

    The centre at time t is ``center + s(t) * direction``, where s starts at ``phase_m`` (in
    [-amplitude, amplitude]), moves at ``speed_m_s`` towards +amplitude first, and bounces between
    -amplitude and +amplitude.
    """

    direction: tuple[float, float, float]
    speed_m_s: float
    amplitude_m: float
    phase_m: float = 0.0


def _triangle(s0: float, distance: float, amplitude: float) -> float:
    """Position on [-amplitude, amplitude] after travelling ``distance`` from s0, bouncing at the ends."""
    if amplitude <= 0.0:
        return 0.0
    period = 4.0 * amplitude
    u = (s0 + amplitude + distance) % period  # 0..period: up on [0, 2A], down on [2A, 4A]
    return (u if u <= 2.0 * amplitude else period - u) - amplitude


def box_center_at(box: Box, motion: BoxMotion, time_s: float) -> np.ndarray:
    """Centre (m) of ``box`` moving by ``motion`` at ``time_s``."""
    s = _triangle(motion.phase_m, motion.speed_m_s * time_s, motion.amplitude_m)
    return np.asarray(box.center_m) + s * np.asarray(motion.direction)


def swept_box(box: Box, motion: BoxMotion) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half extents of the axis-aligned box that holds the box over its whole motion."""
    reach = motion.amplitude_m * np.abs(np.asarray(motion.direction))
    return np.asarray(box.center_m), np.asarray(box.half_extents_m) + reach


def _in_workspace(box: Box, motion: BoxMotion) -> bool:
    """Whether the box's centre stays within the workspace over its whole motion (both ends of its segment)."""
    reach = motion.amplitude_m * np.asarray(motion.direction)
    ends = np.asarray(box.center_m) + np.array([-reach, reach])
    return bool(np.all(ends >= _WS_LOW) and np.all(ends <= _WS_HIGH))


def _clear(box: Box, motion: BoxMotion, ends_rad: np.ndarray, clearance_m: float, workspace: bool = True) -> bool:
    """Whether the swept box keeps ``clearance_m`` from the arm at ``ends_rad`` and from the torso (and stays in the workspace)."""
    if workspace and not _in_workspace(box, motion):
        return False
    c, h = swept_box(box, motion)
    torso = box_signed_distance(np.asarray(TORSO_CENTER_M), c, h + np.asarray(TORSO_HALF_EXTENTS_M))
    return bool(arm_box_clearance(ends_rad, c, h).min() >= clearance_m and torso >= clearance_m)


def sample_motions(rng: np.random.Generator, boxes: tuple[Box, ...], ends_rad: np.ndarray,
                   speed_range_m_s: tuple[float, float], episode_s: float, clearance_m: float,
                   mode: str = "mixed") -> tuple[BoxMotion, ...]:
    """A motion for each box whose swept volume keeps ``clearance_m`` from the arm at both ends.

    ``mode``: "oscillate" (amplitude 2-6 cm), "constant" (never turns within ``episode_s``) or
    "mixed" (either, at random). Speed and amplitude are halved until the swept box is clear and
    the centre stays within the workspace (`observation.WORKSPACE_LOW_M`..`WORKSPACE_HIGH_M`);
    a box that cannot move so stays still.
    """
    motions = []
    for box in boxes:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        speed = float(rng.uniform(*speed_range_m_s))
        kind = mode if mode != "mixed" else ("oscillate", "constant")[int(rng.integers(2))]
        if kind == "constant":
            amplitude = speed * episode_s / 2.0
            phase = -amplitude
        else:
            amplitude = float(rng.uniform(0.02, 0.06))
            phase = float(rng.uniform(-amplitude, amplitude))
        motion = BoxMotion(tuple(map(float, direction)), speed, amplitude, phase)
        for _ in range(6):
            if _clear(box, motion, ends_rad, clearance_m):
                break
            scale = 0.5
            motion = BoxMotion(motion.direction, motion.speed_m_s * (scale if kind == "constant" else 1.0),
                               motion.amplitude_m * scale, motion.phase_m * scale)
        else:
            motion = BoxMotion(motion.direction, 0.0, 0.0, 0.0)
        motions.append(motion)
    return tuple(motions)


def motion_from_options(value, boxes: tuple[Box, ...], start_rad: np.ndarray) -> tuple[BoxMotion, ...]:
    """Motions given in ``reset(options={"motion": [...]})``, validated; ValueError names the field.

    A box's centre must stay within the workspace over its whole motion, and its swept volume
    must keep clear of the arm at the start configuration and of the torso. Draws nothing.
    """
    if not isinstance(value, (list, tuple)) or len(value) != len(boxes):
        raise ValueError(f"options['motion'] must be a list of {len(boxes)} dicts (one per box), got {value!r}")
    motions = []
    for i, (entry, box) in enumerate(zip(value, boxes)):
        name = f"options['motion'][{i}]"
        if not isinstance(entry, dict) or not {"velocity_m_s", "amplitude_m"} <= set(entry) <= {
                "velocity_m_s", "amplitude_m", "phase_m"}:
            raise ValueError(f"{name}={entry!r} must be a dict with velocity_m_s, amplitude_m (and phase_m)")
        velocity = real_array(f"{name}['velocity_m_s']", entry["velocity_m_s"])
        amplitude, phase = (real_array(f"{name}[{key!r}]", entry.get(key, 0.0)) for key in ("amplitude_m", "phase_m"))
        if amplitude.shape != () or phase.shape != ():
            raise ValueError(f"{name}={entry!r}: amplitude_m and phase_m must be numbers")
        amplitude, phase = float(amplitude), float(phase)
        if velocity.shape != (3,) or not np.isfinite(velocity).all():
            raise ValueError(f"{name}['velocity_m_s']={entry['velocity_m_s']!r} must be 3 finite numbers")
        if not (np.isfinite(amplitude) and amplitude >= 0):
            raise ValueError(f"{name}['amplitude_m']={amplitude} must be non-negative and finite")
        if not (np.isfinite(phase) and abs(phase) <= amplitude):
            raise ValueError(f"{name}['phase_m']={phase} must lie in [-amplitude_m, amplitude_m]")
        speed = float(np.linalg.norm(velocity))
        direction = tuple(map(float, velocity / speed)) if speed > 0 else (1.0, 0.0, 0.0)
        motion = BoxMotion(direction, speed, amplitude if speed > 0 else 0.0, phase if speed > 0 else 0.0)
        if not _clear(box, motion, np.asarray(start_rad)[None], 0.0, workspace=False):
            raise ValueError(f"{name}: the box's motion sweeps through the arm at the start configuration "
                             "or the torso")
        if not _in_workspace(box, motion):
            reach = motion.amplitude_m * np.asarray(direction)
            raise ValueError(f"{name}: the box's centre {list(box.center_m)} moving {amplitude} m either way along "
                             f"{list(direction)} reaches {(np.asarray(box.center_m) - reach).tolist()} and "
                             f"{(np.asarray(box.center_m) + reach).tolist()}: it leaves the workspace "
                             f"{list(WORKSPACE_LOW_M)}..{list(WORKSPACE_HIGH_M)} m")
        motions.append(motion)
    return tuple(motions)
