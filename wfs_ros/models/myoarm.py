"""MyoArm (MuJoCo, myo-sim) arm-model backend: the embedded default model of wfs_ros.

MyoArm is a MuJoCo port of MoBL-ARMS: the same 7 independent coordinates, the shoulder girdle
driven by ``shoulder_elv`` through joint equality constraints (``eq_type`` = joint polynomial),
and the same 50 muscles (the first 50 actuators, DELT1 ... APL).  See docs/frames.md for every
frame and sign convention.

Implementation notes
--------------------
* Two compiled models come from the same MjSpec: ``mj_model`` (the model as shipped) and
  ``mj_model_slide`` in which three slide joints ``gh_slide_x/y/z`` are appended to body
  ``scapphant_r`` (after its three ``unrothum`` hinges).  They translate the whole
  humerus-and-distal chain at the GH centre relative to the scapula; at zero displacement the
  kinematics are identical (checked in tests).  ``state()`` evaluates only the slide model
  (one pass of mj_kinematics + mj_comPos + mj_tendon), because every quantity of the shipped
  model is available from it with the slide dofs held at 0.
* ``q_full(q)`` and ``G = dq_full/dq`` are built from the model's own joint equality
  constraints: ``q1 - q1_0 = c0 + c1 (q2 - q2_0) + ... + c4 (q2 - q2_0)^4``.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Sequence

import numpy as np

from ..conventions import COORDINATES, N_COORDS, PAPER_POSTURES_DEG
from .base import R_WORLD_FROM_OSIM, ArmModel, ArmState, ModelError
from .guard import NOT_CROSSED, StateLimits, cjrf_kinds, guard_state
from .landmarks import load_landmarks, validate_landmarks

N_MUSCLES = 50
INDEPENDENT_JOINTS = tuple(c + "_r" for c in COORDINATES)
ROOT_BODY = "myoarm_r_root"
SC_JOINT = "sternoclavicular_r2_r"
SCAPULA_BODY = "scapula_r"
GH_JOINT = "elv_angle_r"  # first joint of the humerus chain; its anchor is the GH centre
SLIDE_BODY = "scapphant_r"
SLIDE_JOINTS = ("gh_slide_x", "gh_slide_y", "gh_slide_z")
DEFAULT_HAND_BODY = "3proxph_r"  # its origin is the anchor of mcp3_flexion: centre of MCP3
HAND_REFERENCE_BODY = "thirdmc_r"  # bare 3-vector hand points are given in this body
SKELETON_BODIES = {"thorax": "cervical_spine", "elbow": "ulna_r", "wrist": "lunate_r"}


@contextlib.contextmanager
def _quiet_mujoco():
    """Silence myo-sim's 'Attaching a spec with an empty prefix' warning (Python and MuJoCo's
    C-level handler, which would also append to ./MUJOCO_LOG.TXT)."""
    import mujoco

    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(lambda msg: None)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*empty prefix.*")
            yield
    finally:
        mujoco.set_mju_user_warning(previous)


def load_myoarm_spec():
    """The uncompiled MjSpec of myo-sim's ``myoarm``."""
    try:
        import myo_sim
    except ImportError as exc:  # pragma: no cover - dependency is pinned
        raise ModelError("the MyoArm backend needs the 'myo-sim' package") from exc
    with _quiet_mujoco():
        return myo_sim.load_spec("myoarm")


def load_myoarm_mjmodel():
    """The compiled MyoArm MjModel, exactly as ``myo_sim.load('myoarm')`` (without keyframes)."""
    spec = load_myoarm_spec()
    with _quiet_mujoco():
        return spec.compile()


def add_gh_slide_joints(spec):
    """Append three unlimited, massless-effect slide joints (axes x, y, z of body
    ``scapphant_r``, which is thorax-aligned) to ``scapphant_r``; returns the spec."""
    import mujoco

    body = spec.body(SLIDE_BODY)
    if body is None:
        raise ModelError(f"body {SLIDE_BODY!r} not found in the MyoArm spec")
    for name, axis in zip(SLIDE_JOINTS, np.eye(3)):
        body.add_joint(
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=axis,
            name=name,
            range=[-0.1, 0.1],
            limited=mujoco.mjtLimited.mjLIMITED_FALSE,
            damping=0.0,
            armature=0.0,
            stiffness=0.0,
        )
    return spec


