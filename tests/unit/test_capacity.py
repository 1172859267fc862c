"""``wfs_ros.capacity``: the capacity along any direction from an answer's face planes, against
the exact LP (``wfs_ros.core.exact.ray_lp``) at the same posture.  No rclpy: the helper reads
any object with ``status`` and ``face_planes``, as the message has them."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from wfs_ros.capacity import capacities_along, capacity_along, face_planes, has_capacity
from wfs_ros.conventions import Status


def _answer(res, status=Status.OK):
    planes = np.hstack([res.normals, res.offsets[:, None]]).reshape(-1)
    return SimpleNamespace(status=status.code, face_planes=planes.tolist())


@pytest.fixture(scope="module")
def computed(arm, arm_postures):
    """Two answers of the synthetic arm (tests/unit/conftest.py) and their LPs."""
    from wfs_ros.core.engine import CapacityEngine
    from wfs_ros.core.problem import WFSOptions, build_lp

    eng = CapacityEngine(arm, WFSOptions(tol=1.0), warm=False)
    out = []
    for q in arm_postures[1:]:
        cyc = eng.compute(q)
        assert cyc.result.ok
        out.append((cyc, build_lp(cyc.state, eng.options)))
    return out


def test_capacity_along_is_the_exact_lp_within_the_reached_tolerance(computed):
    from wfs_ros.core.exact import ray_lp

    rng = np.random.default_rng(7)
    U = rng.normal(size=(12, 3))
    U = np.vstack([np.eye(3), -np.eye(3), U / np.linalg.norm(U, axis=1)[:, None]])
    for cyc, lp in computed:
        res = cyc.result
        msg = _answer(res)
        N, d = face_planes(msg)
        assert np.isfinite(res.tol_reached) and res.tol_reached <= res.tol
        for u in U:
            lam = capacity_along(msg, 3.0 * u)  # any length
            exact, t = ray_lp(lp, u)
            assert t is not None and math.isfinite(exact) and math.isfinite(lam)
            assert lam <= exact + 1e-6  # the inner polytope: a lower bound
            # the ray leaves through face k; the exact support along n_k is at most tol_reached above
            k = int(np.argmin(np.where(N @ u > 1e-12, d / np.maximum(N @ u, 1e-300), np.inf)))
            assert exact - lam <= res.tol_reached / float(N[k] @ u) + 1e-6
            assert lam == pytest.approx(res.capacity(u), rel=1e-12, abs=1e-9)  # the core's own ray


def test_capacities_along_many_and_origin(computed):
    cyc, _ = computed[0]
    msg = _answer(cyc.result)
    U = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    np.testing.assert_allclose(capacities_along(msg, U), cyc.result.capacities(U), rtol=1e-12)
    # from an applied force F0 inside the set: the remaining reserve along u
    F0 = 0.3 * cyc.result.centre()
    u = np.array([0.0, 0.0, 1.0])
    lam = capacity_along(msg, u, origin=F0)
    N, d = face_planes(msg)
    assert lam > 0 and np.max(N @ (F0 + lam * u) - d) == pytest.approx(0.0, abs=1e-6)
    assert math.isnan(capacity_along(msg, u, origin=[1e5, 0.0, 0.0]))  # outside the set


def test_no_capacity_without_a_polytope(computed):
    cyc, _ = computed[0]
    for status in (Status.SUPERSEDED, Status.INPUT_REJECTED, Status.GH_INFEASIBLE, Status.SOLVER_FAILURE):
        msg = _answer(cyc.result, status)
        assert not has_capacity(msg) and math.isnan(capacity_along(msg, [1.0, 0.0, 0.0]))
    empty = SimpleNamespace(status=Status.SUPERSEDED.code, face_planes=[])
    assert math.isnan(capacity_along(empty, [0.0, 1.0, 0.0]))
    assert has_capacity(_answer(cyc.result, Status.INPUT_CLAMPED))
    with pytest.raises(ValueError):
        capacity_along(_answer(cyc.result), [0.0, 0.0, 0.0])
    with pytest.raises(ValueError):
        face_planes(SimpleNamespace(status=0, face_planes=[1.0, 2.0, 3.0]))


def test_helper_imports_without_rclpy_or_the_core():
    code = (
        "import sys, wfs_ros.capacity; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'scipy', 'numba') or m.startswith('wfs_ros.core')]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
