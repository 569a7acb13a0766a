"""Solvers of the discrete MPC problem u in {-1, 0, 1}^N, one interface (``Solver``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .base import Solver, SolveResult
from .enumeration import EnumerationSolver
from .neighbourhood import NeighbourhoodSolver
from .sphere_decoder import SphereDecoder

SOLVERS: dict[str, type] = {
    "sphere": SphereDecoder,
    "neighbourhood": NeighbourhoodSolver,
    "enumeration": EnumerationSolver,
}


def make_solver(name: str, hessian: np.ndarray, **kwargs: Any) -> Solver:
    """A solver by name ('sphere', 'neighbourhood', 'enumeration') for a fixed Hessian."""
    try:
        cls = SOLVERS[name]
    except KeyError:
        raise ValueError(f"unknown solver {name!r}; expected one of {sorted(SOLVERS)}") from None
    return cls(hessian, **kwargs)


__all__ = ["SOLVERS", "EnumerationSolver", "NeighbourhoodSolver", "SolveResult", "Solver",
           "SphereDecoder", "make_solver"]
