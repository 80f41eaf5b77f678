"""Solvers of the SCP subproblem, one back-end module each, found by discovery.

Every module of this package other than ``base`` (and ``_``-prefixed ones) is a back end: it
declares ``BACKENDS``, a tuple of :class:`~.base.Backend` naming the (interface, solver) pairs it
serves, the models it solves and a factory. Adding a solver is adding such a module. Back-end
modules import their third-party solver package only when a solver is built, so discovering them
is cheap (CVXPY, slow to import, is imported only if a CVXPY interface is asked for).

    solver = make_solver(shape, "direct", "clarabel", tol=1e-6, max_iter=4000)
    solution = solver.solve(data)
"""

from __future__ import annotations

import importlib
import pkgutil
from functools import lru_cache
from types import MappingProxyType
from typing import Mapping, Optional

from .base import (
    MODELS,
    Backend,
    SubproblemData,
    SubproblemShape,
    SubproblemSolution,
    SubproblemSolver,
)

__all__ = [
    "Backend",
    "SubproblemData",
    "SubproblemShape",
    "SubproblemSolution",
    "SubproblemSolver",
    "available_solvers",
    "backends",
    "make_solver",
]

_NOT_BACKENDS = frozenset({"base"})


@lru_cache(maxsize=None)
def backends() -> Mapping[tuple[str, str], Backend]:
    """Every back end of this package's modules, keyed by (interface, solver)."""
    found: dict[tuple[str, str], Backend] = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name in _NOT_BACKENDS:
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        declared = getattr(module, "BACKENDS", None)
        if not (isinstance(declared, tuple) and declared and all(isinstance(b, Backend) for b in declared)):
            raise ImportError(f"{module.__name__} does not declare BACKENDS, a non-empty tuple of Backend")
        for backend in declared:
            key = (backend.interface, backend.solver)
            if key in found:
                raise ImportError(
                    f"interface={key[0]!r}, solver={key[1]!r} is declared twice (again in {module.__name__})"
                )
            found[key] = backend
    return MappingProxyType(found)


def available_solvers(model: Optional[str] = None) -> dict[str, tuple[str, ...]]:
    """The solver names of every interface (sorted), only those that solve ``model`` if given."""
    if model is not None and model not in MODELS:
        raise ValueError(f"model={model!r} is not one of {MODELS}")
    out: dict[str, list[str]] = {}
    for (interface, solver), backend in backends().items():
        if model is None or model in backend.models:
            out.setdefault(interface, []).append(solver)
    return {interface: tuple(sorted(names)) for interface, names in sorted(out.items())}


def make_solver(
    shape: SubproblemShape, interface: str, solver: str, tol: float = 1e-7, max_iter: int = 4000
) -> SubproblemSolver:
    """A solver for subproblems of ``shape``: the back end serving (interface, solver).

    ValueError (naming the field and the value, listing the available names) if no back end
    serves the pair or the one that does cannot solve the shape's model.
    """
    table = available_solvers()
    if not isinstance(interface, str) or interface not in table:
        raise ValueError(f"interface={interface!r} is not one of {tuple(table)}")
    if not isinstance(solver, str) or solver not in table[interface]:
        raise ValueError(
            f"solver={solver!r} is not available through interface={interface!r}; "
            f"choose one of {table[interface]}"
        )
    backend = backends()[(interface, solver)]
    if shape.model not in backend.models:
        raise ValueError(
            f"solver={solver!r} through interface={interface!r} cannot solve the {shape.model} model; "
            f"it takes one of {available_solvers(shape.model).get(interface, ())}"
        )
    return backend.build(shape, tol, max_iter)
