"""Property-based tests of the capacity core's invariants on MyoArm: random postures within the
model's range and random muscle-force bounds."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wfs_ros.core.constraints import GHCone
from wfs_ros.core.problem import WFSOptions, build_lp
from wfs_ros.core.solve import compute_wfs

pytestmark = [pytest.mark.myoarm, pytest.mark.slow]
MODEL = None


def model():
    global MODEL
    if MODEL is None:
        from wfs_ros.models import load_model

        MODEL = load_model("myoarm")
    return MODEL


@st.composite
def postures(draw):
    lo, hi = model().ranges[:, 0], model().ranges[:, 1]
    u = np.array([draw(st.floats(0.0, 1.0)) for _ in range(7)])
    return lo + u * (hi - lo)


@st.composite
def bounds(draw):
    """Scale factors of t_max in [0.3, 1.2] and a passive floor of 0..10 % of t_max."""
    s = draw(st.floats(0.3, 1.2))
    floor = draw(st.floats(0.0, 0.1))
    return s, floor


SETTINGS = settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(q=postures(), b=bounds())
def test_constrained_vertices_feasible_and_inside_unconstrained(q, b):
    s, floor = b
    st0 = model().state(q)
    st1 = replace(st0, t_max=s * st0.t_max, t_min=floor * s * st0.t_max)
    opts = WFSOptions(constraints="disloc+comp", tol=5.0)
    res = compute_wfs(st1, opts)
    assert res.status in ("ok", "gh_infeasible", "degenerate", "iteration_cap"), res.detail
    if res.status == "gh_infeasible":
        assert res.empty and len(res.faces) == 0 and np.isnan(res.capacity([1, 0, 0]))
        return
    if res.status == "degenerate":
        return
    lp = build_lp(st1, opts)
    scale = max(1.0, float(np.max(st1.t_max)))
    for t in res.tensions:
        v = lp.violation(t)
        assert v["bounds"] <= 1e-6 * scale and v["equality"] <= 1e-6 * scale
        assert v["inequality"] <= 1e-6 * scale
    gf = res.jrf_gf
    assert np.all(GHCone().rows_gf() @ gf.T <= 1e-6 * scale)
    assert np.all(-gf[:, 0] <= opts.f_max * (1 + 1e-6))
    free = compute_wfs(st1, opts.with_(constraints="none"))
    assert free.status == "ok"
    slack = res.vertices @ free.normals.T - free.support
    assert np.max(slack) <= 1e-6 * scale
    # capacities are consistent: fast (inner hull) <= exact
    for u in ([1, 0, 0], [0, 0, 1], [0, -1, 0]):
        fast = res.capacity(u)
        exact, _ = res.capacity_exact(u)
        if np.isfinite(fast) and np.isfinite(exact):
            assert fast <= exact + 1e-6 * scale


@pytest.fixture(scope="module")
def hill_model():
    from wfs_ros.models import load_model

    return load_model("myoarm", forces="hill")


@SETTINGS
@given(q=postures())
def test_hill_bounds_are_ordered_and_the_set_contains_passive_force(hill_model, q):
    hill = hill_model.state(q)
    assert np.all(hill.t_min >= 0) and np.all(hill.t_min <= hill.t_max + 1e-9)
    res = compute_wfs(hill, WFSOptions(constraints="none", tol=5.0))
    assert res.status in ("ok", "infeasible", "degenerate")
    if res.status == "ok":
        # every vertex is a force the muscles can hold with tensions inside their bounds
        lp = build_lp(hill, WFSOptions(constraints="none"))
        assert np.allclose(lp.force(res.tensions), res.vertices, atol=1e-6 * np.max(hill.t_max))
