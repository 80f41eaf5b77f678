"""The layout of the ``observation`` vector: defined once, with pack and unpack.

``observation`` = q (4, rad), q-dot (4, rad/s), hand position (3, m), then for each of
``n_boxes`` slots a box's centre (3, m) and half extents (3, m); unused slots are zeros. The env
packs it; the features wrapper, the planner policy and the evaluation code unpack it here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .box import BOX_SIZE, Box, boxes_from_array
from .robot_spec import N_JOINTS

__all__ = ["ARM_SIZE", "BOX_SIZE", "ObservationLayout", "UnpackedObservation", "WORKSPACE_LOW_M",
           "WORKSPACE_HIGH_M", "MAX_BOX_HALF_EXTENT_M"]

ARM_SIZE = 2 * N_JOINTS + 3  # q, q-dot, hand position

# The workspace the env accepts, in the torso frame: a cube of +-0.5 m about the shoulder
# (0, -0.098, 0.1) m, about twice the arm's reach (0.22 m from the shoulder to the hand).
# Box centres (at every instant, moving boxes included) and targets lie in it; box half extents
# are at most MAX_BOX_HALF_EXTENT_M. These are the real bounds the observation space declares.
WORKSPACE_LOW_M = (-0.5, -0.6, -0.4)
WORKSPACE_HIGH_M = (0.5, 0.4, 0.6)
MAX_BOX_HALF_EXTENT_M = 0.25


@dataclass(frozen=True)
class UnpackedObservation:
    """The parts of (a batch of) observation vectors; leading batch dimensions are kept."""

    q_rad: np.ndarray  # (..., 4)
    qd_rad_s: np.ndarray  # (..., 4)
    hand_m: np.ndarray  # (..., 3)
    box_block: np.ndarray  # (..., n_boxes, 6): centre, half extents; unused slots zero


@dataclass(frozen=True)
class ObservationLayout:
    """Where each number sits in the ``observation`` vector of an env with ``n_boxes`` box slots."""

    n_boxes: int

    def __post_init__(self) -> None:
        if isinstance(self.n_boxes, bool) or not isinstance(self.n_boxes, (int, np.integer)) or self.n_boxes < 0:
            raise ValueError(f"n_boxes={self.n_boxes!r} must be a non-negative integer")
        object.__setattr__(self, "n_boxes", int(self.n_boxes))

    # Slices of the vector.
    q = slice(0, N_JOINTS)
    qd = slice(N_JOINTS, 2 * N_JOINTS)
    hand = slice(2 * N_JOINTS, ARM_SIZE)

    @property
    def boxes(self) -> slice:
        """The box slots' slice."""
        return slice(ARM_SIZE, self.size)

    @property
    def size(self) -> int:
        """The vector's length."""
        return ARM_SIZE + BOX_SIZE * self.n_boxes

    @classmethod
    def for_size(cls, size: int) -> "ObservationLayout":
        """The layout of a vector of ``size`` numbers; ``ValueError`` if no layout has that size."""
        n, rest = divmod(int(size) - ARM_SIZE, BOX_SIZE)
        if rest or n < 0:
            raise ValueError(f"observation has {size} values; expected {ARM_SIZE} + {BOX_SIZE} per box slot")
        return cls(n)

    def pack(self, q_rad: Sequence[float], qd_rad_s: Sequence[float], hand_m: Sequence[float],
             box_block: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """One float32 observation vector from its parts (``box_block`` of n_boxes * 6 numbers)."""
        if out is None:
            out = np.empty(self.size, dtype=np.float32)
        out[self.q] = q_rad
        out[self.qd] = qd_rad_s
        out[self.hand] = hand_m
        out[ARM_SIZE:] = np.ravel(box_block)
        return out

    def unpack(self, observation: Any) -> UnpackedObservation:
        """The parts of one observation vector or a batch (..., size); ``ValueError`` on a wrong size."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim == 0 or obs.shape[-1] != self.size:
            raise ValueError(f"observation has shape {obs.shape}; expected (..., {self.size}) for "
                             f"{self.n_boxes} box slots")
        lead = obs.shape[:-1]
        return UnpackedObservation(obs[..., self.q], obs[..., self.qd], obs[..., self.hand],
                                   obs[..., ARM_SIZE:].reshape(lead + (self.n_boxes, BOX_SIZE)))

    def boxes_of(self, observation: Any) -> tuple[Box, ...]:
        """The boxes in one observation vector's used slots (``ValueError`` on a malformed slot)."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape != (self.size,):
            raise ValueError(f"observation has shape {obs.shape}; expected ({self.size},)")
        return boxes_from_array(obs[ARM_SIZE:], name="observation box slots")
