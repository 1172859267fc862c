"""OpenSim backend: any ``.osim`` arm model with the 7 independent MoBL-ARMS coordinates.

This is the reference backend (MoBL-ARMS, the model of the paper).  Everything is computed
with the PyPI ``opensim`` package; nothing is hard-coded for one file except the default
hand point (see :data:`DEFAULT_HAND_POINT`).

How each quantity of :class:`~wfs_ros.models.base.ArmState` is obtained
------------------------------------------------------------------------

Posture.  The 7 independent coordinates are set directly; every coordinate driven by a
``CoordinateCouplerConstraint`` is set to ``scale_factor * f(independent values)`` with the
constraint's own function (couplers whose independent coordinate is itself coupled are
resolved in dependency order).  This satisfies the constraints exactly (no assembly solver).

``G`` (``n_full x 7``, :meth:`OpenSimArmModel.coupling_jacobian`) = dq_full/dq from the
coupler functions' analytic derivatives (chain rule through chained couplers).

``L`` (``m x 7``) = dl/dq: central differences (step :attr:`OpenSimArmModel.fd_step`,
default 1e-3 rad, chosen against the ~1e-8 m noise of OpenSim's ellipsoid-wrap lengths; one-sided second-order differences pointing into the range when a
coordinate is within one step of its range bound) of each muscle's path length, with the
coupled coordinates following the couplers at every perturbed posture.  Wrapping surfaces, conditional and moving path points
are therefore included exactly as OpenSim computes the path length.  ``Muscle.computeMomentArm``
is *not* used: it perturbs one coordinate at a time and is unreliable with couplers.

``J`` (``3 x 7``) = d(hand point)/dq, exact: Simbody station velocity of the hand point with
the generalized speeds set to ``u = G e_j`` (the couplers' velocity constraints hold), world
frame.

``t_min, t_max``:
* ``"constant"``: ``(0, max_isometric_force)``.
* ``"hill"``: posture-dependent isometric limits from OpenSim's own Millard2012 muscle at
  static equilibrium (``Model.equilibrateMuscles`` with all speeds zero, hence zero fibre
  velocity and zero fibre damping force; the elastic tendon is included where the model has
  one).  ``t_max`` = tendon force at activation 1 (= active force-length + passive fibre force
  projected on the tendon), ``t_min`` = tendon force at activation 0 (= the passive fibre force
  at that equilibrium, 0 when the fibre is slack).

``C_JRF`` (``3 x m``): net pull of a 1 N tension of each muscle on the *distal chain* D, in
the world frame.  D is every body outboard of the glenohumeral joint: walking up from the
joint that owns ``elv_angle``, the massless phantom bodies (``scapphant``, ``humphant``,
``humphant1`` in MoBL-ARMS, mass 1e-4 kg, no muscle attachments) are part of the GH joint,
so D is the subtree rooted at the first phantom below the scapula (``scapphant``: humerus,
forearm and hand plus the phantoms).  The *GH joint* is the joint whose child is that root
(``unrothum``); its location is the GH centre.  For each straight segment of the current
muscle path (``GeometryPath.getCurrentPath``: fixed, conditional, moving and wrap points),
a tension t pulls the segment's first point towards the second and vice versa; the sum of
the pulls applied to bodies in D, per newton, is the column.  Segments inside D or outside
D cancel, so muscles that do not cross the GH joint have a zero column and a muscle whose
path crosses the boundary once has a unit column.  With weight neglected, static
equilibrium of D gives F_H/S (force of the humerus on the scapula) = C_JRF t + F_EXT, where
F_EXT is the force applied to the hand by the environment (paper eq. c_jrf).
:meth:`OpenSimArmModel.c_jrf_via_reactions` computes the same matrix with
``Joint.calcReactionOnParentExpressedInGround`` (see its docstring); tests compare the two.

``R_0_GF``: :func:`~wfs_ros.models.base.glenoid_frame` of the glenoid landmarks (scapula-body
coordinates) mapped to the world frame with the scapula body pose.

``tau_bias`` = dV/dq, the gradient of the gravitational potential energy of all moving bodies
(clavicle and scapula included: they move with ``shoulder_elv`` through the couplers) with
the couplers followed, i.e. ``-G^T Q_g`` where ``Q_g`` is the generalized gravity force of the
full coordinate set.  It is the torque the muscles must supply to hold the arm still, so that
``J^T F = -L^T t - tau_bias`` for the force F the hand applies to the environment.  Computed
exactly from the power of gravity at ``u = G e_j`` (mass-centre station velocities).

Frames.  OpenSim ground (thorax: x anterior, y up, z right) is mapped with
``R_WORLD_FROM_OSIM``; the origin is moved to the right sternoclavicular joint centre, the
location in ground of the parent frame of the joint whose child is the clavicle (the root
joint of the shoulder girdle, ``sternoclavicular``).

Sampling.  :meth:`OpenSimArmModel.realize` sets a posture and the ``realized_*`` methods read
path lengths, C_JRF columns, body poses and skeleton points at it, so a caller (the surrogate's
sampling) evaluates several quantities at one realized posture.

Not thread-safe: one instance owns one OpenSim state.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..conventions import COORDINATES, FORCE_MODELS, N_COORDS, PAPER_POSTURES_DEG
from .base import R_WORLD_FROM_OSIM, ArmModel, ArmState, ModelError, glenoid_frame, parse_hand_point
from .guard import NOT_CROSSED, StateLimits, cjrf_kinds, guard_state
from .opensim_import import quiet_opensim
from .opensim_paths import c_jrf_paths, fd_length_jacobian
from .opensim_topology import read_bodies, read_coordinates

#: Default hand point, in the frame of the hand body (metres): the centre of the third
#: metacarpophalangeal (MCP3) joint.  MoBL-ARMS has a single rigid hand body and no finger
#: joints, so the point is taken from MyoArm's finger chain, which shares MoBL-ARMS' wrist
#: offsets: MyoArm's ``capitate_r`` frame is MoBL-ARMS' ``hand`` frame (same offsets
#: radius -> lunate/proximal_row -> capitate/hand, no rotations at zero wrist angles), and the
#: MCP3 joint anchor (origin of ``3proxph_r``) is at capitate -> thirdmc_r (0.000477, -0.039239,
#: 0.007377) + thirdmc_r -> 3proxph_r (0.00024, -0.02629, 0.001778) in that frame.
DEFAULT_HAND_POINT = np.array([0.000717, -0.065529, 0.009155])

SKELETON_POINTS = ("thorax", "sc", "gh", "elbow", "wrist", "hand")


class OpenSimArmModel(ArmModel):
    """An OpenSim ``.osim`` arm model behind the :class:`ArmModel` interface.

    Parameters
    ----------
    path:
        ``.osim`` file with (at least) the 7 independent coordinates of
        :data:`~wfs_ros.models.base.COORDINATES`, e.g. MoBL-ARMS or a subject-scaled copy.
    forces:
        ``"constant"`` or ``"hill"`` (see module docstring).
    hand_point:
        ``None`` (MCP3 joint centre, :data:`DEFAULT_HAND_POINT`), a 3-vector in the hand
        body frame (metres), or ``(body_name, xyz)`` / ``{"body": name, "point": xyz}``.
    landmarks:
        ``None`` (``load_landmarks()``), a path to a landmark YAML file, or a mapping with
        keys gf1, gf2, gf3 in scapula-body coordinates (metres).
    """

    #: finite-difference step of L (rad).  Path lengths through ellipsoid wraps carry up to
    #: ~4e-8 m of solver noise in MoBL-ARMS (e.g. TMIN at high elevation), so a 1e-5 step would
    #: give ~1e-3 m/rad (1 mm) noise in L; with 1e-3 and a fourth-order stencil the noise is a
    #: few 1e-5 m/rad and the truncation error negligible (tests/models/test_opensim.py).
    fd_step = 1e-3

    def __init__(self, path, forces: str = "constant", hand_point=None, landmarks=None):
        if forces not in FORCE_MODELS:
            raise ModelError(f"unknown force model {forces!r}; choose one of {list(FORCE_MODELS)}")
        self.forces = forces
        self.path = Path(path)
        if self.path.suffix.lower() != ".osim":
            raise ModelError(f"not an .osim file: {self.path}")
        if not self.path.is_file():
            raise ModelError(f"model file not found: {self.path}")
        self.name = self.path.stem
        self._osim = osim = quiet_opensim()
        try:
            self._model = osim.Model(str(self.path))
            self._state = self._model.initSystem()
        except Exception as exc:  # OpenSim raises RuntimeError with its own message
            raise ModelError(f"OpenSim cannot load {self.path}: {exc}") from exc
        m = self._model
        self._setup_coordinates(m)
        self._setup_bodies(m, hand_point)
        self._setup_muscles(m)
        self._landmarks = self._resolve_landmarks(landmarks)
        self._gravity = np.array([m.getGravity().get(i) for i in range(3)])
        self._reaction_model = None
        self._limits: StateLimits | None = None

    # ------------------------------------------------------------------ setup
    def _setup_coordinates(self, m):
        c = read_coordinates(self._osim, m, self.path.name)
        self._coords, self._full_names, self._indep = c.coords, c.full_names, c.indep
        self._couplers, self._q_default, self._extra_free = c.couplers, c.q_default, c.extra_free
        self.coordinates = COORDINATES
        self.ranges = c.ranges

    def _setup_bodies(self, m, hand_point):
        b = read_bodies(m, self.path.name)
        self._bodies, self._parent_of = b.bodies, b.parent_of
        self._gh_joint, self._scapula, self._gh_root, self._distal = b.gh_joint, b.scapula, b.gh_root, b.distal
        self._sc_joint, self._elbow_joint, self._wrist_joint = b.sc_joint, b.elbow_joint, b.wrist_joint
        body_name, point = parse_hand_point(hand_point, b.hand_leaf, DEFAULT_HAND_POINT)
        if body_name not in b.bodies:
            raise ModelError(f"hand_point body {body_name!r} not in {self.path.name}")
        self.hand_body = body_name
        self.hand_point = point
        self._hand_station = self._osim.Vec3(*point.tolist())
        self._mass_bodies = [(x, x.getMass(), x.getMassCenter()) for x in b.bodies.values() if x.getMass() > 0]

    def _setup_muscles(self, m):
        ms = m.getMuscles()
        self._muscles = [ms.get(i) for i in range(ms.getSize())]
        if not self._muscles:
            raise ModelError(f"{self.path.name}: no muscles")
        self.muscles = tuple(mu.getName() for mu in self._muscles)
        self._paths = [mu.getGeometryPath() for mu in self._muscles]
        self.max_isometric_force = np.array([mu.getMaxIsometricForce() for mu in self._muscles])

    def _resolve_landmarks(self, landmarks):
        from .landmarks import load_landmarks, validate_landmarks

        if landmarks is None:
            lm = load_landmarks()
        elif isinstance(landmarks, (str, Path)):
            lm = load_landmarks(landmarks)
        else:
            lm = validate_landmarks(landmarks, source="landmarks argument")
        return lm

    # --------------------------------------------------------------- kinematics
    @property
    def full_coordinates(self) -> tuple[str, ...]:
        """Names of every coordinate of the model (the rows of :meth:`coupling_jacobian`)."""
        return self._full_names

    def full_q(self, q: Sequence[float]) -> np.ndarray:
        """All coordinate values at independent posture ``q`` (couplers evaluated exactly)."""
        qf = self._q_default.copy()
        qf[self._indep] = np.asarray(q, dtype=float)
        vec = self._osim.Vector
        for c in self._couplers:
            x = vec(len(c.indep), 0.0)
            for k, i in enumerate(c.indep):
                x.set(k, float(qf[i]))
            qf[c.dep] = c.scale * c.func.calcValue(x)
        return qf

    def coupling_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """G = dq_full/dq (n_full x 7), analytic derivatives of the coupler functions."""
        qf = self.full_q(q)
        n = len(self._coords)
        G = np.zeros((n, N_COORDS))
        G[self._indep, np.arange(N_COORDS)] = 1.0
        vec, ivec = self._osim.Vector, self._osim.StdVectorInt
        for c in self._couplers:
            x = vec(len(c.indep), 0.0)
            for k, i in enumerate(c.indep):
                x.set(k, float(qf[i]))
            row = np.zeros(N_COORDS)
            for k, i in enumerate(c.indep):
                row += c.scale * c.func.calcDerivative(ivec([k]), x) * G[i]
            G[c.dep] = row
        return G

    def _apply_full(self, qf):
        s = self._state
        for c, v in zip(self._coords, qf):
            c.setValue(s, float(v), False)
        self._model.realizePosition(s)

    def _v3(self, v):
        return np.array([v.get(0), v.get(1), v.get(2)])

    def _world(self, p_ground):
        return R_WORLD_FROM_OSIM @ (np.asarray(p_ground) - self.realized_world_origin())

    # ------------------------------------------------------------------ state
    #: second difference of the interval slopes (m/rad) above which a finite-difference
    #: interval is treated as holding a path-length jump (see :meth:`length_jacobian`); the
    #: wrap noise gives ~3e-4, a 5 um jump 5e-3
    jump_threshold = 1e-3
    #: (muscle, coordinate) entries of the last L that fell back to the lengthening speed
    last_unreliable: tuple[tuple[str, str], ...] = ()

    def length_jacobian(self, q: Sequence[float]) -> np.ndarray:
        """L = dl/dq (m x 7) by finite differences of the path lengths (couplers followed).

        Lengths are sampled at q + k h e_j, k = -2..2 (h = :attr:`fd_step`) and the derivative
        at k = 0 is the fourth-order central stencil.  OpenSim's wrapping occasionally makes
        the path length jump by a few micrometres between close postures (e.g. LAT1 near paper
        posture 2, ~5 um), which would put a mm-size error in any stencil straddling it; so for
        each muscle the four interval slopes are checked for linearity (second differences
        <= :attr:`jump_threshold`) and, if one interval is a spike, the derivative is taken
        from the three or four points on the other side of it (third/second-order one-sided
        stencil).
        If the slopes disagree in more than one interval (repeated jumps: MoBL-ARMS' wrapping
        breaks down at some extreme postures, e.g. LAT3 and TMAJ near 160 deg elevation, with
        centimetre jumps) the entry is the median of the four slopes, a RuntimeWarning is
        issued and the entries are listed in :attr:`last_unreliable`.
        Near a range bound (within 2h) only points inside the range are used (MoBL-ARMS has
        piecewise-linear moving path points with knots at range bounds, e.g. DELT2 at
        shoulder_rot = -90 deg, paper posture 3).
        """
        q = self._q7(q)
        L, unreliable = fd_length_jacobian(self.muscle_lengths, q, self.ranges, self.fd_step, self.jump_threshold)
        self.last_unreliable = tuple((self.muscles[i], COORDINATES[j]) for i, j in unreliable)
        if unreliable:
            warnings.warn(
                f"{self.name}: muscle path lengths are discontinuous near q = "
                f"{np.round(np.degrees(q), 2).tolist()} deg for {list(self.last_unreliable)}; "
                "used the median finite-difference slope there (OpenSim wrapping is unstable)",
                RuntimeWarning,
                stacklevel=2,
            )
        return L

    def _velocity_jacobians(self, G):
        """Hand Jacobian (ground frame) and dV/dq at the realized posture, exactly.

        For each independent coordinate j the generalized speeds are set to u = G e_j; the
        Simbody station velocities are then the columns of the hand Jacobian, and the power
        of gravity gives the potential-energy gradient dV/dq_j = -sum_b m_b g . v_com,b.
        """
        s = self._state
        J = np.zeros((3, N_COORDS))
        tau = np.zeros(N_COORDS)
        hand = self._bodies[self.hand_body]
        for j in range(N_COORDS):
            for c, v in zip(self._coords, G[:, j]):
                c.setSpeedValue(s, float(v))
            self._model.realizeVelocity(s)
            J[:, j] = self._v3(hand.findStationVelocityInGround(s, self._hand_station))
            p = 0.0
            for b, mass, com in self._mass_bodies:
                p += mass * float(self._gravity @ self._v3(b.findStationVelocityInGround(s, com)))
            tau[j] = -p
        for c in self._coords:
            c.setSpeedValue(s, 0.0)
        return J, tau

    # ------------------------------------------------------------------ state
    def state(self, q: Sequence[float]) -> ArmState:
        q = self.check_q(q)
        limits = self.state_limits()  # first: its sampling realizes other postures
        L = self.length_jacobian(q)
        # the central posture last: the state stays realized at q
        self._apply_full(self.full_q(q))
        J, tau = self._velocity_jacobians(self.coupling_jacobian(q))
        J = R_WORLD_FROM_OSIM @ J
        # the central posture last: the state stays realized at q
        self._apply_full(self.full_q(q))
        skeleton = self.realized_skeleton()
        hand, gh = skeleton["hand"], skeleton["gh"]
        C = self.realized_c_jrf()
        R_0_GF = glenoid_frame(*self._landmarks_world_realized())
        lengths = self.realized_lengths()
        t_min, t_max = self._force_limits()
        state = ArmState(
            q=q.copy(),
            J=J,
            L=L,
            t_min=t_min,
            t_max=t_max,
            C_JRF=C,
            R_0_GF=R_0_GF,
            gh_center=gh,
            hand=hand,
            tau_bias=tau,
            coordinates=COORDINATES,
            muscles=self.muscles,
            skeleton=skeleton,
            model_name=self.name,
            weight_distal=self.weight_distal,
            lengths=lengths,
        )
        return guard_state(state, limits)

    @property
    def weight_distal(self) -> np.ndarray:
        """Gravity force (N, model world) on the bodies distal to the GH joint (constant)."""
        mass = sum(self._bodies[b].getMass() for b in sorted(self._distal))
        return R_WORLD_FROM_OSIM @ (mass * self._gravity)

    # ------------------------------------------------------------------ limits
    #: factor on the largest segment-end speed sampled (moment-arm bound) and on the fibre
    #: length beyond the tendon (length range); see :meth:`state_limits`
    limit_margin = 2.0
    max_fibre_stretch = 3.5

    def limit_postures(self) -> list[np.ndarray]:
        """The postures :meth:`state_limits` samples: every coordinate 0 and mid-range, the paper's
        postures (clipped to the ranges) and 8 seeded random ones."""
        lo, hi = self.ranges[:, 0], self.ranges[:, 1]
        qs = [np.clip(np.zeros(N_COORDS), lo, hi), 0.5 * (lo + hi)]
        qs += [np.clip(np.radians(p), lo, hi) for p in PAPER_POSTURES_DEG.values()]
        qs += list(np.random.default_rng(0).uniform(lo, hi, (8, N_COORDS)))
        return qs

    def state_limits(self) -> StateLimits:
        """What a physical state of this model can hold (:mod:`.guard`), from its geometry
        (computed once, ~1 s):

        * moment arms: a path's length changes with q_j only where a straight segment joins two
          bodies that move relative to each other (or at a moving path point), by ``u . w`` per
          unit q_j, with ``u`` the segment's direction and ``w`` the velocity of the far body
          relative to the near one at any point of the segment's line; so ``|dl/dq_j|`` is at most
          the sum over such segments of ``min(|w(end 1)|, |w(end 2)|)`` plus the local speed of
          its moving path points.  The bound is :attr:`limit_margin` times the largest such sum
          over :meth:`limit_postures` (Simbody station velocities at ``u = G e_j``, couplers
          followed), and :data:`~.guard.NOT_CROSSED` for a coordinate that moves no segment;
        * lengths: ``[0.5 l_ts, l_ts + max_fibre_stretch * l_opt]`` from each muscle's tendon
          slack and optimal fibre lengths (a path half as long as its slack tendon is broken;
          a fibre stretched to 3.5 optimal lengths would carry a passive force many times its
          maximum isometric force);
        * C_JRF kinds: from the columns at the same postures (:func:`~.guard.cjrf_kinds`)."""
        if self._limits is None:
            self._limits = self._compute_limits()
        return self._limits

    def _compute_limits(self) -> StateLimits:
        s, ground = self._state, self._model.getGround()
        nm = len(self._muscles)
        bound = np.zeros((nm, N_COORDS))
        cols = []
        h = 1e-4
        for q in self.limit_postures():
            self.realize(q)
            cols.append(self.realized_c_jrf())
            paths = []
            for gp in self._paths:
                cp = gp.getCurrentPath(s)
                pts = [cp.get(k) for k in range(cp.getSize())]
                moving = [p.getConcreteClassName() == "MovingPathPoint" for p in pts]
                paths.append((pts, [p.getParentFrame().findBaseFrame() for p in pts], moving))
            local = []  # per muscle: (points, 7) speed of each point in its own body frame
            for pts, _, _ in paths:
                local.append(np.zeros((len(pts), N_COORDS)))
            for j in range(N_COORDS):
                e = np.zeros(N_COORDS)
                e[j] = h
                ends = []
                for sign in (1.0, -1.0):
                    self.realize(q + sign * e)
                    ends.append(
                        [
                            [self._v3(p.getLocation(s)) if mv else None for p, mv in zip(pts, moving)]
                            for pts, _, moving in paths
                        ]
                    )
                for i, (_, _, moving) in enumerate(paths):
                    for k, mv in enumerate(moving):
                        if mv:
                            local[i][k, j] = np.linalg.norm(ends[0][i][k] - ends[1][i][k]) / (2 * h)
            self.realize(q)
            G = self.coupling_jacobian(q)
            xs = []
            for i, gp in enumerate(self._paths):
                gp.getLength(s)  # the wrap points of the current path are computed at q again
                cp = gp.getCurrentPath(s)
                pts = [cp.get(k) for k in range(cp.getSize())]
                paths[i] = (pts, [p.getParentFrame().findBaseFrame() for p in pts], paths[i][2])
                xs.append([p.getLocationInGround(s) for p in pts])
            for j in range(N_COORDS):
                for c, v in zip(self._coords, G[:, j]):
                    c.setSpeedValue(s, float(v))
                self._model.realizeVelocity(s)

                def vel(frame, x):
                    return self._v3(
                        frame.findStationVelocityInGround(s, ground.findStationLocationInAnotherFrame(s, x, frame))
                    )

                for i, (pts, frames, _) in enumerate(paths):
                    total = 0.0
                    for k in range(len(pts) - 1):
                        fa, fb = frames[k], frames[k + 1]
                        if fa.getName() != fb.getName():
                            wa = vel(fb, xs[i][k]) - vel(fa, xs[i][k])
                            wb = vel(fb, xs[i][k + 1]) - vel(fa, xs[i][k + 1])
                            total += min(np.linalg.norm(wa), np.linalg.norm(wb))
                        total += local[i][k, j] + local[i][k + 1, j]
                    bound[i, j] = max(bound[i, j], total)
            for c in self._coords:
                c.setSpeedValue(s, 0.0)
        bound = np.where(bound > 0, self.limit_margin * bound, NOT_CROSSED)
        bound = np.maximum(bound, NOT_CROSSED)
        lts = np.array([mu.getTendonSlackLength() for mu in self._muscles])
        lopt = np.array([mu.getOptimalFiberLength() for mu in self._muscles])
        length = np.column_stack([0.5 * lts, lts + self.max_fibre_stretch * lopt])
        return StateLimits(moment_arm=bound, length=length, cjrf_kind=cjrf_kinds(np.array(cols)))

    def _force_limits(self):
        if self.forces == "constant":
            return np.zeros(len(self._muscles)), self.max_isometric_force.copy()
        m, s = self._model, self._state
        s.setU(self._osim.Vector(s.getNU(), 0.0))
        out = []
        for a in (0.0, 1.0):
            for mu in self._muscles:
                mu.setActivation(s, a)
            try:
                m.equilibrateMuscles(s)
                m.realizeDynamics(s)
            except Exception as exc:
                raise ModelError(f"muscle equilibrium failed at activation {a}: {exc}") from exc
            out.append(np.array([mu.getTendonForce(s) for mu in self._muscles]))
        t_min, t_max = np.maximum(out[0], 0.0), out[1]
        return t_min, np.maximum(t_max, t_min)

    # ------------------------------------------------------ reaction cross-check
    def c_jrf_via_reactions(self, q: Sequence[float], muscles: Sequence[int] | None = None) -> np.ndarray:
        """C_JRF from OpenSim's ``Joint.calcReactionOnParentExpressedInGround`` (slow; tests).

        A second copy of the model is built with gravity off and every force element
        disabled except the one muscle under test, whose tension is overridden to exactly
        1 N (``Actuator.overrideActuation``).  The 7 independent coordinates are *locked*
        at ``q`` (the couplers fix the others), so all accelerations vanish: this is the
        static condition that the paper obtained by making the inertias huge.  With zero
        speeds and accelerations, the reaction of the GH joint (:attr:`gh_joint_name`,
        child side = the distal chain) on its parent, the scapula, is F_H/S for a 1 N
        tension.  Locking and coupler constraints act as mobility forces (torques about the
        rotational axes), which change the reaction moment but not the force.
        Returns the (3 x m) matrix in the world frame (columns of ``muscles`` only if given,
        others zero).
        """
        q = self.check_q(q)
        osim = self._osim
        if self._reaction_model is None:
            rm = osim.Model(str(self.path))
            rm.setGravity(osim.Vec3(0, 0, 0))
            rs = rm.initSystem()
            self._reaction_model = (rm, rs)
        rm, rs = self._reaction_model
        cs = rm.getCoordinateSet()
        qf = self.full_q(q)
        for k, v in enumerate(qf):
            c = cs.get(self._full_names[k])
            c.setLocked(rs, False)
            c.setValue(rs, float(v), False)
            c.setSpeedValue(rs, 0.0)
        for i in self._indep:
            cs.get(self._full_names[i]).setLocked(rs, True)
        fs = rm.getForceSet()
        for k in range(fs.getSize()):
            fs.get(k).setAppliesForce(rs, False)
        rmus = rm.getMuscles()
        joint = rm.getJointSet().get(self._gh_joint.getName())
        idx = range(len(self._muscles)) if muscles is None else muscles
        C = np.zeros((3, len(self._muscles)))
        for i in idx:
            mu = rmus.get(self.muscles[i])
            mu.setAppliesForce(rs, True)
            mu.overrideActuation(rs, True)
            mu.setOverrideActuation(rs, 1.0)
            rm.realizeAcceleration(rs)
            r = joint.calcReactionOnParentExpressedInGround(rs)
            C[:, i] = R_WORLD_FROM_OSIM @ self._v3(r.get(1))
            mu.overrideActuation(rs, False)
            mu.setAppliesForce(rs, False)
        return C

    # ------------------------------------------------------------------ extras
    @property
    def gh_joint_name(self) -> str:
        """Name of the joint whose reaction on its parent is F_H/S (MoBL-ARMS: unrothum)."""
        return self._gh_joint.getName()

    @property
    def distal_bodies(self) -> frozenset[str]:
        """Bodies of the chain distal to the GH joint (their muscle pulls form C_JRF)."""
        return self._distal

    @property
    def scapula_body(self) -> str:
        return self._scapula

    @property
    def body_names(self) -> tuple[str, ...]:
        """Every body of the model, in the model's order."""
        return tuple(self._bodies)

    @property
    def body_parents(self) -> dict[str, str | None]:
        """Parent body of each body that is a joint's child (None: ground)."""
        return {c: pb for c, (_, pb) in self._parent_of.items()}

    @property
    def skeleton_joint_bodies(self) -> dict[str, str]:
        """Body in which each skeleton joint centre "gh", "elbow", "wrist" is fixed (the joint's
        parent body; the centre is the origin of the joint's parent frame)."""
        joints = {"gh": self._gh_joint, "elbow": self._elbow_joint, "wrist": self._wrist_joint}
        return {k: j.getParentFrame().findBaseFrame().getName() for k, j in joints.items()}

    @property
    def mass_properties(self) -> tuple[tuple[str, float, np.ndarray], ...]:
        """(body, mass in kg, mass centre in the body frame in m) of every body with a mass."""
        return tuple((b.getName(), mass, self._v3(com)) for b, mass, com in self._mass_bodies)

    @property
    def gravity_world(self) -> np.ndarray:
        """Gravitational acceleration (m/s^2) in the world frame."""
        return R_WORLD_FROM_OSIM @ self._gravity

    # ------------------------------------------------------ the realized posture
    def realize(self, q: Sequence[float]) -> None:
        """Set posture ``q`` (couplers followed, range not enforced) and realize the positions;
        the ``realized_*`` methods read the posture last realized (by any method)."""
        self._apply_full(self.full_q(self._q7(q)))

    def realized_lengths(self, muscles: Sequence[int] | None = None) -> np.ndarray:
        """Path lengths (m) of ``muscles`` (indices; all if None) at the realized posture."""
        paths = self._paths if muscles is None else [self._paths[i] for i in muscles]
        return np.array([p.getLength(self._state) for p in paths])

    def realized_c_jrf(self, muscles: Sequence[int] | None = None) -> np.ndarray:
        """C_JRF columns (3 x len(muscles), world frame) of ``muscles`` (indices; all if None) at
        the realized posture, from the current path points (see module docstring)."""
        paths = self._paths if muscles is None else [self._paths[i] for i in muscles]
        return c_jrf_paths(paths, self._state, self._distal, R_WORLD_FROM_OSIM)

    def realized_body_pose(self, name: str) -> np.ndarray:
        """(3, 4) [R | p] of body ``name`` in the world frame at the realized posture."""
        X = self._bodies[name].getTransformInGround(self._state)
        R = np.array([[X.R().get(i, k) for k in range(3)] for i in range(3)])
        return np.column_stack([R_WORLD_FROM_OSIM @ R, self._world(self._v3(X.p()))])

    def realized_world_origin(self) -> np.ndarray:
        """The world frame's origin (the SC joint centre, see module docstring) in OpenSim ground
        coordinates at the realized posture."""
        return self._v3(self._sc_joint.getParentFrame().getPositionInGround(self._state))

    def realized_skeleton(self) -> dict[str, np.ndarray]:
        """The :data:`SKELETON_POINTS` in the world frame at the realized posture."""
        s = self._state
        origin = self.realized_world_origin()

        def world(p):
            return R_WORLD_FROM_OSIM @ (np.asarray(p) - origin)

        def joint_centre(j):
            return world(self._v3(j.getParentFrame().getPositionInGround(s)))

        return {
            "thorax": world(np.zeros(3)),
            "sc": world(origin),
            "gh": joint_centre(self._gh_joint),
            "elbow": joint_centre(self._elbow_joint),
            "wrist": joint_centre(self._wrist_joint),
            "hand": world(self._v3(self._bodies[self.hand_body].findStationLocationInGround(s, self._hand_station))),
        }

    def _landmarks_world_realized(self):
        X = self._bodies[self._scapula].getTransformInGround(self._state)
        Rg = np.array([[X.R().get(i, k) for k in range(3)] for i in range(3)])
        pg = self._v3(X.p())
        return [self._world(Rg @ self._landmarks[k] + pg) for k in ("gf1", "gf2", "gf3")]

    def landmarks_world(self, q: Sequence[float]) -> dict[str, np.ndarray]:
        """Glenoid landmarks gf1..gf3 in the world frame at ``q``."""
        self._apply_full(self.full_q(self.check_q(q)))
        return dict(zip(("gf1", "gf2", "gf3"), self._landmarks_world_realized()))

    def scapula_rotation(self, q: Sequence[float]) -> np.ndarray:
        """World-frame orientation of the scapula body frame at ``q`` (3x3)."""
        q = self.check_q(q)
        self._apply_full(self.full_q(q))
        X = self._bodies[self._scapula].getTransformInGround(self._state)
        Rg = np.array([[X.R().get(i, k) for k in range(3)] for i in range(3)])
        return R_WORLD_FROM_OSIM @ Rg @ R_WORLD_FROM_OSIM.T

    def _q7(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (N_COORDS,) or not np.all(np.isfinite(q)):
            raise ModelError(f"expected {N_COORDS} finite coordinates {list(COORDINATES)}")
        return q

    def muscle_lengths(self, q: Sequence[float]) -> np.ndarray:
        """Path lengths (m) at ``q`` with the couplers followed (range not enforced: for FD)."""
        self.realize(q)
        return self.realized_lengths()

    def hand_position(self, q: Sequence[float]) -> np.ndarray:
        """Hand point in the world frame at ``q`` (range not enforced: for FD)."""
        self.realize(q)
        return self.realized_skeleton()["hand"]

    def __repr__(self) -> str:
        return f"OpenSimArmModel({str(self.path)!r}, forces={self.forces!r})"


__all__ = ["OpenSimArmModel", "DEFAULT_HAND_POINT", "SKELETON_POINTS"]
