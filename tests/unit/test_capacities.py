"""Stage 1 on the synthetic arm: the warm line LPs give the exact capacities (a cold LP at each
posture), through smooth motion, jumps that leave the stored bases infeasible (phase 1) and
changing directions; a line without feasible forces is said, never a number."""

from __future__ import annotations

import numpy as np
import pytest

from wfs_ros.conventions import NAMED_DIRECTIONS
from wfs_ros.core.capacities import CapacityLPs, line_lp
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.exact import ray_lp
from wfs_ros.core.kernels.lines import plane_of, solve_lines
from wfs_ros.core.kernels.simplex import SimplexStatus
from wfs_ros.core.problem import WFSOptions, build_lp
from wfs_ros.core.standard_form import standard_form

U = np.array(list(NAMED_DIRECTIONS.values()) + [[1.0, 1.0, 0.5], [-0.3, 0.2, -1.0]])
KEYS = [*NAMED_DIRECTIONS, "a", "b"]


def _cold(lp, U):
    return np.array([ray_lp(lp, u)[0] for u in U])


@pytest.mark.parametrize("mode", ["none", "disloc+comp"])
def test_warm_line_lps_are_the_cold_lps_along_a_motion_with_jumps(arm, mode):
    opts = WFSOptions(constraints=mode)
    caps = CapacityLPs()
    s = np.linspace(0.0, 1.0, 40)
    Q = 0.2 * np.sin(2 * np.pi * np.outer(s, np.linspace(0.4, 1.1, 7)))
    Q[20:] += 0.3  # a jump: the stored bases' points leave their bounds at the new posture
    pivots = backend = 0
    for i, q in enumerate(Q):
        lp = build_lp(arm.state(q), opts)
        got = caps.solve(lp, U, KEYS)
        assert got.all_exact and not got.reasons
        np.testing.assert_allclose(got.values, _cold(lp, U), rtol=1e-9, atol=1e-8)
        assert np.all(got.bounds >= got.values - 1e-9) and np.all(got.bounds - got.values <= caps.tol)
        for u, t, v in zip(U, got.tensions, got.values):  # the optimal tensions produce that force
            np.testing.assert_allclose(lp.force(t), v * u / np.linalg.norm(u), atol=1e-6)
            assert max(lp.violation(t).values()) <= 1e-6 * float(np.max(lp.ub))
        if i:
            pivots += got.pivots
            backend += got.backend_lps
    assert backend == 0, "after the first cycle every LP is compiled pivots (phase 1 after the jump)"
    assert pivots > 0


def test_phase_one_restores_a_basis_that_left_its_bounds(arm):
    """A basis optimal at one posture whose point violates bounds at another: the kernel's phase 1
    makes it feasible and the simplex reaches the cold optimum."""
    from wfs_ros.core.basis import BasisSet, basis_from_status, seed_points
    from wfs_ros.lp import make_backend

    opts = WFSOptions()
    u = U[:1]
    near = line_lp(build_lp(arm.state(np.zeros(7)), opts), u[0])
    be = make_backend("highs")
    be.load(near)
    sol = be.maximize(u[0], want_basis=True)
    b = basis_from_status(sol.basis[0], sol.basis[1], u[0])
    slot_basic, slot_upper = b.basic, b.upper[: near.m]
    far = build_lp(arm.state(np.full(7, 0.45)), opts)
    sf = standard_form(far)
    lf_rows = standard_form(line_lp(far, u[0]))
    # the basis is not feasible for the far posture's line LP
    ev = seed_points(lf_rows, BasisSet(slot_basic[None], slot_upper[None], u), np.inf)
    assert not ev.keep[0], "pick postures where the old basis is infeasible"
    val, bound, T, st, piv = solve_lines(
        sf, u.copy(), slot_basic[None].copy(), slot_upper[None].copy(), 500, 1e-7 * sf.scale, 1e-9 * sf.scale
    )
    assert st[0] == SimplexStatus.OPTIMAL and piv[0] > 0
    assert val[0] == pytest.approx(_cold(far, u)[0], rel=1e-9, abs=1e-8)
    assert bound[0] >= val[0] - 1e-9


