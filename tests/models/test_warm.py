"""Warm-started ICHM along the bundled recording (MyoArm) keeps the cold run's guarantee."""

from __future__ import annotations

import numpy as np
import pytest

from wfs_ros.bags import bundled_recording
from wfs_ros.bags.bag import read_joint_states
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.exact import support_lp
from wfs_ros.core.problem import WFSOptions, build_lp
from wfs_ros.core.solve import compute_wfs


@pytest.fixture(scope="module")
def motion():
    recs = read_joint_states(bundled_recording())
    return np.array([r.positions for r in recs])


pytestmark = [pytest.mark.myoarm, pytest.mark.slow]


@pytest.fixture(scope="module")
def model(myoarm):
    return myoarm


@pytest.mark.parametrize("stride", [1, 4])  # human speed and 4x faster
@pytest.mark.parametrize("mode", ["none", "disloc+comp"])
def test_warm_polytopes_within_tol_of_exact_and_cold(model, motion, stride, mode):
    opts = WFSOptions(constraints=mode, tol=1.0)
    eng = CapacityEngine(model, opts)
    rng = np.random.default_rng(5)
    # a stretch of the recording that includes a transition between postures
    qs = motion[380 : 380 + 60 * stride : stride]
    n_warm = n_kept = 0
    for i, q in enumerate(qs):
        cyc = eng.compute(q)
        res = cyc.result
        assert res.status == "ok", res.detail
        assert res.tol_reached <= opts.tol
        n_warm += res.warm
        n_kept += "previous triangulation kept" in res.detail
        if i % 10 != 9:
            continue
        lp = build_lp(cyc.state, opts)
        cold = compute_wfs(cyc.state, opts)
        # kept and repaired triangulations do not accumulate vertices from cycle to cycle
        assert len(res.vertices) <= 1.5 * len(cold.vertices) + 10
        dirs = rng.normal(size=(25, 3))
        for c in dirs / np.linalg.norm(dirs, axis=1)[:, None]:
            exact, _ = support_lp(lp, c)
            warm_s = res.support_value(c)
            assert warm_s <= exact + 1e-6 * abs(exact) + 1e-9
            assert exact - warm_s <= opts.tol + 1e-9
            assert abs(warm_s - cold.support_value(c)) <= opts.tol + 1e-9
        # the outer bound of the warm run also holds
        assert np.all(res.support >= res.offsets - 1e-9)
    assert n_warm >= len(qs) - 2  # cold only at the start (and on a large jump)
    if stride == 1:  # at human speed most cycles repair the previous triangulation (measured ~3/4)
        assert n_kept >= 0.4 * n_warm, (n_kept, n_warm)


def test_large_jump_starts_cold(model, motion):
    eng = CapacityEngine(model, WFSOptions(), max_jump=0.15)
    eng.compute(motion[0])
    assert eng.compute(motion[1]).result.warm
    far = np.radians([0.0, 90.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    assert not eng.compute(far).result.warm


def test_status_change_resets_warm_start(model, motion):
    """An empty set in between: the cycle after it starts cold, in both stages."""
    from dataclasses import replace

    class Switchable:
        """The model, or (``hot``) the model whose passive tensions exceed what the GH joint bears."""

        ranges = model.ranges

        def __init__(self):
            self.hot = False

        def state(self, q):
            s = model.state(q)
            return replace(s, t_min=0.9 * s.t_max) if self.hot else s

    arm = Switchable()
    eng = CapacityEngine(arm, WFSOptions(constraints="disloc+comp", f_max=1500.0))
    assert eng.compute(motion[0]).result.status == "ok"
    arm.hot = True
    bad = eng.compute(motion[1])
    assert bad.status in ("gh_infeasible", "infeasible") and np.all(np.isnan(bad.capacities))
    assert bad.result.status in ("gh_infeasible", "infeasible") and bad.result.empty
    arm.hot = False
    good = eng.compute(motion[2])
    assert good.result.status == "ok" and not good.result.warm
    assert good.ok and np.all(np.isfinite(list(good.named.values())))


def test_cold_cycles_do_not_depend_on_history(model, motion):
    """A cold cycle gives the same polytope whatever the engine computed before."""
    a = CapacityEngine(model, WFSOptions(), warm=False)
    b = CapacityEngine(model, WFSOptions(), warm=False)
    for q in motion[:400:40]:
        b.compute(q)
    ra, rb = a.compute(motion[1500]).result, b.compute(motion[1500]).result
    assert np.array_equal(ra.vertices, rb.vertices) and np.array_equal(ra.faces, rb.faces)
