"""MyoArm backend: matrices against finite differences of the MuJoCo model itself."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from wfs_ros.conventions import PAPER_POSTURES_DEG
from wfs_ros.models import ModelError, load_model
from wfs_ros.models.base import glenoid_frame
from wfs_ros.models.landmarks import derive_myoarm_landmarks, load_landmarks
from wfs_ros.models.myoarm import MyoArmModel

pytestmark = [pytest.mark.myoarm, pytest.mark.slow]

H = 1e-6


@pytest.fixture(scope="module")
def model(myoarm) -> MyoArmModel:
    return myoarm


@pytest.fixture(scope="module")
def hill() -> MyoArmModel:
    return load_model("myoarm", forces="hill")


def postures(model, n_random=10, seed=1):
    out = [np.radians(p) for p in PAPER_POSTURES_DEG.values()]
    rng = np.random.default_rng(seed)
    lo, hi = model.ranges.T
    margin = 1e-4  # keep central differences inside the range
    out += [rng.uniform(lo + margin, hi - margin) for _ in range(n_random)]
    return out


def central_diff(fun, q, h=H):
    cols = []
    for k in range(q.size):
        e = np.zeros_like(q)
        e[k] = h
        cols.append((np.asarray(fun(q + e)) - np.asarray(fun(q - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def test_names_and_ranges(model):
    assert model.name == "myoarm"
    assert len(model.muscles) == 50
    assert model.muscles[0] == "DELT1" and model.muscles[-1] == "APL"
    assert {"SUPSP", "INFSP", "SUBSC", "TMIN", "PECM1", "BIClong", "TRIlong"} <= set(model.muscles)
    assert model.ranges.shape == (7, 2)
    assert np.all(model.ranges[:, 0] < model.ranges[:, 1])
    m = model.mj_model
    for k, c in enumerate(model.coordinates):
        np.testing.assert_allclose(model.ranges[k], m.joint(c + "_r").range)
    # every paper posture is valid
    for p in PAPER_POSTURES_DEG.values():
        model.check_q(np.radians(p))


def test_check_q_rejects(model):
    q = np.radians(PAPER_POSTURES_DEG["posture1"])
    with pytest.raises(ModelError):
        model.state(q[:6])
    with pytest.raises(ModelError):
        model.state(np.append(q, 0.0))
    bad = q.copy()
    bad[2] = np.nan
    with pytest.raises(ModelError):
        model.state(bad)
    bad = q.copy()
    bad[3] = model.ranges[3, 1] + 0.1
    with pytest.raises(ModelError, match="elbow_flexion"):
        model.state(bad)


def test_G_matches_constraints_and_finite_differences(model):
    m = model.mj_model
    for q in postures(model):
        qf, G = model.coupling.full(q)
        # the model's own equality constraints hold (joint polynomial, qpos0 = 0)
        for e in range(m.neq):
            c = m.eq_data[e][:5]
            x = qf[m.jnt_qposadr[m.eq_obj2id[e]]]
            y = qf[m.jnt_qposadr[m.eq_obj1id[e]]]
            assert y == pytest.approx(np.polyval(c[::-1], x), abs=1e-12)
        Gfd = central_diff(model.q_full, q)
        np.testing.assert_allclose(G, Gfd, atol=1e-8)
        assert np.all(G[18:] == 0.0)  # fingers/thumb locked
        assert np.all(qf[18:] == 0.0)


def test_L_and_J_match_finite_differences(model):
    for q in postures(model):
        s = model.state(q)
        Lfd = central_diff(model.muscle_lengths_shipped, q)
        np.testing.assert_allclose(s.L, Lfd, atol=1e-7)
        Jfd = central_diff(model.hand_position, q)
        np.testing.assert_allclose(s.J, Jfd, atol=1e-7)
        # the state's hand is the shipped model's hand point
        np.testing.assert_allclose(s.hand, model.hand_position(q), atol=1e-12)
        assert s.L.shape == (50, 7) and s.J.shape == (3, 7)


def test_slide_model_has_identical_kinematics(model):
    m, d = model.mj_model, model.mj_data
    m2, d2 = model.mj_model_slide, model.mj_data_slide
    assert m2.nq == m.nq + 3
    for q in postures(model, n_random=5):
        l1 = model.muscle_lengths_shipped(q)
        l2 = model.muscle_lengths(q)
        np.testing.assert_allclose(l1, l2, atol=1e-12)
        for b in range(m.nbody):
            b2 = m2.body(m.body(b).name).id
            np.testing.assert_allclose(d.xpos[b], d2.xpos[b2], atol=1e-12)
            np.testing.assert_allclose(d.xmat[b], d2.xmat[b2], atol=1e-12)
        # joint address map
        np.testing.assert_array_equal(d.qpos, d2.qpos[model.qpos_map])


def _crossing_muscles(model):
    """Muscles whose path has elements both on the humerus-and-distal chain and proximal."""
    m = model.mj_model
    hum = m.body("humphant_r").id

    def distal(body):
        while body > 0:
            if body == hum:
                return True
            body = m.body_parentid[body]
        return False

    out = []
    for i in range(50):
        t = m.actuator_trnid[i, 0]
        sides = set()
        for w in range(m.tendon_adr[t], m.tendon_adr[t] + m.tendon_num[t]):
            if m.wrap_type[w] == mujoco.mjtWrap.mjWRAP_SITE:
                sides.add(distal(m.site_bodyid[m.wrap_objid[w]]))
            elif m.wrap_type[w] in (mujoco.mjtWrap.mjWRAP_SPHERE, mujoco.mjtWrap.mjWRAP_CYLINDER):
                sides.add(distal(m.geom_bodyid[m.wrap_objid[w]]))
        out.append(sides == {True, False})
    return np.array(out)


def test_C_JRF_columns(model):
    crossing = _crossing_muscles(model)
    names = np.array(model.muscles)
    assert set(names[crossing]) >= {"DELT1", "SUPSP", "INFSP", "SUBSC", "TMIN", "BIClong", "TRIlong"}
    assert not crossing[model.muscles.index("BRA")]
    for q in postures(model):
        s = model.state(q)
        norms = np.linalg.norm(s.C_JRF, axis=0)
        # one path segment crosses the GH joint: a unit pull gives a unit force on the humerus
        np.testing.assert_allclose(norms[crossing], 1.0, atol=1e-6)
        np.testing.assert_allclose(norms[~crossing], 0.0, atol=1e-9)


def test_C_JRF_matches_slide_finite_differences(model):
    d2 = model.mj_data_slide
    for q in postures(model, n_random=4):
        s = model.state(q)
        axes = model.to_model_world(d2.xaxis[model.slide_jids] + model.origin_mj)  # rotated axes
        Cfd = np.zeros((3, 50))
        for k in range(3):
            e = np.zeros(3)
            e[k] = H
            dl = (model.muscle_lengths_shipped(q, e) - model.muscle_lengths_shipped(q, -e)) / (2 * H)
            Cfd += np.outer(axes[k], -dl)  # force on the humerus chain = -dl/dx per newton
        np.testing.assert_allclose(s.C_JRF, Cfd, atol=1e-6)


def test_rotator_cuff_compresses_glenoid(model):
    """Sign chain of C_JRF and R_0_GF: rotator-cuff pull presses the head into the fossa,
    i.e. a negative x_GF component of F_H/S (compression negative, as the paper)."""
    for q in postures(model):
        s = model.state(q)
        gf = s.R_0_GF.T @ s.C_JRF
        for name in ("INFSP", "SUBSC", "TMIN"):
            assert gf[0, model.muscles.index(name)] < -0.2, (name, q)
    # SUPSP compresses with the arm low; at high elevation its last scapular via point lies
    # above the head and its line of action turns superior (MyoArm/MoBL path geometry).
    s = model.state(np.radians(PAPER_POSTURES_DEG["posture1"]))
    gf = s.R_0_GF.T @ s.C_JRF
    assert gf[0, model.muscles.index("SUPSP")] < -0.2


def test_glenoid_frame(model):
    lm = model.landmarks
    for q in postures(model):
        s = model.state(q)
        R = s.R_0_GF
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        # same as eq. gh_frame applied to the landmarks moved to the world
        d2 = model.mj_data_slide
        b = model.mj_model_slide.body("scapula_r").id
        pts = [model.to_model_world(d2.xpos[b] + d2.xmat[b].reshape(3, 3) @ lm[k]) for k in ("gf1", "gf2", "gf3")]
        np.testing.assert_allclose(R, glenoid_frame(*pts), atol=1e-12)
        centroid = np.mean(pts, axis=0)
        assert R[:, 0] @ (s.gh_center - centroid) > 0.02  # x_GF: fossa -> humeral head
    s1 = model.state(np.radians(PAPER_POSTURES_DEG["posture1"]))
    assert s1.R_0_GF[2, 1] > 0.9  # y_GF cranial
    assert s1.R_0_GF[1, 0] < -0.5  # x_GF points to the subject's right (lateral)


def test_landmarks_file_matches_derivation(model):
    lm = load_landmarks()
    der = derive_myoarm_landmarks(model.mj_model)
    for k in ("gf1", "gf2", "gf3"):
        np.testing.assert_allclose(lm[k], der[k], atol=1e-6)


def test_load_landmarks_errors(tmp_path, monkeypatch):
    with pytest.raises(ModelError):
        load_landmarks(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("landmarks:\n  gf1: [0, 0, 0]\n  gf2: [1, 0]\n  gf3: [0, 1, 0]\n")
    with pytest.raises(ModelError, match="gf2"):
        load_landmarks(bad)
    bad.write_text("landmarks: [1, 2, 3]\n")
    with pytest.raises(ModelError):
        load_landmarks(bad)
    bad.write_text("gf1: [0, 0, 0]\ngf2: [1, 0, 0]\ngf3: [2, 0, 0]\n")
    with pytest.raises(ModelError, match="collinear"):
        load_landmarks(bad)
    good = tmp_path / "good.yaml"
    good.write_text("gf1: [0, 0.01, 0]\ngf2: [0.01, 0.01, 0]\ngf3: [0, -0.01, 0]\n")
    monkeypatch.setenv("WFS_GLENOID_LANDMARKS", str(good))
    np.testing.assert_allclose(load_landmarks()["gf2"], [0.01, 0.01, 0])
    monkeypatch.setenv("WFS_GLENOID_LANDMARKS", str(tmp_path / "nope.yaml"))
    with pytest.raises(ModelError):
        load_landmarks()


def test_force_bounds(model, hill):
    m = model.mj_model
    f0 = m.actuator_gainprm[:50, 2]
    for q in postures(model, n_random=5):
        s = model.state(q)
        np.testing.assert_array_equal(s.t_min, 0.0)
        np.testing.assert_allclose(s.t_max, f0)
        h = hill.state(q)
        assert np.all(h.t_min >= 0.0) and np.all(h.t_min <= h.t_max)
        assert np.any(np.abs(h.t_max - s.t_max) > 1.0)
        assert np.sum(h.t_max > 0) >= 40
        # MuJoCo's own muscle curves, evaluated directly (active uses gainprm, passive biasprm)
        m2, d2 = hill.mj_model_slide, hill.mj_data_slide
        for a in range(50):
            ln = d2.actuator_length[a]
            lr = m2.actuator_lengthrange[a].copy()
            gain = mujoco.mju_muscleGain(ln, 0.0, lr, m2.actuator_acc0[a], m2.actuator_gainprm[a][:9].copy())
            bias = mujoco.mju_muscleBias(ln, lr, m2.actuator_acc0[a], m2.actuator_biasprm[a][:9].copy())
            assert h.t_min[a] == pytest.approx(-bias, abs=1e-9)
            assert h.t_max[a] == pytest.approx(-(gain + bias), abs=1e-9)


def test_tau_bias_is_gravity_gradient(model):
    """tau_b = G^T qfrc_bias (qvel = 0) = dU/dq, U = potential energy of all moving bodies."""
    m, d = model.mj_model, model.mj_data
    gvec = m.opt.gravity

    def potential(q):
        d.qpos[:] = model.q_full(q)
        mujoco.mj_kinematics(m, d)
        return -np.sum(m.body_mass[:, None] * d.xipos * gvec)

    for q in postures(model, n_random=4):
        s = model.state(q)
        grad = central_diff(potential, q)
        np.testing.assert_allclose(s.tau_bias, grad, atol=1e-6)
    s = model.state(np.radians(PAPER_POSTURES_DEG["posture1"]))
    assert s.tau_bias[1] > 0  # gravity pulls the arm down: holding it needs elevation torque


def test_hand_point_options(model):
    q = np.radians(PAPER_POSTURES_DEG["posture2"])
    s = model.state(q)
    off = model.mj_model.body("3proxph_r").pos.copy()  # 3proxph_r origin in thirdmc_r
    for hp in (off, ("thirdmc_r", off), {"body": "thirdmc_r", "offset": off}, "3proxph_r"):
        s2 = MyoArmModel(hand_point=hp).state(q)
        np.testing.assert_allclose(s2.hand, s.hand, atol=1e-12)
        np.testing.assert_allclose(s2.J, s.J, atol=1e-12)
    with pytest.raises(ModelError):
        MyoArmModel(hand_point="no_such_body")


def test_skeleton_and_json(model):
    s = model.state(np.radians(PAPER_POSTURES_DEG["posture3"]))
    assert set(s.skeleton) == {"thorax", "sc", "gh", "elbow", "wrist", "hand"}
    np.testing.assert_allclose(s.skeleton["sc"], 0.0, atol=1e-12)
    np.testing.assert_allclose(s.skeleton["gh"], s.gh_center)
    # right shoulder lies to the right (-y) of the right SC joint, the thorax origin to its left
    assert s.gh_center[1] < -0.1 and s.skeleton["thorax"][1] > 0
    upper = np.linalg.norm(s.skeleton["elbow"] - s.gh_center)
    assert 0.25 < upper < 0.35
    js = s.to_json_dict()
    assert js["model"] == "myoarm" and len(js["muscles"]) == 50
