"""OpenSim backend (MoBL-ARMS reference model): matrices against independent computations.

Skipped cleanly when the .osim file is absent (see conftest.osim_path) or opensim is missing.
"""

from __future__ import annotations

import numpy as np
import pytest

osim = pytest.importorskip("opensim")

from wfs_ros.conventions import COORDINATES, PAPER_POSTURES_DEG
from wfs_ros.models import load_model
from wfs_ros.models.base import R_WORLD_FROM_OSIM, ModelError
from wfs_ros.models.opensim_model import OpenSimArmModel

pytestmark = pytest.mark.slow  # loads MoBL-ARMS in OpenSim

osim.Logger.setLevelString("error")

PAPER = {k: np.radians(v) for k, v in PAPER_POSTURES_DEG.items()}
#: MoBL-ARMS bodies outboard of the GH joint (phantoms scapphant/humphant/humphant1 included)
EXPECTED_DISTAL = {"scapphant", "humphant", "humphant1", "humerus", "ulna", "radius", "proximal_row", "hand"}


@pytest.fixture(scope="module")
def model(osim_path):
    return OpenSimArmModel(osim_path)


@pytest.fixture(scope="module")
def postures(model):
    # random postures in a functional box (degrees: EL, SE, SR, EF, PS, DEV, FLEX); beyond it,
    # e.g. elevation > 120 deg, MoBL-ARMS' wrapped paths (TMIN, LAT3, TMAJ) become irregular
    rng = np.random.default_rng(20240611)
    lo = np.radians([-30, 20, -60, 20, -60, -5, -40])
    hi = np.radians([90, 110, 60, 120, 60, 15, 40])
    rand = {f"random{i}": rng.uniform(lo, hi) for i in range(3)}
    return {**PAPER, **rand}


@pytest.fixture(scope="module")
def states(model, postures):
    return {k: model.state(q) for k, q in postures.items()}


@pytest.fixture(scope="module")
def checker(osim_path):
    """A second, independent OpenSim model used to check the backend."""
    m = osim.Model(str(osim_path))
    m.set_assembly_accuracy(1e-13)
    s = m.initSystem()
    return m, s


def _vec(v, n=None):
    n = v.size() if n is None else n
    return np.array([v.get(i) for i in range(n)])


def _set_speeds(m, s, names, u):
    cs = m.getCoordinateSet()
    for name, v in zip(names, u):
        cs.get(name).setSpeedValue(s, float(v))
    m.realizeVelocity(s)


def _set_full(m, s, names, qf):
    cs = m.getCoordinateSet()
    for name, v in zip(names, qf):
        cs.get(name).setValue(s, float(v), False)
    m.realizePosition(s)


# --------------------------------------------------------------------------- basics
def test_attributes(model, osim_path):
    assert model.name == osim_path.stem
    assert model.coordinates == COORDINATES
    assert len(model.muscles) == 50 and len(set(model.muscles)) == 50
    assert model.ranges.shape == (7, 2)
    assert np.all(model.ranges[:, 0] < model.ranges[:, 1])
    np.testing.assert_allclose(np.degrees(model.ranges[1]), [0.0, 180.0], atol=1e-6)  # shoulder_elv
    assert model.gh_joint_name == "unrothum"
    assert model.scapula_body == "scapula"
    assert set(model.distal_bodies) == EXPECTED_DISTAL
    assert model.hand_body == "hand"


def test_load_model_dispatch(osim_path):
    m = load_model(str(osim_path), forces="hill")
    assert isinstance(m, OpenSimArmModel) and m.forces == "hill"