def test_plane_of_is_an_orthonormal_complement():
    rng = np.random.default_rng(3)
    for u in [*np.eye(3), *rng.normal(size=(20, 3))]:
        u = u / np.linalg.norm(u)
        W = plane_of(u)
        np.testing.assert_allclose(W.T @ W, np.eye(2), atol=1e-12)
        np.testing.assert_allclose(W.T @ u, 0.0, atol=1e-12)
        np.testing.assert_array_equal(plane_of(u), W)  # the same u, the same plane


def test_a_line_without_feasible_forces_is_said(arm):
    """The feasible forces moved 10 kN away from zero along x: the lines through zero along other
    directions miss them; such a direction has NaN, not exact, and the reason."""
    from dataclasses import replace

    lp = build_lp(arm.state(np.full(7, 0.1)), WFSOptions(constraints="none"))
    lp = replace(lp, b_F=lp.b_F + np.array([1e4, 0.0, 0.0]))
    got = CapacityLPs().solve(lp, U, KEYS)
    cold = _cold(lp, U)
    miss = np.flatnonzero(np.isnan(cold))
    assert len(miss) and len(miss) < len(U), "pick a shift that some lines through zero miss, not all"
    for i in miss.tolist():
        assert np.isnan(got.values[i]) and not got.exact[i] and i in got.infeasible and got.reasons[i]
    hit = np.flatnonzero(~np.isnan(cold))
    np.testing.assert_allclose(got.values[hit], cold[hit], rtol=1e-9)


def test_the_engine_answers_the_extra_directions_and_the_first_direction_jrf(arm):
    D = np.array([[0.0, 0.0, 1.0], [1.0, -1.0, 0.0]])
    eng = CapacityEngine(arm, WFSOptions(), directions=D)
    F = np.array([10.0, 5.0, -3.0])
    cyc = eng.capacities(np.full(7, 0.2), extra={"force": F})
    lp = cyc.lp
    np.testing.assert_allclose(cyc.capacities, _cold(lp, D), rtol=1e-9, atol=1e-8)
    assert cyc.extra["force"] == pytest.approx(_cold(lp, F[None])[0], rel=1e-9)
    np.testing.assert_allclose(list(cyc.named.values()), _cold(lp, np.array(list(NAMED_DIRECTIONS.values()))))
    t = cyc.extra_tensions("force")
    assert t is not None and np.allclose(lp.force(t), cyc.extra["force"] * F / np.linalg.norm(F), atol=1e-6)
    # the GH reaction of the first direction's optimal tensions
    lam, t0 = ray_lp(lp, D[0])
    assert np.isfinite(cyc.jrf_world).all() and cyc.status == "ok"
    np.testing.assert_allclose(lp.force(cyc.exact.tensions[0]), lam * D[0], atol=1e-6)
    np.testing.assert_allclose(cyc.jrf_world, lp.jrf_world(cyc.exact.tensions[0]))


def test_tol_relative_sets_the_polytope_tolerance_from_the_exact_capacities(arm):
    """The polytope is refined to max(tol, tol_relative x the largest named capacity), and says so."""
    q = np.full(7, 0.2)
    fine = CapacityEngine(arm, WFSOptions(tol=0.5)).compute(q)
    coarse = CapacityEngine(arm, WFSOptions(tol=0.5, tol_relative=0.02)).compute(q)
    want = max(0.5, 0.02 * max(coarse.named.values()))
    assert want > 0.5 and coarse.result.tol == pytest.approx(want)
    assert coarse.result.status == "ok" and coarse.result.tol_reached <= want
    assert coarse.result.lp_count < fine.result.lp_count
    assert coarse.named == fine.named  # stage 1 is exact either way
    with pytest.raises(ValueError):
        WFSOptions(tol_relative=1.0)