class JointCoupling:
    """q_full(q) and G = dq_full/dq from a model's joint-polynomial equality constraints.

    Joints that are neither independent nor constrained are locked at 0 (fingers, thumb).
    """

    def __init__(self, model, independent: Sequence[str]):
        import mujoco

        self.nq, self.nv = int(model.nq), int(model.nv)
        jid = []
        for name in independent:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ModelError(f"joint {name!r} not found")
            if int(model.jnt_type[j]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ModelError(f"joint {name!r} is not a 1-dof joint")
            jid.append(j)
        self.indep_qadr = np.array([model.jnt_qposadr[j] for j in jid], dtype=int)
        self.indep_dadr = np.array([model.jnt_dofadr[j] for j in jid], dtype=int)
        eqs = []
        for e in range(model.neq):
            if int(model.eq_type[e]) != int(mujoco.mjtEq.mjEQ_JOINT) or not model.eq_active0[e]:
                continue
            j1, j2 = int(model.eq_obj1id[e]), int(model.eq_obj2id[e])
            if j1 in jid:
                raise ModelError(f"independent joint {model.joint(j1).name!r} is constrained")
            eqs.append((j1, j2, np.array(model.eq_data[e][:5], dtype=float)))
        # resolve in dependency order (a dependent may follow another dependent)
        known = set(jid)
        self.levels = []
        pending = eqs
        while pending:
            ready = [x for x in pending if x[1] < 0 or x[1] in known]
            if not ready:
                raise ModelError("cyclic joint equality constraints")
            pending = [x for x in pending if x not in ready]
            known.update(x[0] for x in ready)
            self.levels.append(self._pack(model, ready))
        self.dependent_joints = sorted(known - set(jid))
        self.qpos0 = np.array(model.qpos0, dtype=float)

    @staticmethod
    def _pack(model, eqs):
        dq = np.array([model.jnt_qposadr[a] for a, _, _ in eqs], dtype=int)
        dd = np.array([model.jnt_dofadr[a] for a, _, _ in eqs], dtype=int)
        sq = np.array([model.jnt_qposadr[b] if b >= 0 else 0 for _, b, _ in eqs], dtype=int)
        sd = np.array([model.jnt_dofadr[b] if b >= 0 else 0 for _, b, _ in eqs], dtype=int)
        has_src = np.array([b >= 0 for _, b, _ in eqs])
        coef = np.array([c for _, _, c in eqs])
        coef[~has_src, 1:] = 0.0
        q10 = np.array(model.qpos0[dq], dtype=float)
        q20 = np.where(has_src, np.asarray(model.qpos0)[sq], 0.0)
        return dq, dd, sq, sd, coef, q10, q20

    def full(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(q_full (nq,), G (nv, 7)) at independent coordinates q."""
        qf = np.zeros(self.nq)
        G = np.zeros((self.nv, self.indep_qadr.size))
        qf[self.indep_qadr] = q
        G[self.indep_dadr, np.arange(self.indep_qadr.size)] = 1.0
        for dq, dd, sq, sd, c, q10, q20 in self.levels:
            x = qf[sq] - q20
            qf[dq] = q10 + c[:, 0] + x * (c[:, 1] + x * (c[:, 2] + x * (c[:, 3] + x * c[:, 4])))
            dpoly = c[:, 1] + x * (2 * c[:, 2] + x * (3 * c[:, 3] + x * 4 * c[:, 4]))
            G[dd] = dpoly[:, None] * G[sd]
        return qf, G


def _parse_hand_point(hand_point) -> tuple[str, np.ndarray]:
    if hand_point is None:
        return DEFAULT_HAND_BODY, np.zeros(3)
    if isinstance(hand_point, str):
        return hand_point, np.zeros(3)
    if isinstance(hand_point, dict):
        return str(hand_point.get("body", HAND_REFERENCE_BODY)), np.asarray(
            hand_point.get("offset", (0.0, 0.0, 0.0)), dtype=float
        ).reshape(3)
    if isinstance(hand_point, (tuple, list)) and len(hand_point) == 2 and isinstance(hand_point[0], str):
        return hand_point[0], np.asarray(hand_point[1], dtype=float).reshape(3)
    try:
        off = np.asarray(hand_point, dtype=float).reshape(3)
    except (TypeError, ValueError) as exc:
        raise ModelError(
            "hand_point must be None, a body name, (body, offset), {'body','offset'} or a "
            f"3-vector in {HAND_REFERENCE_BODY}; got {hand_point!r}"
        ) from exc
    return HAND_REFERENCE_BODY, off


class MyoArmModel(ArmModel):
    """MyoArm via MuJoCo.  ``state(q)`` costs ~0.1-0.2 ms (see scripts/benchmarks/bench_matrices.py)."""

    name = "myoarm"

    def __init__(self, forces: str = "constant", hand_point=None, landmarks=None):
        import mujoco

        if forces not in ("constant", "hill"):
            raise ModelError(f"unknown force model {forces!r}; choose 'constant' or 'hill'")
        self.forces = forces
        spec = load_myoarm_spec()
        spec_slide = spec.copy()
        with _quiet_mujoco():
            self.mj_model = spec.compile()
            self.mj_model_slide = add_gh_slide_joints(spec_slide).compile()
        m, m2 = self.mj_model, self.mj_model_slide
        self.mj_data = mujoco.MjData(m)
        self.mj_data_slide = mujoco.MjData(m2)
        if m.nu < N_MUSCLES:
            raise ModelError(f"MyoArm has {m.nu} actuators, expected >= {N_MUSCLES}")
        self._weight_body = SLIDE_BODY  # the humerus-and-distal chain hangs below this body
        for a in range(N_MUSCLES):
            if int(m.actuator_gaintype[a]) != int(mujoco.mjtGain.mjGAIN_MUSCLE) or int(m.actuator_trntype[a]) != int(
                mujoco.mjtTrn.mjTRN_TENDON
            ):
                raise ModelError(f"actuator {m.actuator(a).name!r} is not a tendon muscle")
        self.muscles = tuple(m.actuator(a).name for a in range(N_MUSCLES))
        self.coordinates = COORDINATES

        # --- joint maps between the two models, couplings ---------------------------------
        self.coupling = JointCoupling(m, INDEPENDENT_JOINTS)
        self.coupling_slide = JointCoupling(m2, INDEPENDENT_JOINTS)
        self.qpos_map = np.array(
            [m2.joint(m.joint(j).name).qposadr[0] for j in range(m.njnt)], dtype=int
        )  # qpos address in the slide model of each joint of the shipped model (1-dof joints)
        self.slide_dofs = np.array([m2.joint(n).dofadr[0] for n in SLIDE_JOINTS], dtype=int)
        self.slide_jids = np.array([m2.joint(n).id for n in SLIDE_JOINTS], dtype=int)
        jrange = np.array([m.joint(n).range for n in INDEPENDENT_JOINTS], dtype=float)
        self.ranges = jrange.reshape(N_COORDS, 2)

        # --- frames (posture independent) -------------------------------------------------
        d = self.mj_data
        mujoco.mj_kinematics(m, d)
        root = m.body(ROOT_BODY).id
        self._R_root = np.array(d.xmat[root]).reshape(3, 3)
        #: model world <- MuJoCo world rotation
        self.R_model_from_mj = R_WORLD_FROM_OSIM @ self._R_root.T
        sc = m.joint(SC_JOINT).id
        #: MuJoCo-world position of the right SC joint centre = model-world origin
        self.origin_mj = np.array(d.xanchor[sc], dtype=float)

        # --- muscles: sparse tendon-Jacobian scatter maps, actuator/act addresses ---------
        self._ten = np.array(m2.actuator_trnid[:N_MUSCLES, 0], dtype=int)
        self._gear = np.array(m2.actuator_gear[:N_MUSCLES, 0], dtype=float)
        rows, cols, src = [], [], []
        for i, t in enumerate(self._ten):
            adr, nnz = int(m2.ten_J_rowadr[t]), int(m2.ten_J_rownnz[t])
            rows += [i] * nnz
            cols += list(m2.ten_J_colind[adr : adr + nnz])
            src += list(range(adr, adr + nnz))
        self._Jrows = np.array(rows, dtype=int)
        self._Jcols = np.array(cols, dtype=int)
        self._Jsrc = np.array(src, dtype=int)
        self._Jscale = self._gear[self._Jrows]
        self._actadr = np.array(
            [m2.actuator_actadr[a] + m2.actuator_actnum[a] - 1 for a in range(N_MUSCLES)], dtype=int
        )
        self.f_max_iso = np.array(
            [self._muscle_f0(m, a) for a in range(N_MUSCLES)], dtype=float
        )  # active (gainprm) peak isometric force, N

        # --- hand point, skeleton, landmarks ------------------------------------------------
        hb, self.hand_offset = _parse_hand_point(hand_point)
        self.hand_body = mujoco.mj_name2id(m2, mujoco.mjtObj.mjOBJ_BODY, hb)
        if self.hand_body < 0:
            raise ModelError(f"hand body {hb!r} not found in MyoArm")
        self.hand_body_name = hb
        self._skel_bodies = {k: m2.body(v).id for k, v in SKELETON_BODIES.items()}
        self._scap = m2.body(SCAPULA_BODY).id
        self._gh_jnt = m2.joint(GH_JOINT).id
        self._sc_jnt = m2.joint(SC_JOINT).id
        if landmarks is None or isinstance(landmarks, (str, bytes)) or hasattr(landmarks, "__fspath__"):
            self.landmarks = load_landmarks(landmarks)
        else:
            self.landmarks = validate_landmarks(landmarks, source="landmarks argument")
        from .base import glenoid_frame

        lm = self.landmarks
        #: GF frame in scapula-body coordinates (eq. gh_frame is rotation-equivariant)
        self.R_scap_GF = glenoid_frame(lm["gf1"], lm["gf2"], lm["gf3"])
        self._qfrc = np.zeros(m2.nv)
        self._jacp = np.zeros((3, m2.nv))
        self._limits: StateLimits | None = None

    # ------------------------------------------------------------------------------------
    @staticmethod
    def _muscle_f0(m, a) -> float:
        f0 = float(m.actuator_gainprm[a][2])
        if f0 < 0:  # MuJoCo: force < 0 means F0 = scale / acc0
            f0 = float(m.actuator_gainprm[a][3]) / float(m.actuator_acc0[a])
        return f0

    def to_model_world(self, p_mj: np.ndarray) -> np.ndarray:
        """MuJoCo-world point(s) (..., 3) -> model world."""
        return (np.asarray(p_mj) - self.origin_mj) @ self.R_model_from_mj.T

    def q_full(self, q: Sequence[float]) -> np.ndarray:
        """Full qpos of the shipped model (38,) at independent coordinates q (not validated)."""
        return self.coupling.full(np.asarray(q, dtype=float))[0]

    def G(self, q: Sequence[float]) -> np.ndarray:
        """dq_full/dq of the shipped model (38, 7)."""
        return self.coupling.full(np.asarray(q, dtype=float))[1]

    def _forward(self, q: np.ndarray):
        import mujoco

        m2, d2 = self.mj_model_slide, self.mj_data_slide
        qf, G = self.coupling_slide.full(q)  # slide qpos stay 0
        d2.qpos[:] = qf
        mujoco.mj_kinematics(m2, d2)
        mujoco.mj_comPos(m2, d2)
        mujoco.mj_tendon(m2, d2)
        return G

    def state(self, q: Sequence[float]) -> ArmState:
        limits = self.state_limits()  # first: its sampling leaves MuJoCo's data at other postures
        return guard_state(self._state(self.check_q(q)), limits)

    #: factor on the largest sampled moment arm and length (see :meth:`state_limits`)
    limit_margin = 2.0

    def state_limits(self) -> StateLimits:
        """What a physical state of MyoArm can hold (:mod:`.guard`), computed once from the
        model at the postures 0, mid-range, the paper's and 150 seeded random ones (~0.2 s): moment-arm
        bounds :attr:`limit_margin` times the largest ``|L|`` of MuJoCo's tendon Jacobian (the
        exact derivative of its site-and-wrap path geometry) and :data:`~.guard.NOT_CROSSED` for a
        coordinate a tendon does not cross; lengths within [1 / margin, margin] times the
        sampled range (MuJoCo's ``actuator_lengthrange`` of MyoArm does not hold its lengths:
        they fall up to 0.12 m below it); C_JRF kinds from the same columns."""
        if self._limits is None:
            lo, hi = self.ranges[:, 0], self.ranges[:, 1]
            qs = [np.clip(np.zeros(N_COORDS), lo, hi), 0.5 * (lo + hi)]
            qs += [np.clip(np.radians(p), lo, hi) for p in PAPER_POSTURES_DEG.values()]
            qs += list(np.random.default_rng(0).uniform(lo, hi, (150, N_COORDS)))
            states = [self._state(q) for q in qs]
            ma = np.max([np.abs(st.L) for st in states], axis=0)
            ln = np.array([st.lengths for st in states])
            k = self.limit_margin
            self._limits = StateLimits(
                moment_arm=np.where(ma > NOT_CROSSED / k, k * ma, NOT_CROSSED),
                length=np.column_stack([ln.min(axis=0) / k, ln.max(axis=0) * k]),
                cjrf_kind=cjrf_kinds(np.array([st.C_JRF for st in states])),
            )
        return self._limits

    def _state(self, q: np.ndarray) -> ArmState:
        import mujoco

        m2, d2 = self.mj_model_slide, self.mj_data_slide
        G = self._forward(q)
        Rm = self.R_model_from_mj

        # dl/dq_full (50 x nv) from the sparse tendon Jacobian
        dl = np.zeros((N_MUSCLES, m2.nv))
        dl[self._Jrows, self._Jcols] = d2.ten_J[self._Jsrc] * self._Jscale
        L = dl @ G

        # C_JRF: generalised force of a 1 N pull on slide k is -dl/dx_k; the force vector f on
        # the humerus chain satisfies A^T f = g with A = [world slide axes]
        A = np.array(d2.xaxis[self.slide_jids]).T
        g = -dl[:, self.slide_dofs].T  # (3, 50)
        C = Rm @ np.linalg.solve(A.T, g)

        # hand point and its translational Jacobian
        hb = self.hand_body
        p_hand = d2.xpos[hb] + d2.xmat[hb].reshape(3, 3) @ self.hand_offset
        mujoco.mj_jac(m2, d2, self._jacp, None, p_hand, hb)
        J = Rm @ (self._jacp @ G)

        # gravity torque at zero velocity (qvel is always 0 in this MjData)
        mujoco.mj_rne(m2, d2, 0, self._qfrc)
        tau_bias = G.T @ self._qfrc

        # muscle force bounds
        if self.forces == "constant":
            t_min = np.zeros(N_MUSCLES)
            t_max = self.f_max_iso.copy()
        else:
            t_min, t_max = self._hill_bounds()

        R_0_GF = Rm @ d2.xmat[self._scap].reshape(3, 3) @ self.R_scap_GF
        gh = self.to_model_world(d2.xanchor[self._gh_jnt])
        hand = self.to_model_world(p_hand)
        skel = {
            "thorax": self.to_model_world(d2.xpos[self._skel_bodies["thorax"]]),
            "sc": self.to_model_world(d2.xanchor[self._sc_jnt]),
            "gh": gh,
            "elbow": self.to_model_world(d2.xpos[self._skel_bodies["elbow"]]),
            "wrist": self.to_model_world(d2.xpos[self._skel_bodies["wrist"]]),
            "hand": hand,
        }
        return ArmState(
            q=q.copy(),
            J=J,
            L=L,
            t_min=t_min,
            t_max=t_max,
            C_JRF=C,
            R_0_GF=R_0_GF,
            gh_center=gh,
            hand=hand,
            tau_bias=tau_bias,
            coordinates=self.coordinates,
            muscles=self.muscles,
            skeleton=skel,
            model_name=self.name,
            weight_distal=self._weight_distal(),
            lengths=np.array(d2.ten_length[self._ten]) * self._gear,
        )

    def _weight_distal(self) -> np.ndarray:
        """Gravity force (N, model world) on the bodies below the GH joint (constant)."""
        w = getattr(self, "_weight_cache", None)
        if w is None:
            m = self.mj_model
            root = m.body(self._weight_body).id
            inside = np.zeros(m.nbody, bool)
            for b in range(1, m.nbody):  # parents precede children in MuJoCo's body order
                inside[b] = b == root or inside[m.body_parentid[b]]
            mass = float(m.body_mass[inside].sum())
            g = self.to_model_world(np.asarray(m.opt.gravity)) - self.to_model_world(np.zeros(3))
            w = self._weight_cache = mass * g
        return w

    def _hill_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Zero-velocity MuJoCo muscle forces at act = 1 and act = 0 (as positive tensions).

        Uses mj_transmission + mj_fwdActuation, i.e. MuJoCo's own mju_muscleGain (gainprm) and
        mju_muscleBias (biasprm)."""
        import mujoco

        m2, d2 = self.mj_model_slide, self.mj_data_slide
        mujoco.mj_transmission(m2, d2)
        d2.actuator_velocity[:] = 0.0
        d2.act[:] = 0.0
        mujoco.mj_fwdActuation(m2, d2)
        passive = -np.array(d2.actuator_force[:N_MUSCLES])
        d2.act[self._actadr] = 1.0
        mujoco.mj_fwdActuation(m2, d2)
        full = -np.array(d2.actuator_force[:N_MUSCLES])
        d2.act[:] = 0.0
        # MuJoCo muscle forces are <= 0 (pulling); "+ 0.0" turns -0.0 into 0.0
        return np.maximum(passive, 0.0) + 0.0, np.maximum(full, 0.0) + 0.0

    # ------------------------------------------------------------------------------------
    def muscle_lengths(self, q: Sequence[float]) -> np.ndarray:
        """Muscle-tendon lengths (actuator_length, m) of the 50 muscles at q (slide model)."""
        self._forward(np.asarray(q, dtype=float))
        return np.array(self.mj_data_slide.ten_length[self._ten]) * self._gear

    def muscle_lengths_shipped(self, q: Sequence[float], slide: Sequence[float] | None = None) -> np.ndarray:
        """Lengths from the shipped model (``slide`` is None) or from the slide model with the
        humerus chain translated by ``slide`` (3,) along the slide axes."""
        import mujoco

        q = np.asarray(q, dtype=float)
        if slide is None:
            m, d = self.mj_model, self.mj_data
            d.qpos[:] = self.coupling.full(q)[0]
        else:
            m, d = self.mj_model_slide, self.mj_data_slide
            d.qpos[:] = self.coupling_slide.full(q)[0]
            d.qpos[[m.joint(n).qposadr[0] for n in SLIDE_JOINTS]] = slide
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)
        out = np.array(d.ten_length[self._ten]) * self._gear
        if slide is not None:
            d.qpos[[m.joint(n).qposadr[0] for n in SLIDE_JOINTS]] = 0.0
        return out

    def hand_position(self, q: Sequence[float]) -> np.ndarray:
        """Hand point in the model world at q (shipped model, for checks)."""
        import mujoco

        m, d = self.mj_model, self.mj_data
        d.qpos[:] = self.coupling.full(np.asarray(q, dtype=float))[0]
        mujoco.mj_kinematics(m, d)
        b = m.body(self.mj_model_slide.body(self.hand_body).name).id
        return self.to_model_world(d.xpos[b] + d.xmat[b].reshape(3, 3) @ self.hand_offset)