def test_state_shapes_and_frame(model, states):
    for st in states.values():
        assert st.J.shape == (3, 7) and st.L.shape == (50, 7) and st.C_JRF.shape == (3, 50)
        assert st.muscles == model.muscles and st.model_name == model.name
        assert set(st.skeleton) == {"thorax", "sc", "gh", "elbow", "wrist", "hand"}
        np.testing.assert_allclose(st.skeleton["sc"], 0.0, atol=1e-15)
        np.testing.assert_allclose(st.skeleton["gh"], st.gh_center)
        np.testing.assert_allclose(st.skeleton["hand"], st.hand)
        for a in (st.J, st.L, st.C_JRF, st.t_min, st.t_max, st.tau_bias, st.hand):
            assert np.all(np.isfinite(a))
    # right arm hanging down: GH right of and the hand below the sternoclavicular joint (REP-103)
    st = model.state([0, 0, 0, 0, 0, 0, 0])
    assert st.gh_center[1] < -0.1  # right = -y
    assert st.hand[2] < st.gh_center[2] - 0.5  # arm length > 0.5 m, hanging along -z
    # paper posture 3 (90 deg elevation in the plane elv_angle=0, i.e. abduction): hand level with GH
    st3 = states["posture3"]
    assert abs(np.degrees(np.arcsin((st3.skeleton["elbow"] - st3.gh_center)[2] / 0.29))) < 25


# ------------------------------------------------------------------- couplers and G
def test_couplers_exact_vs_assembly(model, checker, postures):
    """full_q satisfies every constraint, and matches OpenSim's own assembly solver."""
    m, s = checker
    cs = m.getCoordinateSet()
    names = model.full_coordinates
    for q in postures.values():
        qf = model.full_q(q)
        _set_full(m, s, names, qf)
        assert np.abs(_vec(s.getQErr())).max() < 1e-12
        # assemble from wrong dependent values with the 7 independent coordinates locked
        for k, name in enumerate(names):
            c = cs.get(name)
            c.setLocked(s, False)
            c.setValue(s, float(qf[k]) + (0.0 if name in COORDINATES else 0.05), False)
        for name in COORDINATES:
            cs.get(name).setLocked(s, True)
        m.assemble(s)
        got = np.array([cs.get(n).getValue(s) for n in names])
        for name in COORDINATES:
            cs.get(name).setLocked(s, False)
        np.testing.assert_allclose(got, qf, atol=1e-9)


def test_G_vs_fd_and_velocity_constraints(model, checker, postures):
    m, s = checker
    names = model.full_coordinates
    h = 1e-6
    for q in postures.values():
        G = model.coupling_jacobian(q)
        assert G.shape == (len(names), 7)
        fd = np.column_stack([(model.full_q(q + h * e) - model.full_q(q - h * e)) / (2 * h) for e in np.eye(7)])
        np.testing.assert_allclose(G, fd, atol=1e-7)
        _set_full(m, s, names, model.full_q(q))
        for j in range(7):
            _set_speeds(m, s, names, G[:, j])
            assert np.abs(_vec(s.getUErr())).max() < 1e-10


# ----------------------------------------------------------------------------- L, J
def test_L_vs_one_sided_fd(model, postures, states):
    """dl/dq against forward and backward differences with another step (h = 2e-3).

    OpenSim's wrapped path lengths carry ~1e-8 m of noise and, rarely, micrometre jumps
    (LAT1 near posture 2); a jump spoils at most one of the two one-sided estimates, so each
    entry must match the forward or the backward estimate (or their mean, at a kink of the
    length function such as BIC at pro_sup = 0 where the slope changes by 5e-4 m/rad), and
    both where they agree.  The tolerance (1e-4 m/rad = 0.1 mm of moment arm) is set by that
    noise; real errors (e.g. couplers not followed, see test_L_follows_couplers) are
    of mm order.
    """
    h = 2e-3
    lo, hi = model.ranges[:, 0], model.ranges[:, 1]
    tol = 1e-4
    for key, q in postures.items():
        model.length_jacobian(q)
        flagged = np.zeros((50, 7), dtype=bool)  # entries the model itself reports as irregular
        for mu, c in model.last_unreliable:
            flagged[model.muscles.index(mu), COORDINATES.index(c)] = True
        assert flagged.sum() <= 4, (key, model.last_unreliable)
        if key in PAPER:
            assert not flagged.any(), (key, model.last_unreliable)
        l0 = model.muscle_lengths(q)
        fwd = np.full((50, 7), np.nan)
        bwd = np.full((50, 7), np.nan)
        for j, e in enumerate(np.eye(7)):
            if q[j] + 2 * h <= hi[j]:
                fwd[:, j] = (-3 * l0 + 4 * model.muscle_lengths(q + h * e) - model.muscle_lengths(q + 2 * h * e)) / (
                    2 * h
                )
            if q[j] - 2 * h >= lo[j]:
                bwd[:, j] = (3 * l0 - 4 * model.muscle_lengths(q - h * e) + model.muscle_lengths(q - 2 * h * e)) / (
                    2 * h
                )
        L = states[key].L
        ok_f = np.abs(L - fwd) <= tol
        ok_b = np.abs(L - bwd) <= tol
        ok_m = np.abs(L - 0.5 * (fwd + bwd)) <= tol  # at a kink: the mean of both sides
        ok = ok_f | ok_b | ok_m
        assert np.all(ok[~flagged]), (key, np.argwhere(~ok & ~flagged))
        agree = (np.abs(fwd - bwd) <= tol) & ~flagged
        assert np.all((ok_f & ok_b)[agree]), key
        assert agree.sum() >= 0.97 * np.isfinite(fwd - bwd).sum(), key  # jumps/kinks are rare
    assert np.abs(states["posture2"].L).max() > 0.02  # moment arms of cm order


