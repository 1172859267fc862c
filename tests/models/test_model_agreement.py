"""MyoArm (MuJoCo) and MoBL-ARMS (OpenSim) backends describe the same skeleton.

At the paper's Table 1 postures: hand relative to the GH centre within 1 mm, scapula
orientation (glenoid frame R_0_GF, built from the same scapula-frame landmarks) within 0.1 deg,
and the shoulder/elbow columns of the hand Jacobian within 1 mm/rad.  Measured (see
docs/model_comparison.md): 0.003 mm and 0.0002 deg.  The wrist columns are not compared: the
two models' wrist joints differ (MyoArm's deviation axis has the opposite sense).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("opensim")
pytest.importorskip("mujoco")
pytest.importorskip("myo_sim")

from wfs_ros.conventions import PAPER_POSTURES_DEG
from wfs_ros.models import load_model

pytestmark = [pytest.mark.myoarm, pytest.mark.slow]  # and MoBL-ARMS (marked opensim by its fixture)


@pytest.fixture(scope="module")
def pair(osim_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_model(str(osim_path)), load_model("myoarm")


@pytest.fixture(scope="module")
def states(pair):
    mo, mm = pair
    post = {k: np.radians(v) for k, v in PAPER_POSTURES_DEG.items()}
    return {k: (mo.state(q), mm.state(q)) for k, q in post.items()}


def _angle_deg(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


@pytest.mark.parametrize("key", list(PAPER_POSTURES_DEG))
def test_skeleton_agrees(states, key):
    so, sm = states[key]
    d_hand = np.linalg.norm((so.hand - so.gh_center) - (sm.hand - sm.gh_center))
    assert d_hand <= 1e-3, f"{key}: hand-GH differs by {d_hand * 1e3:.3f} mm"
    for name in ("elbow", "wrist"):
        d = np.linalg.norm((so.skeleton[name] - so.gh_center) - (sm.skeleton[name] - sm.gh_center))
        assert d <= 1e-3, f"{key}: {name}-GH differs by {d * 1e3:.3f} mm"
    d_gh = np.linalg.norm(so.gh_center - sm.gh_center)
    assert d_gh <= 1e-3, f"{key}: GH centre (from the SC joint) differs by {d_gh * 1e3:.3f} mm"
    ang = _angle_deg(so.R_0_GF, sm.R_0_GF)
    assert ang <= 0.1, f"{key}: scapula / glenoid frame orientation differs by {ang:.4f} deg"
    dJ = np.abs(so.J[:, :5] - sm.J[:, :5]).max()
    assert dJ <= 1e-3, f"{key}: shoulder/elbow/forearm Jacobian columns differ by {dJ * 1e3:.3f} mm/rad"


def test_same_muscles_in_same_order(pair):
    mo, mm = pair
    digit = {"L": "5", "R": "4", "M": "3", "I": "2"}
    for a, b in zip(mo.muscles, mm.muscles, strict=True):
        assert a == b or (a[:3] in ("FDS", "FDP", "EDC") and b == a[:3] + digit[a[3]]), (a, b)
