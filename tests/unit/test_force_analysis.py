"""Force analysis on the synthetic arm: minimum-effort tensions of a hand force, utilization, margin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wfs_ros.conventions import NAMED_DIRECTIONS, Status
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.force_analysis import ForceAnalyzer, ForceStatus
from wfs_ros.core.problem import WFSOptions
from wfs_ros.core.result import WFSResult
from wfs_ros.lp.qp import HighsLeastNorm, OsqpLeastNorm, QPStatus

MODES = ("none", "disloc", "disloc+comp")


@pytest.fixture(scope="module")
def cycles(arm, arm_postures):
    out = {}
    for mode in MODES:
        eng = CapacityEngine(arm, WFSOptions(constraints=mode, tol=0.5), warm=False)
        out[mode] = [eng.compute(q) for q in arm_postures]
    return out


def _check_tensions(fa, res, F):
    """The tensions produce F and meet every bound and GH row."""
    lp = res.lp
    t = fa.tensions
    scale = float(np.max(lp.ub))
    assert t is not None and t.shape == (lp.m,)
    assert np.linalg.norm(lp.force(t) - F) < 1e-3
    assert fa.residual < 1e-3
    assert np.all(t >= lp.lb - 1e-9 * scale) and np.all(t <= lp.ub + 1e-9 * scale)
    if lp.A_eq.size:
        assert np.max(np.abs(lp.A_eq @ t - lp.b_eq)) < 1e-6 * scale
    if lp.G.size:
        assert np.max(lp.G @ t - lp.h) < 1e-6 * scale
    assert np.allclose(fa.gh_jrf_gf, lp.jrf_gf(t))
    assert fa.gh_compression == pytest.approx(-lp.jrf_gf(t)[0])
    assert fa.max_activation == pytest.approx(np.max(t / lp.ub))


@pytest.mark.parametrize("mode", MODES)
def test_tensions_reproduce_the_force_and_respect_every_constraint(cycles, mode):
    rng = np.random.default_rng(3)
    an = ForceAnalyzer()
    for cyc in cycles[mode]:
        res = cyc.result
        assert res.ok, res.detail
        for _ in range(6):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            F = rng.uniform(0.1, 0.9) * res.capacity(u) * u
            fa = an.analyse(res, F)
            assert fa.status == ForceStatus.OK, fa.text
            _check_tensions(fa, res, F)
            assert 0.0 < fa.utilization < 1.0
            assert fa.force_margin > 0.0
            assert np.isfinite(fa.gh_ellipse_measure)
            if mode != "none":  # the GH rows hold: inside the (inscribed) polygon, so inside the ellipse
                assert fa.gh_ellipse_measure <= 1.0 + 1e-6


def test_tensions_are_the_minimum_effort_ones(cycles):
    """Against HiGHS' QP on the same problem, and no feasible direction lowers the effort."""
    res = cycles["disloc+comp"][1].result
    lp = res.lp
    F = 0.5 * res.capacity(NAMED_DIRECTIONS["up"]) * np.asarray(NAMED_DIRECTIONS["up"], float)
    fa = ForceAnalyzer().analyse(res, F)
    assert fa.ok and fa.solver == "osqp", fa.text  # a fresh analyser: no previous active set
    s = lp.ub
    A = np.vstack([lp.A_eq, lp.A_F, lp.G]) * s
    rhs = np.concatenate([lp.b_eq, F - lp.b_F])
    sol = HighsLeastNorm().solve(
        A, np.concatenate([rhs, np.full(len(lp.h), -np.inf)]), np.concatenate([rhs, lp.h]), lp.lb / s, lp.ub / s
    )
    assert sol.ok, sol.detail
    effort = float(np.sum((fa.tensions / s) ** 2))
    assert effort == pytest.approx(float(np.sum(sol.x**2)), rel=1e-4, abs=1e-9)


def test_utilization_along_front_is_force_over_front_capacity(cycles):
    an = ForceAnalyzer()
    for cyc in cycles["disloc+comp"]:
        front = np.asarray(NAMED_DIRECTIONS["front"], float)
        cap = cyc.named["front"]
        F = 0.1 * cap * front
        fa = an.analyse(cyc.result, F)
        assert fa.ok, fa.text
        assert fa.utilization == pytest.approx(0.1, rel=0.01)
        assert np.allclose(fa.applied_force, F)


def test_twice_the_capacity_is_outside_with_nan_tension_fields(cycles):
    an = ForceAnalyzer()
    for mode in MODES:
        for cyc in cycles[mode]:
            for name in ("front", "up", "left"):
                u = np.asarray(NAMED_DIRECTIONS[name], float)
                fa = an.analyse(cyc.result, 2.0 * cyc.named[name] * u)
                assert fa.status == ForceStatus.OUTSIDE and (
                    "feasible set" in fa.text or "no muscle tensions" in fa.text
                )
                assert fa.utilization >= 1.9
                assert fa.force_margin < 0.0
                assert fa.tensions is None
                for v in (fa.gh_ellipse_measure, fa.gh_compression, fa.max_activation, *fa.gh_jrf_gf):
                    assert math.isnan(v)