def test_L_follows_couplers(model, osim_path, postures, states):
    """Moving only the independent coordinate (girdle frozen) gives a different L column."""
    m = osim.Model(str(osim_path))
    s = m.initSystem()
    names = model.full_coordinates
    q = postures["posture2"]
    j = COORDINATES.index("shoulder_elv")
    h = 1e-3
    out = []
    for sign in (1, -1):
        qf = model.full_q(q)
        qf[names.index("shoulder_elv")] += sign * h  # couplers NOT followed
        _set_full(m, s, names, qf)
        out.append(np.array([mu.getLength(s) for mu in m.getMuscles()]))
    naive = (out[0] - out[1]) / (2 * h)
    # scapulothoracic rhythm changes the shoulder moment arms by several mm
    assert np.abs(naive - states["posture2"].L[:, j]).max() > 2e-3


def test_J_vs_station_velocity(model, checker, postures, states):
    """Hand Jacobian against Simbody's station velocity with u = G e_j (no finite differences)."""
    m, s = checker
    names = model.full_coordinates
    body = m.getBodySet().get(model.hand_body)
    pt = osim.Vec3(*model.hand_point.tolist())
    for key, q in postures.items():
        G = model.coupling_jacobian(q)
        _set_full(m, s, names, model.full_q(q))
        J = np.zeros((3, 7))
        for j in range(7):
            _set_speeds(m, s, names, G[:, j])
            J[:, j] = R_WORLD_FROM_OSIM @ _vec(body.findStationVelocityInGround(s, pt), 3)
        np.testing.assert_allclose(states[key].J, J, atol=1e-8, err_msg=key)


def test_J_vs_fd_of_hand(model, postures, states):
    h = 1e-4
    for key, q in postures.items():
        fd = np.column_stack(
            [(model.hand_position(q + h * e) - model.hand_position(q - h * e)) / (2 * h) for e in np.eye(7)]
        )
        np.testing.assert_allclose(states[key].J, fd, atol=1e-7, err_msg=key)


# --------------------------------------------------------------------------- tau_b
def test_tau_bias_vs_inverse_dynamics(model, checker, postures, states):
    """tau_b = G^T tau_ID(udot=0, u=0, gravity only): the torque muscles must supply."""
    m, s = checker
    names = model.full_coordinates
    fs = m.getForceSet()
    for k in range(fs.getSize()):
        fs.get(k).setAppliesForce(s, False)
    try:
        solver = osim.InverseDynamicsSolver(m)
        # generalized-speed index of each coordinate (the solver returns mobility order)
        perm = []
        for n in names:
            _set_speeds(m, s, names, [1.0 if x == n else 0.0 for x in names])
            perm.append(int(np.flatnonzero(_vec(s.getU()))[0]))
        for key, q in postures.items():
            _set_full(m, s, names, model.full_q(q))
            _set_speeds(m, s, names, np.zeros(len(names)))
            tau_mb = _vec(solver.solve(s, osim.Vector(s.getNU(), 0.0)))
            tau_full = tau_mb[perm]
            expect = model.coupling_jacobian(q).T @ tau_full
            np.testing.assert_allclose(states[key].tau_bias, expect, atol=2e-6, err_msg=key)
    finally:
        for k in range(fs.getSize()):
            fs.get(k).setAppliesForce(s, True)
    # sign: holding the arm abducted needs a positive (elevating) shoulder_elv torque
    assert states["posture2"].tau_bias[1] > 1.0


