"""Argument checks shared by the env's public entry points: one message for each kind of bad value."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["real_array"]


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
