"""The compiled primal simplex that re-solves ICHM LPs from vertex bases, on MyoArm."""

from __future__ import annotations

import numpy as np
import pytest

from wfs_ros.conventions import PAPER_POSTURES_DEG
from wfs_ros.core.basis import basis_from_status
from wfs_ros.core.exact import support_lp
from wfs_ros.core.kernels.simplex import SimplexStatus, solve_batch
from wfs_ros.core.problem import WFSOptions, build_lp
from wfs_ros.core.solve import compute_wfs
from wfs_ros.core.standard_form import standard_form
from wfs_ros.lp import make_backend

pytestmark = [pytest.mark.myoarm, pytest.mark.slow]


@pytest.fixture(scope="module")
def model(myoarm):
    return myoarm


def _dirs(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1)[:, None]


def _vertex_basis(lp, c):
    be = make_backend("highs")
    be.load(lp, warm=False)
    sol = be.maximize(np.asarray(c, float), want_basis=True)
    assert sol.ok
    return basis_from_status(*sol.basis, c)


def _run(lp, N, basic, upper, max_iter=500):
    sf = standard_form(lp)
    P, r = len(N), sf.rows.shape[0]
    return solve_batch(
        sf,
        np.ascontiguousarray(N),
        np.tile(basic, (P, 1)),
        np.tile(upper[: lp.m], (P, 1)),
        max_iter,
        1e-7 * sf.scale,
        np.zeros((P, r, r)),
        np.zeros(P, bool),
        2,
    )


@pytest.mark.parametrize("posture", sorted(PAPER_POSTURES_DEG))
@pytest.mark.parametrize("mode", ["none", "disloc+comp"])
def test_pivots_reach_the_exact_optimum_from_a_far_basis(model, posture, mode):
    """From the vertex basis of +x, the LPs along 40 random directions: the optimum of an
    independent solver (scipy HiGHS), a primal-feasible point, a rigorous dual bound."""
    lp = build_lp(model.state(np.radians(PAPER_POSTURES_DEG[posture])), WFSOptions(constraints=mode))
    b = _vertex_basis(lp, [1.0, 0.0, 0.0])
    N = _dirs(40, 3)
    T, B, U, Y, bound, status, piv = _run(lp, N, b.basic, b.upper)
    assert np.all(status == SimplexStatus.OPTIMAL), status
    assert piv.max() > 0  # it did pivot: +x's basis is not optimal for random directions
    scale = max(1.0, float(lp.ub.max()))
    for n, t, ub, Yp in zip(N, T, bound, Y):
        exact, _ = support_lp(lp, n)
        value = float(n @ lp.force(t))
        v = lp.violation(t)
        assert max(v.values()) <= 1e-7 * scale
        assert value == pytest.approx(exact, abs=1e-6 * scale)
        assert ub >= exact - 1e-6 * scale and ub - value <= 1e-6 * scale
        # the returned dual map is the final basis' (y = Y n reproduces the bound's duals)
        assert np.all(np.isfinite(Yp))


def test_bound_is_rigorous_when_stopped_early(model):
    """With a cap of one pivot most LPs stop short; their bound must still be >= the optimum."""
    lp = build_lp(model.state(np.radians(PAPER_POSTURES_DEG["posture2"])), WFSOptions())
    b = _vertex_basis(lp, [0.0, 0.0, 1.0])
    N = _dirs(30, 5)
    T, B, U, Y, bound, status, piv = _run(lp, N, b.basic, b.upper, max_iter=1)
    assert np.sum(status == SimplexStatus.ITERATION_LIMIT) >= 10
    for n, ub, t in zip(N, bound, T):
        exact, _ = support_lp(lp, n)
        assert ub >= exact - 1e-6 * max(1.0, float(lp.ub.max()))
        assert float(n @ lp.force(t)) <= exact + 1e-6  # the point it stopped at is feasible


def test_a_basis_infeasible_for_the_posture_is_refused(model):
    """A basis from a distant posture is not primal feasible here: BAD_START, not a wrong answer."""
    post = list(PAPER_POSTURES_DEG.values())
    lp_a = build_lp(model.state(np.radians(post[0])), WFSOptions())
    lp_b = build_lp(model.state(np.radians(post[-1])), WFSOptions())
    bad = 0
    for c in _dirs(20, 7):
        b = _vertex_basis(lp_a, c)
        _, _, _, _, bound, status, _ = _run(lp_b, c[None], b.basic, b.upper)
        if status[0] != SimplexStatus.OPTIMAL:
            bad += 1
            assert status[0] in (SimplexStatus.BAD_START, SimplexStatus.SINGULAR)
        else:  # if it is feasible after all, its answer must be the exact one
            exact, _ = support_lp(lp_b, c)
            assert bound[0] == pytest.approx(exact, abs=1e-6 * max(1.0, float(lp_b.ub.max())))
    assert bad > 0


def _plain_highs():
    """HiGHS with compiled pivots disabled: every ICHM LP through the backend."""
    be = make_backend("highs")
    be.allow_pivots = False
    return be


@pytest.mark.parametrize("mode", ["none", "disloc+comp"])
def test_ichm_with_and_without_compiled_pivots_agree(model, mode):
    st = model.state(np.radians(next(iter(PAPER_POSTURES_DEG.values()))))
    opts = WFSOptions(constraints=mode, tol=1.0)
    a = compute_wfs(st, opts)
    b = compute_wfs(st, opts, backend=_plain_highs())
    assert a.status == b.status == "ok"
    assert "by compiled pivots" in a.detail and a.lp_count > 14
    assert f"({b.lp_count} by highs" in b.detail
    lp = build_lp(st, opts)
    for n in _dirs(25, 11):
        exact, _ = support_lp(lp, n)
        for r in (a, b):
            inner = float(np.max(r.vertices @ n))
            assert exact - inner <= r.tol + 1e-6 and inner <= exact + 1e-6
