"""The compiled kernels take the StandardForm as one argument without recompiling per call."""

from __future__ import annotations

import numpy as np
from numba.core.registry import CPUDispatcher

from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.kernels import bounds, hull, points, simplex
from wfs_ros.core.problem import WFSOptions
from wfs_ros.core.solve import compute_wfs
from wfs_ros.core.standard_form import StandardForm


def _signatures() -> dict[str, int]:
    out = {}
    for mod in (bounds, hull, points, simplex):
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher):
                out[f"{mod.__name__}.{name}"] = len(obj.signatures)
    return out


def _workload(arm, qs):
    for mode in ("none", "disloc+comp"):
        eng = CapacityEngine(arm, WFSOptions(constraints=mode))
        for q in qs:
            assert eng.compute(q).result.status == "ok"
        assert compute_wfs(arm.state(qs[-1]), WFSOptions(constraints=mode)).status == "ok"


def test_no_recompilation_across_postures_modes_and_runs(arm):
    _workload(arm, np.linspace(0.0, 0.2, 6)[:, None] * np.ones(7))
    before = _signatures()
    assert before["wfs_ros.core.kernels.simplex.solve_batch"] >= 1
    assert before["wfs_ros.core.kernels.bounds.face_bounds"] >= 1
    _workload(arm, np.linspace(-0.3, 0.1, 6)[:, None] * np.linspace(0.5, 1.0, 7))
    assert _signatures() == before


def test_standard_form_arrays_are_contiguous_float64(arm):
    from wfs_ros.core.problem import build_lp
    from wfs_ros.core.standard_form import standard_form

    for mode in ("none", "disloc", "disloc+comp"):
        sf = standard_form(build_lp(arm.state(np.zeros(7)), WFSOptions(constraints=mode)))
        assert isinstance(sf, StandardForm)
        for name, v in sf._asdict().items():
            if isinstance(v, np.ndarray):
                assert v.dtype == np.float64 and v.flags.c_contiguous and v.flags.writeable, name
        r, m = sf.rows.shape
        assert sf.z_lo.shape == sf.z_hi.shape == (m + r,) and sf.rhs.shape == (r,)
        assert np.all(sf.z_lo[m : m + sf.n_eq] == sf.z_hi[m : m + sf.n_eq])
        assert np.all(np.isneginf(sf.z_lo[m + sf.n_eq :]))


def test_basis_factorisation_is_the_inverse_of_the_basis_matrix():
    """The block factorisation (only the tight rows' tension block is inverted) gives the
    inverse of the full basis matrix [A, -I][:, basic], for any number of basic tensions; a
    singular block is reported."""
    rng = np.random.default_rng(7)
    r, m = 9, 20
    rows = rng.normal(size=(r, m))
    work, inv = np.empty((r, r)), np.empty((r, r))
    full = np.hstack([rows, -np.eye(r)])
    for s in (0, 1, 4, r):
        for _ in range(5):
            tens = rng.choice(m, s, replace=False)
            acts = m + rng.choice(r, r - s, replace=False)
            basic = rng.permutation(np.concatenate([tens, acts])).astype(np.int64)
            assert simplex._factor(rows, basic, inv, work)
            np.testing.assert_allclose(inv @ full[:, basic], np.eye(r), atol=1e-9)
    basic = np.concatenate([[0, 0], m + np.arange(2, r)]).astype(np.int64)  # a repeated column
    assert not simplex._factor(rows, basic, inv, work)
