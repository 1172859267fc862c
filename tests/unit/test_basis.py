"""Basis evaluation: weak-duality support bounds (rigorous for any duals, tight at the optimum),
dual tables and the re-evaluation of bases at another posture (seed points)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from wfs_ros.core.basis import BasisSet, basis_from_status, dual_tables, seed_points, support_bounds
from wfs_ros.core.kernels.simplex import SimplexStatus, solve_batch
from wfs_ros.core.problem import WFSOptions, build_lp
from wfs_ros.core.standard_form import standard_form
from wfs_ros.lp import make_backend

MODES = ("none", "disloc+comp")


def _dirs(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


def _exact_support(lp, n) -> float:
    """max n . F(t) by scipy's HiGHS (independent of the project's LP code)."""
    r = linprog(
        -(lp.A_F.T @ n),
        A_ub=lp.G if lp.G.size else None,
        b_ub=lp.h if lp.G.size else None,
        A_eq=lp.A_eq,
        b_eq=lp.b_eq,
        bounds=np.column_stack([lp.lb, lp.ub]),
        method="highs",
    )
    assert r.status == 0, r.message
    return float(-r.fun + n @ lp.b_F)


def _highs_basis(lp, c):
    be = make_backend("highs")
    be.load(lp, warm=False)
    sol = be.maximize(np.asarray(c, float), want_basis=True)
    assert sol.ok
    b = basis_from_status(*sol.basis, c)
    assert b is not None
    return b


@pytest.mark.parametrize("mode", MODES)
def test_bound_of_random_duals_is_an_upper_bound_of_the_exact_support(arm, mode):
    """Any dual map gives a rigorous bound: random maps, including negative inequality duals
    (clipped by the bound), never undercut the exact LP maximum."""
    lp = build_lp(arm.state(np.full(7, 0.2)), WFSOptions(constraints=mode))
    sf = standard_form(lp)
    r = sf.rows.shape[0]
    rng = np.random.default_rng(1)
    Y = rng.normal(scale=rng.choice([0.1, 1.0, 10.0], size=(40, 1, 1)), size=(40, r, 3))
    tables = dual_tables(sf, Y)
    N = _dirs(15, 2)
    bounds = support_bounds(sf, tables, N)
    assert bounds.shape == (40, 15) and np.all(np.isfinite(bounds))
    exact = np.array([_exact_support(lp, n) for n in N])
    slack = bounds - exact[None, :]
    assert np.min(slack) >= -1e-6 * sf.scale, np.min(slack)


def test_dual_table_rows_are_duals_and_reduced_costs(arm):
    lp = build_lp(arm.state(np.zeros(7)), WFSOptions())
    sf = standard_form(lp)
    r, m = sf.rows.shape
    Y = np.random.default_rng(3).normal(size=(5, r, 3))
    D = dual_tables(sf, Y)
    assert D.shape == (5, r + m, 3)
    assert np.array_equal(D[:, :r], Y)
    for k in range(5):
        assert np.allclose(D[k, r:], lp.A_F.T - sf.rows.T @ Y[k], atol=1e-12)


@pytest.mark.parametrize("mode", MODES)
def test_bound_of_an_optimal_basis_is_the_exact_support(arm, mode):
    """The final basis of an LP solved by pivots bounds its own direction tightly, and bounds
    every other direction from above."""
    lp = build_lp(arm.state(np.full(7, -0.3)), WFSOptions(constraints=mode))
    sf = standard_form(lp)
    b = _highs_basis(lp, [1.0, 0.0, 0.0])
    N = _dirs(12, 4)
    P, r = len(N), sf.rows.shape[0]
    T, B, U, Y, bound, status, _ = solve_batch(
        sf, N, np.tile(b.basic, (P, 1)), np.tile(b.upper[: lp.m], (P, 1)), 500, 1e-7 * sf.scale,
        np.zeros((P, r, r)), np.zeros(P, bool), 2,
    )  # fmt: skip
    assert np.all(status == SimplexStatus.OPTIMAL)
    tables = dual_tables(sf, Y)
    bounds = support_bounds(sf, tables, N)
    exact = np.array([_exact_support(lp, n) for n in N])
    assert np.allclose(np.diag(bounds), exact, atol=1e-6 * sf.scale)
    assert np.min(bounds - exact[None, :]) >= -1e-6 * sf.scale


@pytest.mark.parametrize("mode", MODES)
def test_seed_points_at_another_posture(arm, mode):
    """Bases of one posture re-evaluated at a nearby one: every kept basis gives a feasible
    tension vector and the force it produces, its gap is the bound minus the point's value, the
    bound is above the exact support, and kept means within the gap tolerance."""
    opts = WFSOptions(constraints=mode)
    lp_a = build_lp(arm.state(np.full(7, 0.1)), opts)
    lp_b = build_lp(arm.state(np.full(7, 0.1) + 0.01), opts)
    C = _dirs(25, 5)
    bases = BasisSet.of([_highs_basis(lp_a, c) for c in C], lp_a.m)
    sf_b = standard_form(lp_b)
    gap_tol = 2.0
    ev = seed_points(sf_b, bases, gap_tol)
    feasible = np.isfinite(ev.gap)
    assert feasible.sum() >= 5  # a small motion keeps many bases primal feasible
    assert np.array_equal(ev.keep, feasible & (ev.gap <= gap_tol))
    for k in np.flatnonzero(feasible):
        t = ev.tensions[k]
        assert max(lp_b.violation(t).values()) <= 1e-6 * sf_b.scale
        assert np.allclose(ev.forces[k], lp_b.force(t), atol=1e-9 * sf_b.scale)
        value = float(C[k] @ ev.forces[k])
        exact = _exact_support(lp_b, C[k])
        assert value <= exact + 1e-6 * sf_b.scale
        assert value + ev.gap[k] >= exact - 1e-6 * sf_b.scale  # the basis' own bound
        assert ev.gap[k] >= -1e-6 * sf_b.scale
    # at the posture that produced them the bases are optimal: no gap, the LP's optimum
    same = seed_points(standard_form(lp_a), bases, 1e-6)
    assert same.keep.all()
    for k, c in enumerate(C):
        assert float(c @ same.forces[k]) == pytest.approx(_exact_support(lp_a, c), abs=1e-6 * sf_b.scale)