# --------------------------------------------------------------------------- C_JRF
def _crossing(model, checker):
    m, _ = checker
    out = []
    for name in model.muscles:
        ps = m.getMuscles().get(name).getGeometryPath().getPathPointSet()
        bodies = {ps.get(i).getParentFrame().findBaseFrame().getName() for i in range(ps.getSize())}
        out.append(bool(bodies & EXPECTED_DISTAL) and bool(bodies - EXPECTED_DISTAL))
    return np.array(out)


def test_c_jrf_structure(model, checker, states):
    crossing = _crossing(model, checker)
    names = np.array(model.muscles)
    assert {"DELT1", "SUPSP", "INFSP", "SUBSC", "TMIN", "PECM1", "LAT1", "BIClong", "TRIlong"} <= set(names[crossing])
    assert {"BRA", "TRIlat", "ECRL", "FDPM"} <= set(names[~crossing])
    for key, st in states.items():
        norms = np.linalg.norm(st.C_JRF, axis=0)
        np.testing.assert_allclose(norms[~crossing], 0.0, atol=1e-12, err_msg=key)
        np.testing.assert_allclose(norms[crossing], 1.0, atol=1e-9, err_msg=key)


def test_c_jrf_supraspinatus_compresses_glenoid(states):
    """Rotator cuff pulls the humeral head into the fossa: F_H/S along -x_GF (compression)."""
    for key in PAPER:
        st = states[key]
        i = st.muscles.index("SUPSP")
        f_gf = st.R_0_GF.T @ st.C_JRF[:, i]
        assert f_gf[0] < -0.2, (key, f_gf)


@pytest.mark.parametrize("key", ["posture1", "posture2", "posture3", "random0"])
def test_c_jrf_paths_vs_joint_reactions(model, postures, states, key):
    C = model.c_jrf_via_reactions(postures[key])
    np.testing.assert_allclose(states[key].C_JRF, C, atol=1e-8)


# --------------------------------------------------------------------------- R_0_GF
def test_glenoid_frame(model, postures, states):
    for key, st in states.items():
        R = st.R_0_GF
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        lm = model.landmarks_world(postures[key])
        centre = np.mean([lm[k] for k in ("gf1", "gf2", "gf3")], axis=0)
        assert (st.gh_center - centre) @ R[:, 0] > 0.01  # x_GF: fossa -> humeral head
        assert R[2, 1] > 0.0 or key.startswith("random")  # y_GF cranial in the paper postures
        # the frame is fixed in the scapula
        Rs = model.scapula_rotation(postures[key])
        R_in_scap = Rs.T @ R
        ref = model.scapula_rotation(postures["posture1"]).T @ states["posture1"].R_0_GF
        np.testing.assert_allclose(R_in_scap, ref, atol=1e-12)


# --------------------------------------------------------------------------- forces
def test_constant_forces(model, states):
    for st in states.values():
        np.testing.assert_array_equal(st.t_min, 0.0)
        np.testing.assert_array_equal(st.t_max, model.max_isometric_force)
    assert np.all(model.max_isometric_force > 0)


