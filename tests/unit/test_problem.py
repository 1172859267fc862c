"""LP data of a posture: the kernel basis of J (and its Procrustes alignment), the GH rows."""

from __future__ import annotations

import numpy as np
import pytest

from wfs_ros.core.problem import WFSOptions, build_lp, null_space_basis


def _random_rotation(k, rng):
    Q, R = np.linalg.qr(rng.normal(size=(k, k)))
    return Q * np.sign(np.diag(R))


@pytest.mark.parametrize("seed", range(5))
def test_procrustes_basis_spans_the_kernel_and_is_closest_to_the_previous(seed):
    rng = np.random.default_rng(seed)
    J0 = rng.normal(size=(3, 7))
    prev, _, _ = null_space_basis(J0)
    J = J0 + 0.05 * rng.normal(size=(3, 7))  # the next posture's Jacobian
    plain, JTpinv, r = null_space_basis(J)
    V, JTpinv2, r2 = null_space_basis(J, previous=prev)
    assert r == r2 == 3 and V.shape == (7, 4)
    assert np.allclose(V.T @ V, np.eye(4), atol=1e-12)  # orthonormal
    assert np.allclose(J @ V, 0.0, atol=1e-12)  # in the kernel ...
    assert np.allclose(V @ V.T, plain @ plain.T, atol=1e-12)  # ... and spanning it
    assert np.allclose(JTpinv2, JTpinv) and np.allclose(JTpinv @ J.T, np.eye(3), atol=1e-12)
    # closest to the previous basis among all orthonormal bases of the kernel (plain Q)
    best = np.linalg.norm(V - prev)
    assert best < np.linalg.norm(plain - prev) + 1e-12
    for _ in range(200):
        other = plain @ _random_rotation(4, rng)
        assert best <= np.linalg.norm(other - prev) + 1e-12
    # the closed form of orthogonal Procrustes: V = plain W Z^T with plain^T prev = W S Z^T
    W, _, Zt = np.linalg.svd(plain.T @ prev)
    assert np.allclose(V, plain @ W @ Zt, atol=1e-10)


def test_previous_basis_of_another_size_is_ignored():
    rng = np.random.default_rng(9)
    J = rng.normal(size=(3, 7))
    V, _, _ = null_space_basis(J, previous=np.eye(7)[:, :3])
    plain, _, _ = null_space_basis(J)
    assert np.array_equal(V, plain)


def test_lp_rows_of_the_synthetic_arm(arm):
    st = arm.state(np.full(7, 0.1))
    for mode, rows in (("none", 0), ("disloc", 16), ("disloc+comp", 17)):
        lp = build_lp(st, WFSOptions(constraints=mode))
        assert lp.G.shape == (rows, 16) and lp.h.shape == (rows,)
        assert lp.A_eq.shape == (4, 16) and lp.rank == 3
        assert len(lp.limit_names) == rows
    # force map: J^T F = -L^T t for t in the equality set (here: t from the kernel of A_eq)
    lp = build_lp(st, WFSOptions())
    _, _, Vt = np.linalg.svd(lp.A_eq)
    t = Vt[4:].T @ np.random.default_rng(0).normal(size=12)
    assert np.allclose(st.J.T @ lp.force(t), -st.L.T @ t, atol=1e-9 * np.abs(st.L.T @ t).max())


def test_bad_options_are_refused():
    for kw in (
        {"constraints": "foo"},
        {"sides": 2},
        {"f_max": -1.0},
        {"tol": 0.0},
        {"ratio_cc": 0.0},
        {"polygon": "round"},
    ):
        with pytest.raises(ValueError):
            WFSOptions(**kw)
