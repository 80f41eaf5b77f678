"""The axis-aligned box: the one type for obstacles, the torso and the paper's obstacle.

Everything that speaks of a box (the scenario, the PyBullet scene, the observation's box slots,
the planner's clearance terms, the initial guesses) uses `Box`. An infinite half extent makes it
a slab or a prism (the paper's obstacle is unbounded along x); the scene and the observation
take finite boxes only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Iterable, Sequence

import numpy as np

__all__ = ["Box", "BOX_SIZE", "boxes_from_array", "boxes_to_array"]

BOX_SIZE = 6  # centre (3, m), then half extents (3, m): a box's numbers in an array or observation


def _triple(name: str, value: Any) -> tuple[float, float, float]:
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{name}={value!r} is not a 3-vector of numbers")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a 3-vector of numbers") from None
    if arr.shape != (3,):
        raise ValueError(f"{name}={value!r} has shape {arr.shape}; expected (3,)")
    if np.isnan(arr).any():
        raise ValueError(f"{name}={arr.tolist()} contains NaN")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in the torso frame: centre and half extents (m), validated.

    Half extents must be positive; at most two may be infinite (a slab or prism). ``center_m``
    must be finite. Two boxes are equal when their numbers are.
    """

    center_m: tuple[float, float, float]
    half_extents_m: tuple[float, float, float]

    def __post_init__(self) -> None:
        c = _triple("Box.center_m", self.center_m)
        h = _triple("Box.half_extents_m", self.half_extents_m)
        if not all(math.isfinite(v) for v in c):
            raise ValueError(f"Box.center_m={list(c)} is not finite")
        for k, v in enumerate(h):
            if not v > 0.0:
                raise ValueError(f"Box.half_extents_m[{k}]={v:.6g} is not positive (empty box)")
        if all(math.isinf(v) for v in h):
            raise ValueError("Box.half_extents_m are all infinite: no point can be outside it")
        object.__setattr__(self, "center_m", c)
        object.__setattr__(self, "half_extents_m", h)

    @property
    def is_finite(self) -> bool:
        """True when every half extent is finite (the scene and the observation need that)."""
        return all(math.isfinite(v) for v in self.half_extents_m)

    @cached_property
    def center(self) -> np.ndarray:
        """``center_m`` as a read-only float array (3,)."""
        a = np.array(self.center_m)
        a.setflags(write=False)
        return a

    @cached_property
    def half_extents(self) -> np.ndarray:
        """``half_extents_m`` as a read-only float array (3,)."""
        a = np.array(self.half_extents_m)
        a.setflags(write=False)
        return a

    @property
    def lower_m(self) -> np.ndarray:
        """The lowest corner (m)."""
        return self.center - self.half_extents

    @property
    def upper_m(self) -> np.ndarray:
        """The highest corner (m)."""
        return self.center + self.half_extents

    def as_array(self) -> np.ndarray:
        """The box's ``BOX_SIZE`` numbers: centre, then half extents."""
        return np.array(self.center_m + self.half_extents_m)

    def moved_to(self, center_m: Sequence[float]) -> "Box":
        """The same box centred at ``center_m``."""
        return Box(tuple(center_m), self.half_extents_m)

    def to_dict(self) -> dict[str, list[float]]:
        """The form ``reset(options={"obstacles": [...]})`` takes."""
        return {"center": list(self.center_m), "half_extents": list(self.half_extents_m)}


def boxes_from_array(array: Any, name: str = "boxes") -> tuple[Box, ...]:
    """Boxes from an (n, 6) array (or a flat array of 6 n numbers); all-zero slots are skipped.

    An all-zero row is an unused observation slot. Any other row must be a valid box: a row with
    zero, negative or NaN half extents raises ``ValueError`` naming ``name`` and the row.
    """
    arr = np.asarray(array, dtype=np.float64)
    if arr.ndim == 1:
        if arr.size % BOX_SIZE:
            raise ValueError(f"{name} has {arr.size} values; expected a multiple of {BOX_SIZE}")
        arr = arr.reshape(-1, BOX_SIZE)
    if arr.ndim != 2 or arr.shape[1] != BOX_SIZE:
        raise ValueError(f"{name} has shape {arr.shape}; expected (n, {BOX_SIZE})")
    out = []
    for i, row in enumerate(arr):
        if not row.any():
            continue
        try:
            out.append(Box(tuple(row[:3]), tuple(row[3:])))
        except ValueError as err:
            raise ValueError(f"{name}[{i}]={row.tolist()}: {err}") from None
    return tuple(out)


def boxes_to_array(boxes: Iterable[Box], n_slots: int | None = None) -> np.ndarray:
    """An (n_slots, 6) array of the boxes' numbers, unused slots zero (n_slots defaults to the count)."""
    boxes = list(boxes)
    n = len(boxes) if n_slots is None else int(n_slots)
    if len(boxes) > n:
        raise ValueError(f"{len(boxes)} boxes do not fit in {n} slots")
    out = np.zeros((n, BOX_SIZE))
    for i, b in enumerate(boxes):
        out[i] = b.as_array()
    return out
