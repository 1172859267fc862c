"""The machine-readable CLI contract: JSON output of ``wfs matrices`` / ``wfs capacity``, one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

pytestmark = pytest.mark.slow  # each call loads MyoArm in a new process

P1 = ["10", "20", "0", "70", "0", "0", "0"]


def wfs(*args):
    return subprocess.run(
        [sys.executable, "-m", "wfs_ros.apps.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_matrices_json_contract():
    r = wfs("matrices", "--model", "myoarm", "--posture-deg", *P1, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in (
        "coordinates",
        "muscles",
        "J",
        "L",
        "t_min",
        "t_max",
        "C_JRF",
        "R_0_GF",
        "gh_center",
        "hand",
        "tau_bias",
    ):
        assert key in out, key
    assert np.shape(out["J"]) == (3, 7) and np.shape(out["L"]) == (50, 7) and np.shape(out["C_JRF"]) == (3, 50)
    assert out["muscles"][0] == "DELT1" and out["muscles"][-1] == "APL"
    R = np.array(out["R_0_GF"])
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-9)
    # SI units: the hand is well under a metre from the sternoclavicular origin
    assert 0.3 < np.linalg.norm(out["hand"]) < 1.0
    # radians inside: same matrices as the Python API at the same posture
    from wfs_ros.models import load_model

    st = load_model("myoarm").state(np.radians([float(x) for x in P1]))
    assert np.allclose(out["L"], st.L) and np.allclose(out["J"], st.J)


def test_capacity_json_contract():
    r = wfs(
        "capacity",
        "--model",
        "myoarm",
        "--posture-deg",
        "0",
        "70",
        "-30",
        "90",
        "0",
        "0",
        "0",
        "--constraints",
        "disloc+comp",
        "--tol",
        "2",
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in (
        "vertices",
        "faces",
        "normals",
        "offsets",
        "tensions",
        "jrf_world",
        "jrf_gf",
        "named_capacity",
        "tol_reached",
        "lp_count",
        "time_s",
        "status",
    ):
        assert key in out, key
    assert out["status"] == "ok" and out["tol_reached"] <= 2.0
    V = np.array(out["vertices"])
    assert V.shape[1] == 3 and np.array(out["tensions"]).shape == (len(V), 50)
    assert set(out["named_capacity"]) == {"front", "back", "up", "down", "left", "right"}


def test_capacity_left_side_is_the_mirror():
    """``--side left``: the right arm mirrored through the sagittal plane; left and right swap."""
    args = ["capacity", "--model", "myoarm", "--posture-deg", *P1, "--tol", "1", "--json"]
    right, left = (json.loads(wfs(*args, "--side", side).stdout) for side in ("right", "left"))
    assert right["side"] == "right" and left["side"] == "left" and left["status"] == "ok"
    swap = {"left": "right", "right": "left"}
    for name, cap in right["named_capacity"].items():
        assert left["named_capacity"][swap.get(name, name)] == pytest.approx(cap, rel=0.01, abs=1.0), name
    # identical glenoid-frame loads of mirrored forces: the largest compression is the same
    assert min(np.array(left["jrf_gf"])[:, 0]) == pytest.approx(min(np.array(right["jrf_gf"])[:, 0]), rel=0.02)


@pytest.mark.parametrize(
    "args,needle",
    [
        (["matrices", "--model", "/no/such/model.osim", "--posture-deg", *P1], "not found"),
        (["matrices", "--model", "mystery", "--posture-deg", *P1], "unknown model"),
        (["matrices", "--model", "myoarm", "--posture-deg", "10", "20", "0"], "7 angles"),
        (["matrices", "--model", "myoarm", "--posture-deg", "10", "20", "0", "70", "0", "0", "300"], "outside"),
        (["capacity", "--model", "myoarm", "--posture-deg", *P1, "--constraints", "all"], "invalid choice"),
        (["capacity", "--model", "myoarm", "--posture-deg", *P1, "--tol", "-1"], "tol"),
        (["capacity", "--model", "myoarm", "--posture-deg", *P1, "--side", "middle"], "invalid choice"),
        (["matrices", "--model", "myoarm", "--surrogate", "--posture-deg", *P1], "needs an .osim"),
        (["matrices", "--model", "/no/such/model.osim", "--surrogate", "--posture-deg", *P1], "not found"),
        (["surrogate", "build", "/no/such/model.osim"], "not found"),
        (["study", "--out", "/tmp/x", "--model", "myoarm", "--surrogate"], "--surrogate needs"),
    ],
)
def test_errors_are_one_line_exit_2(args, needle):
    r = wfs(*args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and "HiGHS" not in ln and "THIRD_PARTY" not in ln]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
