"""The plausibility guard of an ArmState (wfs_ros/models/guard.py): findings are repaired by its
rules and listed, never passed on silently; MyoArm's and the exact OpenSim backend's states
carry no non-physical entry at the paper's postures."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from tests.helpers.synthetic_arm import synthetic_state
from wfs_ros.conventions import COORDINATES, PAPER_POSTURES_DEG
from wfs_ros.models.base import ModelError
from wfs_ros.models.guard import StateLimits, cjrf_kinds, guard_state


def _limits(state, bound=0.2):
    m = state.n_muscles
    return StateLimits(
        moment_arm=np.full((m, 7), bound),
        length=np.tile([0.05, 0.5], (m, 1)),
        cjrf_kind=cjrf_kinds(state.C_JRF[None]),
    )


def _state():
    s = synthetic_state(seed=1)
    return replace(s, lengths=np.full(s.n_muscles, 0.2))


def test_a_physical_state_passes_unchanged():
    s = _state()
    assert guard_state(s, _limits(s)) is s


def test_a_moment_arm_beyond_its_bound_or_nan_leaves_the_muscle_out():
    s = _state()
    lim = _limits(s, bound=float(np.abs(s.L).max()) + 1e-3)
    L = s.L.copy()
    L[2, 3] = -2.49  # the jump's slope, m/rad
    L[5, 0] = np.nan
    g = guard_state(replace(s, L=L), lim)
    assert len(g.guard_issues) == 2
    assert g.guard_issues[0].startswith(f"{s.muscles[2]}: moment arm about {COORDINATES[3]} -2490 mm/rad")
    assert "left out" in g.guard_issues[0] and s.muscles[5] in g.guard_issues[1]
    for i in (2, 5):
        assert np.all(g.L[i] == 0) and np.all(g.C_JRF[:, i] == 0) and g.t_max[i] == 0 and g.t_min[i] == 0
    keep = [i for i in range(s.n_muscles) if i not in (2, 5)]
    np.testing.assert_array_equal(g.L[keep], s.L[keep])
    np.testing.assert_array_equal(g.t_max[keep], s.t_max[keep])


def test_a_length_outside_its_range_leaves_the_muscle_out():
    s = _state()
    lengths = s.lengths.copy()
    lengths[0], lengths[1] = 8.7, np.nan  # a metre-long failed wrap, a NaN path
    g = guard_state(replace(s, lengths=lengths), _limits(s))
    assert [t.split(":")[0] for t in g.guard_issues] == [s.muscles[0], s.muscles[1]]
    assert "length 8700 mm outside [50, 500] mm" in g.guard_issues[0]
    assert g.t_max[0] == 0 and g.t_max[1] == 0


def test_c_jrf_columns_are_renormalised_or_the_muscle_left_out():
    s = _state()
    n = np.linalg.norm(s.C_JRF, axis=0)
    s = replace(s, C_JRF=np.where(n > 0, s.C_JRF / np.where(n > 0, n, 1.0), 0.0))
    lim = _limits(s)
    unit = np.flatnonzero(lim.cjrf_kind == 1)
    zero = np.flatnonzero(lim.cjrf_kind == 0)
    assert unit.size >= 2 and zero.size >= 1
    C = s.C_JRF.copy()
    C[:, unit[0]] *= 1.05  # interpolation defect: renormalised
    C[:, unit[1]] *= 2.9  # a path crossing the GH joint three times: left out
    C[:, zero[0]] = [0.0, 0.3, 0.0]  # a muscle that does not cross the GH joint pulls on it
    g = guard_state(replace(s, C_JRF=C), lim)
    assert len(g.guard_issues) == 3
    np.testing.assert_allclose(g.C_JRF[:, unit[0]], s.C_JRF[:, unit[0]], atol=1e-12)
    assert g.t_max[unit[0]] == s.t_max[unit[0]]
    assert g.t_max[unit[1]] == 0 and g.t_max[zero[0]] == 0
    assert any("renormalised" in t for t in g.guard_issues)


def test_non_finite_kinematics_are_an_error():
    s = _state()
    J = s.J.copy()
    J[0, 0] = np.nan
    with pytest.raises(ModelError, match="non-finite J"):
        guard_state(replace(s, J=J), _limits(s))


def test_limits_are_checked():
    with pytest.raises(ValueError):
        StateLimits(moment_arm=np.zeros((2, 7)), length=np.tile([0.1, 0.2], (2, 1)), cjrf_kind=np.ones(2, int))
    with pytest.raises(ValueError):
        StateLimits(moment_arm=np.ones((2, 7)), length=np.tile([0.1, 0.2], (3, 1)), cjrf_kind=np.ones(2, int))


def test_myoarm_states_are_physical(myoarm):
    lim = myoarm.state_limits()
    rng = np.random.default_rng(11)
    qs = [np.radians(p) for p in PAPER_POSTURES_DEG.values()]
    qs += list(rng.uniform(myoarm.ranges[:, 0], myoarm.ranges[:, 1], (200, 7)))
    for q in qs:
        s = myoarm.state(q)
        assert s.guard_issues == ()
        assert np.all(np.abs(s.L) <= lim.moment_arm)
        assert s.lengths.shape == (50,) and np.all(np.isfinite(s.lengths))


@pytest.mark.slow
def test_opensim_states_at_the_paper_postures_are_physical_and_a_failed_wrap_is_repaired(osim_path):
    pytest.importorskip("opensim")
    from wfs_ros.models.opensim_model import OpenSimArmModel

    m = OpenSimArmModel(osim_path)
    lim = m.state_limits()
    # the bounds are geometric: the largest moment arms of MoBL-ARMS are a few cm
    assert 0.01 < lim.moment_arm.max() < 0.6
    for name, deg in PAPER_POSTURES_DEG.items():
        s = m.state(np.radians(deg))
        assert s.guard_issues == (), name
        assert np.all(np.abs(s.L) <= lim.moment_arm), name
        # EDCM at neutral wrist: OpenSim's path is on another wrapping branch, its derivative is sound
        i = m.muscles.index("EDCM")
        assert 0.01 < s.L[i, COORDINATES.index("flexion")] < 0.04
    # a posture where OpenSim's TMIN wrap fails (27 m/rad): left out, reported
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        s = m.state(np.radians([-42.0, 57.6, 78.0, 65.9, 1.1, -1.7, -68.0]))
    i = m.muscles.index("TMIN")
    assert any(t.startswith("TMIN: moment arm") for t in s.guard_issues)
    assert s.t_max[i] == 0 and np.all(s.L[i] == 0)
    assert np.all(np.abs(s.L) <= lim.moment_arm)


def test_wfs_matrices_warns_of_a_repaired_entry(myoarm, monkeypatch, capsys):
    import json

    from wfs_ros.apps import cli

    i = 43  # EDCM in MoBL-ARMS' order
    name = myoarm.muscles[i]

    class Broken:  # MyoArm whose EDCM flexion moment arm is a jump's slope
        ranges = myoarm.ranges

        def check_q(self, q):
            return myoarm.check_q(q)

        def state(self, q):
            s = myoarm.state(q)
            L = s.L.copy()
            L[i, COORDINATES.index("flexion")] = -2.49
            return guard_state(replace(s, L=L), myoarm.state_limits())

    monkeypatch.setattr(cli, "_load", lambda args: Broken())
    assert (
        cli.main(["matrices", "--model", "myoarm", "--posture-deg", "10", "20", "0", "70", "0", "0", "0", "--json"])
        == 0
    )
    out = capsys.readouterr()
    assert f"warning: non-physical model entry repaired: {name}: moment arm about flexion -2490 mm/rad" in out.err
    js = json.loads(out.out)
    assert js["guard_issues"] and np.all(np.asarray(js["L"])[i] == 0) and js["t_max"][i] == 0
