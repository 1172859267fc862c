"""The surrogate arm model: :class:`~wfs_ros.models.base.ArmModel` from fitted splines, no OpenSim.

Per coordinate block (see :mod:`.sampling`) a few :class:`~.fit.GridSpline` give, at the block's
coordinates, the path lengths of the muscles crossing it, the GH pull directions of the muscles
whose C_JRF column the block moves, and the poses of the block's bodies relative to their
reference bodies.  From them:

* ``L = dl/dq``: the spline derivatives (a length is a sum of one function per block);
* ``C_JRF``: the fitted columns, renormalised where every sample was a unit vector;
* body poses in the world frame by composing the relative poses, with their derivatives;
  from those the hand point, ``J``, the GH centre, the glenoid frame, the skeleton and
  ``tau_bias`` (the gravity gradient of the tabulated bodies' mass centres).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ...conventions import COORDINATES, N_COORDS
from ..base import ArmModel, ArmState, ModelError, glenoid_frame, parse_hand_point
from ..guard import StateLimits, guard_state
from .fit import GridSpline

_EYE4 = np.eye(4)
_ZERO_DT = np.zeros((N_COORDS, 4, 4))


class SurrogateArmModel(ArmModel):
    """Fitted surrogate of an OpenSim arm model (built by :func:`~wfs_ros.models.surrogate.load_surrogate`)."""

    def __init__(
        self, arrays: Mapping[str, np.ndarray], meta: dict, forces: str = "constant", hand_point=None, landmarks=None
    ):
        if forces != "constant":
            raise ModelError(
                f"the surrogate supports forces 'constant' only, not {forces!r} (use the exact OpenSim backend)"
            )
        self.forces = forces
        self.meta = meta
        self.name = str(meta["model_name"])
        self.coordinates = tuple(meta["coordinates"])
        if self.coordinates != COORDINATES:
            raise ModelError(f"surrogate coordinates {list(self.coordinates)} are not {list(COORDINATES)}")
        self.ranges = np.asarray(meta["ranges"], dtype=float).reshape(N_COORDS, 2)
        self.muscles = tuple(meta["muscles"])
        self.max_isometric_force = np.asarray(meta["max_isometric_force"], dtype=float)
        self.blocks = [tuple(int(j) for j in b) for b in meta["blocks"]]
        self._base_lengths = np.asarray(arrays["base_lengths"], dtype=float)
        self._n_blocks_of = np.array([len(b) for b in meta["muscle_blocks"]])
        # l(q) = sum of the block terms - (n - 1) l(q_base); a muscle crossing no block keeps l(q_base)
        self._length_offset = np.where(
            self._n_blocks_of == 0, self._base_lengths, -(self._n_blocks_of - 1) * self._base_lengths
        )
        nm = len(self.muscles)
        if self.max_isometric_force.shape != (nm,) or self._base_lengths.shape != (nm,):
            raise ValueError("surrogate arrays do not match its muscles")
        self._limits = StateLimits.from_json_dict(meta["limits"])
        if self._limits.moment_arm.shape != (nm, N_COORDS):
            raise ValueError("surrogate state limits do not match its muscles")
        self._groups = []
        self._rough = []
        for g in meta["groups"]:
            blk = self.blocks[int(g["block"])]
            spl = GridSpline.from_arrays(arrays, g["prefix"], len(blk))
            nl, nc, nb = len(g["muscles"]), len(g["cjrf"]), len(g["bodies"])
            ng = nl * len(blk) if g.get("gradient") else 0
            if spl.coefs.shape[-1] != nl + 3 * nc + 12 * nb + ng:
                raise ValueError("surrogate spline channels do not match its layout")
            nodes = [np.asarray(arrays[f"{g['prefix']}nodes{a}"], dtype=float) for a in range(len(blk))]
            rough = np.asarray(arrays[f"{g['prefix']}rough"], dtype=bool)
            if rough.shape != (*(len(x) for x in nodes), nl):
                raise ValueError("surrogate rough-node mask does not match its grid")
            self._rough.append((np.asarray(blk), nodes, rough, np.asarray(g["muscles"], dtype=int)))
            self._groups.append(
                (
                    np.asarray(blk),
                    spl,
                    np.asarray(g["muscles"], dtype=int),
                    np.asarray(g["cjrf"], dtype=int),
                    # unit columns: every sample was one, or the exact backend's are at most postures
                    np.asarray(g["cjrf_unit"], dtype=bool)
                    | (self._limits.cjrf_kind[np.asarray(g["cjrf"], dtype=int)] == 1),
                    [tuple(b) for b in g["bodies"]],
                    bool(ng),
                )
            )
        self._bodies = [(b, r, int(k)) for b, r, k in meta["bodies"]]
        names = {b for b, _, _ in self._bodies}
        self._masses = [(d["body"], float(d["mass"]), np.asarray(d["com"], dtype=float)) for d in meta["masses"]]
        self._g = np.asarray(meta["gravity_world"], dtype=float)
        self._weight = np.asarray(meta["weight_distal"], dtype=float)
        self._scapula = str(meta["scapula"])
        self._points = {
            k: (meta[k]["body"], np.asarray(meta[k]["point"], dtype=float)) for k in ("gh", "elbow", "wrist")
        }
        self._thorax = np.asarray(meta["thorax_world"], dtype=float)
        self.hand_body, self.hand_point = self._resolve_hand(meta["hand"], hand_point, names)
        self._landmarks = self._resolve_landmarks(landmarks)
        for body in [self._scapula, self.hand_body, *(b for b, _ in self._points.values())]:
            if body not in names:
                raise ValueError(f"surrogate has no pose for body {body!r}")

    # ------------------------------------------------------------------ setup
    @staticmethod
    def _resolve_hand(default, hand_point, names):
        body, point = parse_hand_point(hand_point, default["body"], default["point"])
        if body not in names:
            raise ModelError(f"hand_point body {body!r} is not a moving body of the surrogate ({sorted(names)})")
        return body, point

    @staticmethod
    def _resolve_landmarks(landmarks):
        from ..landmarks import load_landmarks, validate_landmarks

        if landmarks is None:
            return load_landmarks()
        if isinstance(landmarks, str) or hasattr(landmarks, "__fspath__"):
            return load_landmarks(landmarks)
        return validate_landmarks(landmarks, source="landmarks argument")

    # ------------------------------------------------------------------ evaluation
    def _evaluate(self, q: np.ndarray):
        """L, C_JRF, the path lengths and, per tabulated body, its world pose T (4, 4) and dT/dq (7, 4, 4)."""
        nm = len(self.muscles)
        L = np.zeros((nm, N_COORDS))
        C = np.zeros((3, nm))
        lengths = self._length_offset.copy()
        rel = {}
        for blk, spl, mus, cj, unit, bodies, grad in self._groups:
            out = spl.evaluate(q[blk])  # (d+1, channels)
            nl, nc = len(mus), len(cj)
            lengths[mus] += out[0, :nl]
            if grad:
                g0 = nl + 3 * nc + 12 * len(bodies)
                L[mus[:, None], blk[None, :]] = out[0, g0:].reshape(nl, len(blk))
            elif nl:
                L[mus[:, None], blk[None, :]] = out[1:, :nl].T
            if nc:
                cols = out[0, nl : nl + 3 * nc].reshape(3, nc)
                if unit.any():
                    n = np.linalg.norm(cols[:, unit], axis=0)
                    cols[:, unit] /= np.where(n > 0, n, 1.0)
                C[:, cj] = cols
            if bodies:
                poses = out[:, nl + 3 * nc : nl + 3 * nc + 12 * len(bodies)].reshape(len(blk) + 1, len(bodies), 3, 4)
                for b, name in enumerate(bodies):
                    rel[name[0]] = (blk, poses[:, b])
        world: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, ref, _ in self._bodies:
            blk, P = rel[name]
            T = _EYE4.copy()
            T[:3] = P[0]
            dT = _ZERO_DT.copy()
            dT[blk, :3] = P[1:]
            if ref:
                T0, dT0 = world[ref]
                T, dT = T0 @ T, dT0 @ T + T0 @ dT
            world[name] = (T, dT)
        return L, C, lengths, world

    @staticmethod
    def _point(world, body, c):
        T, dT = world[body]
        ch = np.append(c, 1.0)
        return T[:3] @ ch, (dT[:, :3] @ ch).T  # (3,), (3, 7)

    def state(self, q: Sequence[float]) -> ArmState:
        q = self.check_q(q)
        L, C, lengths, world = self._evaluate(q)
        hand, J = self._point(world, self.hand_body, self.hand_point)
        tau = np.zeros(N_COORDS)
        for body, mass, com in self._masses:
            T, dT = world[body]
            tau -= mass * ((dT[:, :3, :3] @ com + dT[:, :3, 3]) @ self._g)
        T_s = world[self._scapula][0]
        lm = [T_s[:3, :3] @ self._landmarks[k] + T_s[:3, 3] for k in ("gf1", "gf2", "gf3")]
        skeleton = {"thorax": self._thorax.copy(), "sc": np.zeros(3)}
        for k, (body, c) in self._points.items():
            T = world[body][0]
            skeleton[k] = T[:3, :3] @ c + T[:3, 3]
        skeleton["hand"] = hand
        state = ArmState(
            q=q.copy(),
            J=J,
            L=L,
            t_min=np.zeros(len(self.muscles)),
            t_max=self.max_isometric_force.copy(),
            C_JRF=C,
            R_0_GF=glenoid_frame(*lm),
            gh_center=skeleton["gh"],
            hand=hand,
            tau_bias=tau,
            coordinates=COORDINATES,
            muscles=self.muscles,
            skeleton=skeleton,
            model_name=self.name,
            weight_distal=self._weight.copy(),
            lengths=lengths,
        )
        return guard_state(state, self._limits)

    def state_limits(self) -> StateLimits:
        """What a physical state of this model can hold (:mod:`~wfs_ros.models.guard`): the exact
        backend's limits, computed when the surrogate was built."""
        return self._limits

    def near_opensim_jump(self, q: Sequence[float]) -> np.ndarray:
        """(m,) bool: muscles whose fit at ``q`` lies in a grid cell next to samples where
        OpenSim's path length jumps or failed (wrapping) or whose gradient was replaced, i.e.
        where the surrogate is smooth but the exact backend is not."""
        q = self.check_q(q)
        out = np.zeros(len(self.muscles), dtype=bool)
        for blk, nodes, rough, mus in self._rough:
            cell = []
            for a, x in enumerate(nodes):
                i = int(np.clip(np.searchsorted(x, q[blk[a]]), 1, len(x) - 1))
                cell.append(slice(i - 1, i + 1))
            out[mus] |= rough[tuple(cell)].reshape(-1, len(mus)).any(axis=0)
        return out

    def grid_postures(self) -> np.ndarray:
        """(n, 7) every grid node of every block (the other coordinates at the base posture)."""
        base = np.asarray(self.meta["q_base"], dtype=float)
        out = []
        for blk, nodes, _, _ in self._rough:
            mesh = np.meshgrid(*nodes, indexing="ij")
            q = np.repeat(base[None, :], mesh[0].size, axis=0)
            for a, j in enumerate(blk):
                q[:, j] = mesh[a].ravel()
            out.append(q)
        return np.clip(np.vstack(out), self.ranges[:, 0], self.ranges[:, 1])

    def muscle_lengths(self, q: Sequence[float]) -> np.ndarray:
        """Fitted path lengths (m) at ``q``: one term per block a muscle crosses."""
        q = self.check_q(q)
        out = self._length_offset.copy()
        for blk, spl, mus, *_ in self._groups:
            if len(mus):
                out[mus] += spl.evaluate(q[blk])[0, : len(mus)]
        return out

    def __repr__(self) -> str:
        return f"SurrogateArmModel({self.name!r})"
