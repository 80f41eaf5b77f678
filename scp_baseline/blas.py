"""Run numpy's BLAS on one thread while planning.

The planner's products are small (a few hundred by a hundred); OpenBLAS splits them over every
core anyway, and on a machine whose cores are busy (training jobs) its threads wait for each other:
the kinematics table of a 50-knot plan took 12 ms instead of 1.5 ms. :func:`single_threaded`
sets OpenBLAS (as bundled with numpy) to one thread for the duration of a block and restores the
previous count. Where numpy's BLAS is not the bundled OpenBLAS it does nothing.
"""

from __future__ import annotations

import ctypes
import glob
import os
from contextlib import contextmanager
from typing import Iterator, Optional

import numpy as np

__all__ = ["single_threaded"]


def _load() -> Optional[tuple]:
    libs = os.path.join(os.path.dirname(os.path.dirname(np.__file__)), "numpy.libs")
    for path in sorted(glob.glob(os.path.join(libs, "libscipy_openblas*.so*"))):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get, set_ in (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                          ("openblas_get_num_threads", "openblas_set_num_threads")):
            if hasattr(lib, get) and hasattr(lib, set_):
                g, s = getattr(lib, get), getattr(lib, set_)
                g.restype = ctypes.c_int
                s.argtypes = [ctypes.c_int]
                s.restype = None
                return g, s
    return None


_API = _load()


@contextmanager
def single_threaded() -> Iterator[None]:
    """numpy's (bundled OpenBLAS) BLAS on one thread inside the block."""
    if _API is None:
        yield
        return
    get, set_ = _API
    before = int(get())
    if before != 1:
        set_(1)
    try:
        yield
    finally:
        if before != 1:
            set_(before)