def test_hill_forces(osim_path, postures):
    mh = OpenSimArmModel(osim_path, forces="hill")
    fmax = mh.max_isometric_force
    m = osim.Model(str(osim_path))
    m.initSystem()
    mus = osim.Millard2012EquilibriumMuscle.safeDownCast(m.getMuscles().get("PECM1"))
    assert mus.get_ignore_tendon_compliance()  # the rigid-tendon muscle of MoBL-ARMS
    i = mh.muscles.index("PECM1")
    for key in PAPER:
        q = postures[key]
        st = mh.state(q)
        assert np.all(st.t_min >= 0) and np.all(st.t_max >= st.t_min)
        assert np.all(st.t_max - st.t_min <= fmax * (1 + 1e-9))  # active part <= F_max
        assert np.median(st.t_max / fmax) > 0.5
        # independent rigid-tendon computation for PECM1 from its own curves
        lmt = mh.muscle_lengths(q)[i]
        lopt, lts = mus.get_optimal_fiber_length(), mus.get_tendon_slack_length()
        h = lopt * np.sin(mus.get_pennation_angle_at_optimal())
        lm = np.hypot(h, lmt - lts)
        cosa = (lmt - lts) / lm
        fal = mus.getActiveForceLengthCurve().calcValue(lm / lopt)
        fpe = mus.getFiberForceLengthCurve().calcValue(lm / lopt)
        assert st.t_max[i] == pytest.approx(fmax[i] * (fal + fpe) * cosa, rel=1e-6)
        assert st.t_min[i] == pytest.approx(fmax[i] * fpe * cosa, rel=1e-6, abs=1e-6)


# --------------------------------------------------------------------------- options
def test_hand_point_option(osim_path, model):
    q = PAPER["posture2"]
    origin = OpenSimArmModel(osim_path, hand_point=[0.0, 0.0, 0.0])
    other = OpenSimArmModel(osim_path, hand_point=("hand", [0.0, -0.1, 0.0]))
    # both points lie on the hand body; at zero wrist angles the hand frame is thorax-aligned
    # with the forearm, so the two differ by the hand-frame vector (0, -0.1, 0) rotated
    d = other.hand_position(q) - origin.hand_position(q)
    assert np.linalg.norm(d) == pytest.approx(0.1, abs=1e-12)
    # the hand point is rigidly attached: its distance to the wrist joint is posture independent
    for p in PAPER.values():
        st = model.state(p)
        assert np.linalg.norm(st.hand - st.skeleton["wrist"]) == pytest.approx(
            np.linalg.norm(model.state(PAPER["posture1"]).hand - model.state(PAPER["posture1"]).skeleton["wrist"]),
            abs=1e-12,
        )


# ---------------------------------------------------------------------------- errors
def test_errors(tmp_path, osim_path, model):
    with pytest.raises(ModelError, match="not found"):
        OpenSimArmModel(tmp_path / "missing.osim")
    with pytest.raises(ModelError, match="not found"):
        load_model(str(tmp_path / "missing.osim"))
    txt = tmp_path / "model.txt"
    txt.write_text("x")
    with pytest.raises(ModelError, match=r"\.osim"):
        OpenSimArmModel(txt)
    garbage = tmp_path / "garbage.osim"
    garbage.write_text("this is not an OpenSim model")
    with pytest.raises(ModelError, match="cannot load"):
        OpenSimArmModel(garbage)
    with pytest.raises(ModelError, match="force model"):
        OpenSimArmModel(osim_path, forces="linear")
    with pytest.raises(ModelError, match="hand_point"):
        OpenSimArmModel(osim_path, hand_point=[1.0, 2.0])
    with pytest.raises(ModelError, match="hand_point body"):
        OpenSimArmModel(osim_path, hand_point=("finger", [0, 0, 0]))
    with pytest.raises(ModelError, match="landmark"):
        OpenSimArmModel(osim_path, landmarks={"gf1": [0, 0, 0], "gf2": [0, 0, 0], "gf3": [0, 0, 0]})
    with pytest.raises(ModelError, match="expected 7"):
        model.state([0.0] * 6)
    with pytest.raises(ModelError, match="outside"):
        model.state([0.0, -0.5, 0, 0, 0, 0, 0])  # shoulder_elv below 0


def test_model_without_arm_coordinates(tmp_path):
    m = osim.Model()
    b = osim.Body("link", 1.0, osim.Vec3(0), osim.Inertia(0.1))
    j = osim.PinJoint("pin", m.getGround(), osim.Vec3(0), osim.Vec3(0), b, osim.Vec3(0), osim.Vec3(0))
    j.upd_coordinates(0).setName("theta")
    m.addBody(b)
    m.addJoint(j)
    m.finalizeConnections()
    p = tmp_path / "pendulum.osim"
    m.printToXML(str(p))
    with pytest.raises(ModelError, match="missing independent coordinates"):
        OpenSimArmModel(p)
