"""The left arm as the mirrored right arm (wfs_ros.models.mirror), on the synthetic arm."""

from __future__ import annotations

import numpy as np
import pytest

from wfs_ros.conventions import NAMED_DIRECTIONS
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.problem import WFSOptions
from wfs_ros.models.mirror import MIRROR_Y, MirroredArmModel, for_side, mirror_points, mirror_vectors

SWAP = {"front": "front", "back": "back", "up": "up", "down": "down", "left": "right", "right": "left"}


def test_mirror_helpers():
    v = np.array([[1.0, 2.0, 3.0], [-4.0, -5.0, 6.0]])
    np.testing.assert_array_equal(mirror_vectors(v), [[1.0, -2.0, 3.0], [-4.0, 5.0, 6.0]])
    np.testing.assert_array_equal(mirror_points(v, plane_y=1.0), [[1.0, 0.0, 3.0], [-4.0, 7.0, 6.0]])
    np.testing.assert_array_equal(mirror_points(mirror_points(v, 0.3), 0.3), v)
    assert v[0, 1] == 2.0  # inputs untouched


def test_mirrored_state(arm):
    left = MirroredArmModel(arm, plane_y=0.1)
    q = np.full(7, 0.2)
    r, s = arm.state(q), left.state(q)
    np.testing.assert_allclose(s.J, MIRROR_Y @ r.J)
    np.testing.assert_allclose(s.C_JRF, MIRROR_Y @ r.C_JRF)
    np.testing.assert_allclose(s.L, r.L)
    np.testing.assert_allclose(s.hand, r.hand * [1, -1, 1] + [0, 0.2, 0])
    # glenoid-frame quantities are the same: R^T C is unchanged
    np.testing.assert_allclose(s.R_0_GF.T @ s.C_JRF, r.R_0_GF.T @ r.C_JRF, atol=1e-12)
    assert left.ranges.shape == arm.ranges.shape and "left" in left.name
    assert for_side(arm, "right") is arm and isinstance(for_side(arm, "left"), MirroredArmModel)
    with pytest.raises(ValueError, match="side must be one of"):
        for_side(arm, "middle")


@pytest.mark.parametrize("constraints", ["none", "disloc+comp"])
def test_mirrored_capacities_swap_left_and_right(arm, arm_postures, constraints):
    opts = WFSOptions(constraints=constraints, tol=0.5)
    right = CapacityEngine(arm, opts, warm=False)
    left = CapacityEngine(MirroredArmModel(arm), opts, warm=False)
    for q in arm_postures:
        a, b = right.compute(q), left.compute(q)
        assert a.result.ok and b.result.ok
        for name, cap in a.named.items():
            assert b.named[SWAP[name]] == pytest.approx(cap, rel=0.02, abs=opts.tol), name
        # every vertex of the mirrored polytope lies inside the mirror of the right one (within tol)
        n, d = a.result.normals, a.result.offsets
        assert np.max(mirror_vectors(b.result.vertices) @ n.T - d) <= opts.tol + 1e-6
        u = NAMED_DIRECTIONS["front"] + 0.3 * NAMED_DIRECTIONS["left"]
        assert b.result.capacity(u * [1, -1, 1]) == pytest.approx(a.result.capacity(u), rel=0.02, abs=opts.tol)
