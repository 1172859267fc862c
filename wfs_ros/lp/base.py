"""LP backend interface.

The ICHM solves many LPs that differ only in their objective (``max c . F(t)``); a backend
keeps one model alive for that (:meth:`LPBackend.load` then :meth:`LPBackend.maximize`).
One-off LPs of another shape (e.g. the exact capacity along a ray) go through
:meth:`LPBackend.solve`.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class LPStatus(StrEnum):
    """Outcome of one LP solve (the value appears in the ICHM's failure texts)."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"  # numerical trouble, iteration limit, not converged


@dataclass
class LPSolution:
    status: LPStatus
    x: np.ndarray | None = None
    value: float = float("nan")  # objective value of the *maximisation*
    detail: str = ""
    basis: object | None = None  # backend-specific warm-start data

    @property
    def ok(self) -> bool:
        return self.status == LPStatus.OPTIMAL


@dataclass
class GeneralLP:
    """max ``c . x`` s.t. ``A_eq x = b_eq``, ``G x <= h``, ``lb <= x <= ub``."""

    c: np.ndarray
    A_eq: np.ndarray
    b_eq: np.ndarray
    G: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


class LPBackend(abc.ABC):
    name = "lp"
    #: True if maximize(c, want_basis=True) returns the optimal basis as
    #: (column statuses, row statuses) with HiGHS' codes 0 lower, 1 basic, 2 upper.
    provides_basis = False
    #: With bases, the ICHM re-solves most LPs itself by compiled simplex pivots from a vertex'
    #: basis (:mod:`wfs_ros.core.kernels.simplex`) and calls the backend only for phase 1 and fallbacks.
    #: False routes every LP through the backend (e.g. to test its failure handling).
    allow_pivots = True
    #: Relative accuracy of the points it returns: the ICHM merges points and decides whether a
    #: point lies beyond a face to within this fraction of the polytope's size.
    accuracy = 1e-9

    @abc.abstractmethod
    def load(self, lp, warm: bool = True) -> None:
        """Set up the ICHM model of ``lp`` (LPData).  ``warm``: keep the previous solve's warm-start
        data (basis, iterate); ``False`` starts from scratch, so that a cold polytope depends only
        on the LP data, not on the solver's history (degenerate LPs have many optimal vertices)."""

    @abc.abstractmethod
    def maximize(self, c: np.ndarray, want_basis: bool = False) -> LPSolution:
        """max ``c . F(t)`` over the loaded feasible set; ``x`` is the tension vector."""

    @abc.abstractmethod
    def solve(self, problem: GeneralLP) -> LPSolution:
        """Solve a one-off LP."""

    @staticmethod
    def _require(loaded):
        """``loaded`` (set by :meth:`load`), or a clear error when ``load`` was not called."""
        if loaded is None:
            raise RuntimeError("LP backend: call load() before maximize()")
        return loaded

    def get_basis(self):
        """Warm-start data for the current model (None if the backend keeps none)."""
        return None

    def set_basis(self, basis) -> None:  # noqa: B027 - optional: backends without a basis ignore it
        """Restore warm-start data from :meth:`get_basis`."""


def objective(lp, c: np.ndarray) -> np.ndarray:
    """Cost vector over tensions of ``max c . F(t)`` (the constant ``c . b_F`` is added back)."""
    return lp.A_F.T @ np.asarray(c, dtype=float)