def test_force_between_inner_and_outer_bound_is_decided_by_the_qp(cycles):
    """Just beyond the inner polytope's face (inside the outer bound): the QP, not the bound, decides."""
    an = ForceAnalyzer()
    res = cycles["disloc"][2].result
    gaps = res.support - res.offsets
    i = int(np.argmax(gaps))
    assert gaps[i] > 1e-3
    n = res.normals[i]
    centre = res.centre()
    # a point on the face's plane, then 90 % of the way to the outer bound
    F = centre + (res.offsets[i] - n @ centre) * n + 0.9 * gaps[i] * n
    fa = an.analyse(res, F)
    assert fa.force_margin < 0.0
    assert fa.status in (ForceStatus.OK, ForceStatus.OUTSIDE)
    if fa.ok:  # a real hand force beyond the inner polytope: tensions exist and are checked
        _check_tensions(fa, res, F)
    else:
        assert "no muscle tensions" in fa.text
        exact, t = res.capacity_exact(F / np.linalg.norm(F))
        assert not (t is not None and exact >= np.linalg.norm(F) - 1e-3)


def test_infeasible_qp_gives_nan_and_the_reason(cycles):
    """A QP that HiGHS and OSQP both find infeasible (the outer bound removed so the QP must decide)."""
    res = cycles["disloc+comp"][0].result
    cut = WFSResult(**{**res.__dict__, "support": np.full(len(res.offsets), np.inf)})
    F = 3.0 * cut.capacity([0.0, 0.0, 1.0]) * np.array([0.0, 0.0, 1.0])
    fa = ForceAnalyzer().analyse(cut, F)
    assert fa.status == ForceStatus.OUTSIDE
    assert "no muscle tensions produce the force under the constraints" in fa.text
    assert "osqp" in fa.text and "highs" in fa.text
    assert math.isnan(fa.gh_ellipse_measure) and math.isnan(fa.max_activation)
    assert fa.utilization == pytest.approx(3.0, rel=1e-9)


def test_bad_force_and_no_capacity(cycles):
    an = ForceAnalyzer()
    res = cycles["none"][0].result
    for bad in ([math.nan, 0.0, 0.0], [math.inf, 0.0, 0.0], [1.0, 2.0]):
        fa = an.analyse(res, bad)
        assert fa.status == ForceStatus.BAD_FORCE and "finite" in fa.text
        assert math.isnan(fa.utilization) and math.isnan(fa.force_margin) and np.all(np.isnan(fa.applied_force))
    fa = an.analyse(WFSResult(status=Status.GH_INFEASIBLE), [1.0, 0.0, 0.0])
    assert fa.status == ForceStatus.NO_CAPACITY and "gh_infeasible" in fa.text
    assert math.isnan(fa.utilization) and np.allclose(fa.applied_force, [1.0, 0.0, 0.0])


def test_zero_force(cycles):
    res = cycles["disloc+comp"][0].result
    fa = ForceAnalyzer().analyse(res, np.zeros(3))
    assert fa.ok, fa.text
    assert fa.utilization == 0.0
    assert fa.force_margin == pytest.approx(float(np.min(res.offsets)))
    _check_tensions(fa, res, np.zeros(3))


def test_warm_start_follows_a_motion(arm):
    """Along a slow motion the warm start (the previous active set, verified, else OSQP from its
    last iterate) gives the tensions a cold OSQP and HiGHS give, mostly without ADMM iterations."""
    eng = CapacityEngine(arm, WFSOptions(constraints="disloc+comp", tol=0.5))
    warm, methods, iters_warm, iters_cold = ForceAnalyzer(), [], [], []
    F = np.array([5.0, -3.0, 8.0])
    for k in range(12):
        res = eng.compute(np.full(7, 0.005 * k)).result
        a = warm.analyse(res, F)
        cold = ForceAnalyzer()
        b = cold.analyse(res, F)
        assert a.ok and b.ok, (a.text, b.text)
        assert b.solver == "osqp"
        assert np.allclose(a.tensions, b.tensions, atol=1e-4 * np.max(res.lp.ub))
        methods.append(a.solver)
        iters_warm.append(warm.osqp.last_iterations)
        iters_cold.append(cold.osqp.last_iterations)
    assert methods[0] == "osqp" and methods.count("active set") >= 6, methods
    assert sum(iters_warm[1:]) < sum(iters_cold[1:])


def test_a_wrong_active_set_is_never_accepted(cycles):
    """The previous active set is used only when the KKT conditions hold: a changed force that
    moves the optimum to other active constraints goes to OSQP and still gives the optimum."""
    res = cycles["disloc+comp"][2].result
    an = ForceAnalyzer()
    rng = np.random.default_rng(5)
    for _ in range(15):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        F = rng.uniform(0.05, 0.95) * res.capacity(u) * u
        a = an.analyse(res, F)
        ref = ForceAnalyzer().analyse(res, F)  # cold: OSQP
        assert a.ok and ref.ok, (a.text, ref.text)
        assert np.allclose(a.tensions, ref.tensions, atol=1e-4 * np.max(res.lp.ub)), a.solver


def test_osqp_least_norm_detects_infeasibility():
    qp = OsqpLeastNorm()
    A = np.array([[1.0, 1.0]])
    sol = qp.solve(A, [3.0], [3.0], [0.0, 0.0], [1.0, 1.0])
    assert sol.status == QPStatus.INFEASIBLE
    sol = qp.solve(A, [1.0], [1.0], [0.0, 0.0], [1.0, 1.0])
    assert sol.ok and np.allclose(sol.x, [0.5, 0.5], atol=1e-6)
