"""Argument checks shared by the env's public entry points: one message for each kind of bad value."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["real_array", "real_number", "integer"]


def real_number(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *, low_open: bool = False,
                high_open: bool = False) -> float:
    """``value`` as a float if it is a finite real number (not a bool or a string) in the range, else
    ``ValueError`` naming ``name`` and the value."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} must be a real number, not {type(value).__name__}")
    try:
        v = float(value)
    except OverflowError:  # an integer too large for a float
        v = math.inf
    below = v <= low if low_open else v < low
    above = v >= high if high_open else v > high
    if not math.isfinite(v) or below or above:
        lo = "(" if low_open else "["
        hi = ")" if high_open else "]"
        raise ValueError(f"{name}={value!r} must be a finite number in {lo}{low:g}, {high:g}{hi}")
    return v


def integer(name: str, value: Any, low: int, high: int | None = None) -> int:
    """``value`` as an int if it is an integer (not a bool, a float or a string) in [low, high] (no upper
    bound if ``high`` is None), else ``ValueError`` naming ``name`` and the value."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}={value!r} must be an int, not {type(value).__name__}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{name}={value!r} must be an int " + (f"in [{low}, {high}]" if high is not None else f">= {low}"))
    return int(value)


def real_array(name: str, value: Any, *, last_dim: int | None = None, finite: bool = False) -> np.ndarray:
    """``value`` as a float64 array of real numbers, or ``ValueError`` naming ``name``.

    ``last_dim``: the size its last axis must have (shape (..., last_dim)); ``finite``: refuse NaN
    and infinity. Strings, bytes, dicts, complex, boolean and object arrays are refused.
    """
    shape = "" if last_dim is None else f" of shape (..., {last_dim})"
    if isinstance(value, (str, bytes, dict)):
        raise ValueError(f"{name}={value!r} must be an array{shape} of real numbers")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} is not an array{shape} of real numbers") from None
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} has dtype {arr.dtype}; expected real numbers{shape}")
    if last_dim is not None and (arr.ndim == 0 or arr.shape[-1] != last_dim):
        raise ValueError(f"{name} has shape {arr.shape}; expected (..., {last_dim})")
    if finite and not np.isfinite(arr).all():
        raise ValueError(f"{name} contains NaN or infinity")
    return arr.astype(np.float64, copy=False)
