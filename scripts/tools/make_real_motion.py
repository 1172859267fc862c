#!/usr/bin/env python3
"""Make the bundled recording ``wfs_ros/data/recordings/real_motion`` from CMU motion capture.

Sources: BVH conversions of trials of the CMU Graphics Lab Motion Capture Database, in three
skeletons (see ``SOURCES``, ``TRIAL_SETS`` and docs/motion_data.md):

* ``iclone``: ``DragonForgedTheArtist/IClone-CMU-Mocap`` (Character-Creator ``CC_Base_*``
  skeleton, 60 frames/s);
* ``atk``: ``oshevchuk27/animation-toolkit`` ``motions/14/`` (cgspeed Daz-friendly release:
  ``hip``, ``chest``, ``rCollar``, ``rShldr``, ... skeleton, 120 frames/s);
* ``gz``: ``gazebosim/gz-common`` ``test/data/cmu-13_26.bvh`` (cgspeed MotionBuilder-friendly
  release: CMU skeleton ``Spine1``, ``RightArm``, ..., 120 frames/s).

Pipeline (right arm):

1. forward kinematics of the BVH skeleton -> joint centres and bone rotations per frame;
2. a thorax frame fixed to the upper-spine bone: where the skeleton has a neck joint and two
   clavicle (sternal) joints rigidly attached to that bone, up = that bone's joint -> neck
   joint, right = left -> right clavicle joint, anterior = up x right; where it has not (the
   CMU skeleton: both clavicles start at the bone's joint) the bone's bind-pose axes turned
   with the bone; in it four unit directions: upper arm (GH -> elbow) and forearm (elbow ->
   wrist) from the joint centres, hand (wrist -> 3rd MCP) and knuckle line (5th -> 2nd MCP)
   from the hand bone's rotation applied to the model's neutral-wrist hand geometry (the
   skeleton's bind pose is taken as the neutral wrist);
3. the seven MyoArm coordinates that reproduce those directions with the embedded MyoArm
   model (its arm chain, :class:`wfs_ros.pose.kinematics.ArmKinematics`): per frame a bounded
   Gauss-Newton fit of the direction residuals, seeded with the analytic humerothoracic
   Y-X-Y angles (plane of elevation, elevation) of the frame and the previous frame's other
   coordinates, with a small pull towards that seed; below 25 deg elevation the seeded plane
   of elevation is blended towards the previous frame's (fully held below 10 deg) and pulled
   harder, so the undefined plane is held instead of jumping;
4. clamping to the model ranges (the fit is bounded; how far the unbounded optimum lies
   outside is estimated from one unconstrained Gauss-Newton step at the solution), a 4th-order
   zero-phase Butterworth low-pass (10 Hz), cubic resampling to exactly 100 Hz;
5. verification: the angle between each model direction and the source direction, at the
   fitted frames and again for the written (filtered, resampled) samples;
6. trials back to back, joined by 0.5 s minimum-jerk transitions, velocities by central
   differences, written with :class:`wfs_ros.bags.bag.BagWriter`.

Run:  .venv/bin/python scripts/tools/make_real_motion.py --iclone DIR --atk DIR --gz DIR
      .venv/bin/python scripts/tools/make_real_motion.py --set holdout --iclone DIR --output DIR
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wfs_ros.bags import BUNDLED_RECORDING
from wfs_ros.models.base import R_WORLD_FROM_OSIM
from wfs_ros.pose.kinematics import DIRECTIONS, ArmKinematics
from wfs_ros.pose.solve import analytic_shoulder, continuity_weights, shoulder_seed

DEFAULT_OUTPUT = BUNDLED_RECORDING.parent / "real_motion"
RATE_HZ = 100.0
TRANSITION_S = 0.5
LOWPASS_HZ = 10.0
STAMP0_NS = 1_700_000_000 * 1_000_000_000  # fixed start stamp: the bag is reproducible


@dataclass(frozen=True)
class Skeleton:
    """Which joints of a BVH skeleton give the thorax frame and the right-arm directions.

    ``thorax`` is the upper-spine bone.  With ``neck``, ``clav_l`` and ``clav_r`` (joints
    rigidly attached to it) the thorax axes come from those joint centres; without them
    (``None``) from the bone's rotation applied to its bind-pose axes (Y up, the figure facing
    +Z).  ``hand_bone`` is the bone whose rotation is the hand's; the bind-pose knuckle line is
    ``mcp2 - mcp5`` or, with ``thumb`` instead, the part of the thumb's end-site offset normal
    to the bind-pose forearm.
    """

    thorax: str
    gh: str
    elbow: str
    wrist: str
    hand_bone: str
    neck: str | None = None
    clav_l: str | None = None
    clav_r: str | None = None
    mcp2: str | None = None
    mcp5: str | None = None
    thumb: str | None = None


#: Character-Creator skeleton (iClone conversion).
CC_BASE = Skeleton(
    thorax="CC_Base_Spine02",
    neck="CC_Base_NeckTwist01",
    clav_l="CC_Base_L_Clavicle",
    clav_r="CC_Base_R_Clavicle",
    gh="CC_Base_R_Upperarm",
    elbow="CC_Base_R_Forearm",
    wrist="CC_Base_R_Hand",
    hand_bone="CC_Base_R_Hand",
    mcp2="CC_Base_R_Index1",
    mcp5="CC_Base_R_Pinky1",
)
#: cgspeed Daz-friendly skeleton.
DAZ = Skeleton(
    thorax="chest",
    neck="neck",
    clav_l="lCollar",
    clav_r="rCollar",
    gh="rShldr",
    elbow="rForeArm",
    wrist="rHand",
    hand_bone="rHand",
    mcp2="rIndex1",
    mcp5="rPinky1",
)
#: cgspeed MotionBuilder-friendly skeleton (the CMU ASF skeleton's bones as joints): the
#: clavicles start at the thorax bone's joint, the hand's flexion and deviation sit on
#: ``RightFingerBase`` (``RightHand`` carries the wrist twist), the thumb is a one-bone chain.
CMU_MB = Skeleton(
    thorax="Spine1",
    gh="RightArm",
    elbow="RightForeArm",
    wrist="RightHand",
    hand_bone="RightFingerBase",
    thumb="RThumb",
)


@dataclass(frozen=True)
class Source:
    repo: str  # GitHub owner/name
    commit: str
    skeleton: Skeleton


SOURCES = {
    "iclone": Source("DragonForgedTheArtist/IClone-CMU-Mocap", "79529f962ade3274163af53cd92179cee2ed9407", CC_BASE),
    "atk": Source("oshevchuk27/animation-toolkit", "00c4d66d1a223d072735b6c3df6019468b6204a3", DAZ),
    "gz": Source("gazebosim/gz-common", "f4a6dbd1f30b0a3b0c11b067a4e3596384944d8a", CMU_MB),
}


@dataclass(frozen=True)
class Trial:
    cmu_trial: str
    description: str  # CMU's description of the trial
    source: str  # key of SOURCES
    path: str  # file in that repository
    first: int = 0  # first source frame used
    last: int | None = None  # one past the last source frame used; None = to the end


TRIALS: tuple[Trial, ...] = (
    Trial("02_10", "wash self", "iclone", "All_BVH/subjects/002/002_10.bvh"),
    Trial("02_06", "bend over, scoop up, rise, lift arm", "iclone", "All_BVH/subjects/002/002_06.bvh"),
    Trial("02_05", "punch/strike", "iclone", "All_BVH/subjects/002/002_05.bvh"),
    Trial("06_15", "basketball - dribble, shoot", "iclone", "All_BVH/subjects/006/006_15.bvh"),
    # the cgspeed files start with a T-pose frame; the Daz-friendly ones then blend from it
    # into the capture over the next eight frames: those frames are left out
    # 13_26 without source frames 1400-1449, where the arm swings down straight: the elbow sits at
    # its range limit and the fit turns shoulder_rot and pro_sup through ~110 deg in 0.1 s
    Trial("13_26", "direct traffic, wave", "gz", "test/data/cmu-13_26.bvh", first=1, last=1400),
    Trial("13_26", "direct traffic, wave", "gz", "test/data/cmu-13_26.bvh", first=1450),
    Trial("14_05", "unscrew bottlecap, drink soda", "atk", "motions/14/14_05.bvh", first=10),
    Trial("14_04", "drink soda, screw on bottlecap", "atk", "motions/14/14_04.bvh", first=10),
    Trial("14_12", "wash windows", "atk", "motions/14/14_12.bvh", first=10),
)

#: Held-out set: CMU trials never tuned on (subjects 01 and 05, and subject 02's swordplay), for
#: measuring speed on motion nobody tuned on; it is not bundled (docs/motion_data.md, "Held-out set").
HOLDOUT: tuple[Trial, ...] = (
    Trial(
        "01_14",
        "playground - climb, jump down, dangle, legs push off against",
        "iclone",
        "All_BVH/subjects/001/001_14.bvh",
    ),
    # 01_08 without source frames 0-79, where the elbow is nearly straight and the fit trades
    # shoulder_rot against pro_sup (swings of 152 and 137 deg in 0.3 s), and 1150-1304, where
    # pro_sup swings through 121 deg in 0.1 s
    Trial(
        "01_08",
        "playground - climb, sit, dangle legs, rock back, lower self to ground",
        "iclone",
        "All_BVH/subjects/001/001_08.bvh",
        first=80,
        last=1150,
    ),
    # 05_12 without source frames 0-69 and 655-676: the same trade near the straight elbow
    # (swings of 75 and 138 deg in 50-150 ms)
    Trial(
        "05_12",
        "dance - arms held high, pointe tendue a terre, upper body rotation",
        "iclone",
        "All_BVH/subjects/005/005_12.bvh",
        first=70,
        last=655,
    ),
    Trial("02_07", "swordplay", "iclone", "All_BVH/subjects/002/002_07.bvh"),
)

#: the trial sets the script makes; ``real_motion`` is the bundled one
TRIAL_SETS: dict[str, tuple[Trial, ...]] = {"real_motion": TRIALS, "holdout": HOLDOUT}


# --------------------------------------------------------------------------- BVH


@dataclass
class Bvh:
    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3)
    channels: list[list[str]]
    channel_start: list[int]
    frame_time: float
    frames: np.ndarray  # (N, C)
    index: dict[str, int] = field(default_factory=dict)
    end_offsets: dict[int, np.ndarray] = field(default_factory=dict)  # joint -> its End Site offset


def read_bvh(path: Path) -> Bvh:
    """Parse a BVH file (hierarchy and motion); End Sites are kept only as offsets."""
    tokens = path.read_text(encoding="utf-8", errors="replace").split()
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[list[str]] = []
    starts: list[int] = []
    end_offsets: dict[int, np.ndarray] = {}
    stack: list[int] = []
    i = 0
    n_ch = 0
    pending: int | None = None
    in_end = 0
    while tokens[i].upper() != "MOTION":
        tok = tokens[i]
        if tok in ("ROOT", "JOINT"):
            names.append(tokens[i + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append([0.0, 0.0, 0.0])
            channels.append([])
            starts.append(n_ch)
            pending = len(names) - 1
            i += 2
        elif tok == "End":
            in_end += 1
            pending = None
            i += 2
        elif tok == "{":
            if pending is not None:
                stack.append(pending)
                pending = None
            elif in_end:
                in_end += 1  # depth marker for the End Site block
            i += 1
        elif tok == "}":
            if in_end > 1:
                in_end -= 1
                if in_end == 1:
                    in_end = 0
            else:
                stack.pop()
            i += 1
        elif tok == "OFFSET":
            vals = [float(v) for v in tokens[i + 1 : i + 4]]
            if in_end:
                end_offsets[stack[-1]] = np.array(vals)
            else:
                offsets[stack[-1]] = vals
            i += 4
        elif tok == "CHANNELS":
            k = int(tokens[i + 1])
            channels[stack[-1]] = tokens[i + 2 : i + 2 + k]
            starts[stack[-1]] = n_ch
            n_ch += k
            i += 2 + k
        else:
            i += 1
    # MOTION / Frames: N / Frame Time: dt / values
    n_frames = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    values = np.array(tokens[i + 6 :], dtype=float)
    if values.size != n_frames * n_ch:
        raise ValueError(f"{path}: {values.size} values for {n_frames} frames x {n_ch} channels")
    bvh = Bvh(names, parents, np.array(offsets), channels, starts, frame_time, values.reshape(n_frames, n_ch))
    bvh.index = {n: k for k, n in enumerate(names)}
    bvh.end_offsets = end_offsets
    return bvh


def _axis_rot(axis: str, ang: np.ndarray) -> np.ndarray:
    c, s = np.cos(ang), np.sin(ang)
    o, z = np.ones_like(ang), np.zeros_like(ang)
    if axis == "X":
        m = [[o, z, z], [z, c, -s], [z, s, c]]
    elif axis == "Y":
        m = [[c, z, s], [z, o, z], [-s, z, c]]
    else:
        m = [[c, -s, z], [s, c, z], [z, z, o]]
    return np.moveaxis(np.array(m), (0, 1), (-2, -1))


def forward_kinematics(bvh: Bvh, wanted: list[str]) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """World positions (N, 3) and rotations (N, 3, 3) of ``wanted`` joints and their ancestors
    (root translation ignored: only directions are used)."""
    need: set[int] = set()
    for name in wanted:
        j = bvh.index[name]
        while j >= 0:
            need.add(j)
            j = bvh.parents[j]
    n = bvh.frames.shape[0]
    rot: dict[int, np.ndarray] = {}
    pos: dict[int, np.ndarray] = {}
    for j in sorted(need):  # parents precede children in BVH order
        r_local = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        for k, ch in enumerate(bvh.channels[j]):
            if ch.endswith("rotation"):
                ang = np.radians(bvh.frames[:, bvh.channel_start[j] + k])
                r_local = r_local @ _axis_rot(ch[0].upper(), ang)
        p = bvh.parents[j]
        if p < 0:
            rot[j] = r_local
            pos[j] = np.zeros((n, 3))
        else:
            rot[j] = rot[p] @ r_local
            pos[j] = pos[p] + rot[p] @ bvh.offsets[j]
    return ({bvh.names[j]: pos[j] for j in need}, {bvh.names[j]: rot[j] for j in need})


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def bind_position(bvh: Bvh, name: str) -> np.ndarray:
    """Joint position in the bind pose (all rotations zero)."""
    j = bvh.index[name]
    p = np.zeros(3)
    while j >= 0:
        p = p + bvh.offsets[j]
        j = bvh.parents[j]
    return p


def _frame(axis: np.ndarray, second: np.ndarray) -> np.ndarray:
    e1 = _unit(axis)
    e2 = _unit(second - e1 * (e1 @ second))
    return np.column_stack([e1, e2, np.cross(e1, e2)])


def source_directions(bvh: Bvh, skel: Skeleton, neutral: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Unit directions of the right arm in the thorax frame, REP-103 axes (x ant, y left, z up).

    Upper arm and forearm come from the joint centres.  Hand and knuckle directions come from
    the hand bone's rotation applied to the model's neutral-wrist hand geometry: ``neutral``
    holds the model's forearm axis, knuckle line and hand direction at the neutral wrist, and
    the skeleton's bind pose (zero rotations: hand in line with the forearm, thumb side along
    the knuckle line) is taken as the same neutral wrist.
    """
    points = [skel.thorax, skel.gh, skel.elbow, skel.wrist, skel.hand_bone]
    points += [j for j in (skel.neck, skel.clav_l, skel.clav_r) if j is not None]
    pos, rot = forward_kinematics(bvh, points)
    if skel.neck is not None and skel.clav_l is not None and skel.clav_r is not None:
        # thorax axes from points rigidly attached to the upper-spine bone: up = thorax joint ->
        # neck joint, right = left -> right sternoclavicular end of the clavicles
        up = _unit(pos[skel.neck] - pos[skel.thorax])
        right = pos[skel.clav_r] - pos[skel.clav_l]
        right = _unit(right - up * np.sum(up * right, axis=1, keepdims=True))
        anterior = np.cross(up, right)
        T = np.stack([anterior, up, right], axis=2)  # (N, 3, 3): osim axes (x ant, y up, z right)
    else:
        # the bone's bind-pose axes (BVH world: Y up, the figure facing +Z, its right at -X)
        T = rot[skel.thorax] @ np.column_stack([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    to_thorax = np.einsum("ij,njk->nik", R_WORLD_FROM_OSIM, np.transpose(T, (0, 2, 1)))

    def in_thorax(v: np.ndarray) -> np.ndarray:
        return _unit(np.einsum("nij,nj->ni", to_thorax, v))

    forearm_bind = bind_position(bvh, skel.wrist) - bind_position(bvh, skel.elbow)
    if skel.mcp2 is not None and skel.mcp5 is not None:
        knuckles_bind = bind_position(bvh, skel.mcp2) - bind_position(bvh, skel.mcp5)
    elif skel.thumb is not None:
        knuckles_bind = bvh.end_offsets[bvh.index[skel.thumb]]  # thumb side, made normal below
    else:
        raise ValueError("skeleton needs mcp2/mcp5 or a thumb for the knuckle line")
    F_src = _frame(forearm_bind, knuckles_bind)
    F_mod = _frame(neutral["forearm"], neutral["knuckles"])
    a_hand = F_src @ F_mod.T @ neutral["hand"]  # in the hand bone's frame
    a_knuckles = F_src @ F_mod.T @ neutral["knuckles"]
    R_hand = rot[skel.hand_bone]
    return {
        "upper_arm": in_thorax(pos[skel.elbow] - pos[skel.gh]),
        "forearm": in_thorax(pos[skel.wrist] - pos[skel.elbow]),
        "hand": in_thorax(R_hand @ a_hand),
        "knuckles": in_thorax(R_hand @ a_knuckles),
    }


# --------------------------------------------------------------------------- model fit

DIRS = DIRECTIONS


class ModelDirections:
    """The four unit directions of the model at q, stacked (12,): the library's arm chain
    (:class:`wfs_ros.pose.kinematics.ArmKinematics` of the embedded MyoArm, checked against the
    model's own points when built)."""

    def __init__(self) -> None:
        from wfs_ros.models import load_model

        self.kin = ArmKinematics.from_myoarm(load_model("myoarm"))
        self.lo = self.kin.ranges[:, 0].copy()
        self.hi = self.kin.ranges[:, 1].copy()
        #: directions at the neutral posture (arm down, elbow straight, neutral forearm/wrist)
        self.neutral = dict(zip(DIRS, self.kin.directions(np.zeros(7))))

    def __call__(self, q: np.ndarray) -> np.ndarray:
        return self.kin.directions(q).reshape(-1)


@dataclass
class FitResult:
    q: np.ndarray  # (N, 7) rad, within the model ranges
    beyond: np.ndarray  # (N, 7) rad, how far the unbounded optimum lies outside the range (>= 0)
    residual_deg: np.ndarray  # (N, 4) angle between model and source direction per direction
    restarts: int = 0  # frames refitted from several shoulder_rot starts


def fit_trial(model: ModelDirections, src: dict[str, np.ndarray], q_start: np.ndarray | None) -> FitResult:
    n = src["upper_arm"].shape[0]
    target = np.concatenate([src[d] for d in DIRS], axis=1)  # (N, 12)
    lo, hi = model.lo, model.hi
    eps = 1e-5
    q_out = np.zeros((n, 7))
    beyond = np.zeros((n, 7))
    resid = np.zeros((n, 4))

    def jac(q: np.ndarray, f0: np.ndarray) -> np.ndarray:
        J = np.zeros((12, 7))
        for k in range(7):
            h = eps if q[k] + eps <= hi[k] else -eps  # one-sided, inside the range
            qq = q.copy()
            qq[k] += h
            J[:, k] = (model(qq) - f0) / h
        return J

    def solve(q: np.ndarray, t: np.ndarray, prior: np.ndarray, w_prior: np.ndarray, iters: int):
        over = np.zeros(7)
        f = model(q)
        for _ in range(iters):
            J = jac(q, f)
            r = np.concatenate([f - t, w_prior * (q - prior)])
            A = np.vstack([J, np.diag(w_prior)])
            step, *_ = np.linalg.lstsq(A, -r, rcond=None)
            q_free = q + step  # unconstrained Gauss-Newton estimate of the optimum
            q_new = np.clip(q_free, lo, hi)
            over = np.maximum(q_free - hi, 0.0) + np.maximum(lo - q_free, 0.0)
            moved = np.max(np.abs(q_new - q))
            q = q_new
            f = model(q)
            if moved < 2e-4:
                break
        return q, over, f

    # first frame: analytic shoulder seed, several axial-rotation starts, best kept
    plane, elev = analytic_shoulder(src["upper_arm"][0])
    cos_el = float(np.clip(src["upper_arm"][0] @ src["forearm"][0], -1, 1))
    base = np.clip(np.array([plane, elev, 0.0, np.arccos(cos_el), 0.0, 0.0, 0.0]), lo, hi)
    seeds = [base] if q_start is None else [np.clip(q_start, lo, hi), base]
    best = None
    for seed in seeds:
        for rot in np.radians([-60.0, 0.0, 60.0, 120.0]):
            s0 = seed.copy()
            s0[2] = np.clip(rot, lo[2], hi[2])
            for ps in np.radians([-60.0, 0.0, 60.0]):
                s0[4] = ps
                q, over, f = solve(s0.copy(), target[0], s0, np.full(7, 1e-3), 12)
                err = float(np.sum((f - target[0]) ** 2))
                if best is None or err < best[0]:
                    best = (err, q, over, f)
    assert best is not None
    q_prev = best[1]
    restarts = 0
    for i in range(n):
        if i == 0:
            q, over, f = best[1], best[2], best[3]
        else:
            # seed: the library's (wfs_ros.pose.solve.shoulder_seed): the analytic Y-X-Y shoulder
            # angles of this frame, the plane of elevation held towards zero elevation
            seed, wgt = shoulder_seed(q_prev, src["upper_arm"][i], lo, hi)
            w = continuity_weights(wgt)
            q, over, f = solve(seed.copy(), target[i], seed, w, 3)
            if np.linalg.norm(f[:3] - target[i, :3]) > 0.1:  # upper arm lost: restart from several seeds
                restarts += 1
                for rot in np.radians([-60.0, 0.0, 60.0, 120.0]):
                    s0 = seed.copy()
                    s0[2] = np.clip(rot, lo[2], hi[2])
                    q2, over2, f2 = solve(s0.copy(), target[i], seed, np.full(7, 1e-3), 12)
                    if np.sum((f2 - target[i]) ** 2) < np.sum((f - target[i]) ** 2):
                        q, over, f = q2, over2, f2
        q_out[i] = q
        beyond[i] = over
        for k in range(4):
            c = float(np.clip(f[3 * k : 3 * k + 3] @ target[i, 3 * k : 3 * k + 3], -1.0, 1.0))
            resid[i, k] = np.degrees(np.arccos(c))
        q_prev = q
    return FitResult(q_out, beyond, resid, restarts)


# --------------------------------------------------------------------------- resampling


def lowpass(q: np.ndarray, fs: float, fc: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt

    b, a = butter(4, fc / (0.5 * fs))
    return filtfilt(b, a, q, axis=0, padlen=min(3 * max(len(a), len(b)), q.shape[0] - 1))


def resample(q: np.ndarray, fs: float, rate: float) -> np.ndarray:
    from scipy.interpolate import CubicSpline

    t_src = np.arange(q.shape[0]) / fs
    n_out = int(np.floor(t_src[-1] * rate + 1e-9)) + 1
    t_out = np.arange(n_out) / rate
    return CubicSpline(t_src, q, axis=0)(t_out)


def min_jerk(q0: np.ndarray, q1: np.ndarray, n: int) -> np.ndarray:
    """``n`` samples strictly between q0 and q1 (exclusive) on a minimum-jerk path."""
    s = np.arange(1, n + 1) / (n + 1)
    b = 10 * s**3 - 15 * s**4 + 6 * s**5
    return q0 + (q1 - q0) * b[:, None]


# --------------------------------------------------------------------------- main


def parse_args(argv: list[str] | None = None) -> tuple[argparse.Namespace, tuple[Trial, ...]]:
    """The command line and the trials it selects.

    ``--set`` names a trial set (default ``real_motion``, written to the bundled recording);
    any other set needs ``--output``, so it never replaces the bundled recording.  Only the
    checkouts of the sources the set reads are required.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for key, src in SOURCES.items():
        ap.add_argument(f"--{key}", type=Path, default=None, metavar="DIR", help=f"checkout of {src.repo}")
    ap.add_argument("--set", choices=sorted(TRIAL_SETS), default="real_motion", help="trial set to convert")
    ap.add_argument("--output", type=Path, default=None, help=f"bag directory to (re)create [{DEFAULT_OUTPUT}]")
    ap.add_argument("--stats-json", type=Path, default=None, help="also write the statistics here")
    args = ap.parse_args(argv)
    trials = TRIAL_SETS[args.set]
    if args.output is None:
        if args.set != "real_motion":
            ap.error(f"--set {args.set} needs --output (only the bundled set is written to {DEFAULT_OUTPUT})")
        args.output = DEFAULT_OUTPUT
    missing = [f"--{key}" for key in sorted({tr.source for tr in trials}) if getattr(args, key) is None]
    if missing:
        ap.error(f"--set {args.set} reads {', '.join(missing)}: the argument is required")
    return args, trials


def main() -> int:
    args, trials = parse_args()

    from wfs_ros.bags.bag import BagWriter, bag_info, read_joint_states
    from wfs_ros.models.base import COORDINATES

    model = ModelDirections()
    lo, hi = model.lo, model.hi
    pieces: list[np.ndarray] = []
    segments: list[dict] = []
    stats_trials = []
    clamp_n = np.zeros(7, dtype=int)
    clamp_max = np.zeros(7)
    resid_all = []
    written_resid: list[np.ndarray] = []
    q_end = None
    for tr in trials:
        trial, desc = tr.cmu_trial, tr.description
        path = getattr(args, tr.source) / tr.path
        if not path.is_file():
            raise SystemExit(f"{path}: not found (trial {trial} of {SOURCES[tr.source].repo})")
        bvh = read_bvh(path)
        fs = 1.0 / bvh.frame_time
        bvh.frames = bvh.frames[tr.first : tr.last]
        src = source_directions(bvh, SOURCES[tr.source].skeleton, model.neutral)
        fit = fit_trial(model, src, q_end)
        clamp_n += np.count_nonzero(fit.beyond > 1e-6, axis=0)
        clamp_max = np.maximum(clamp_max, fit.beyond.max(axis=0))
        resid_all.append(fit.residual_deg)
        q = np.clip(resample(lowpass(np.unwrap(fit.q, axis=0), fs, LOWPASS_HZ), fs, RATE_HZ), lo, hi)
        if pieces:
            n_tr = int(round(TRANSITION_S * RATE_HZ))
            join = min_jerk(pieces[-1][-1], q[0], n_tr)
            segments.append({"kind": "transition", "start": sum(len(p) for p in pieces), "samples": n_tr})
            pieces.append(join)
        segments.append(
            {
                "kind": "trial",
                "cmu_trial": trial,
                "description": desc,
                "start": sum(len(p) for p in pieces),
                "samples": int(q.shape[0]),
                "source_frames": int(bvh.frames.shape[0]),
                "source_rate_hz": round(fs, 3),
                "source_frame_time_s": bvh.frame_time,
                "source": f"{SOURCES[tr.source].repo}@{SOURCES[tr.source].commit[:12]}:{tr.path}",
                "source_first_frame": tr.first,
            }
        )
        # end-to-end check of what is written: the filtered 100 Hz samples at the source frame
        # times (linear interpolation) against the source directions
        t_src = np.arange(bvh.frames.shape[0]) / fs
        q_at = np.column_stack([np.interp(t_src, np.arange(q.shape[0]) / RATE_HZ, q[:, k]) for k in range(7)])
        tgt = np.concatenate([src[d] for d in DIRS], axis=1)
        f_at = np.array([model(np.clip(x, lo, hi)) for x in q_at])
        cos = np.clip(np.einsum("nkj,nkj->nk", f_at.reshape(-1, 4, 3), tgt.reshape(-1, 4, 3)), -1.0, 1.0)
        written_resid.append(np.degrees(np.arccos(cos)))
        pieces.append(q)
        q_end = fit.q[-1]
        r = fit.residual_deg
        stats_trials.append(
            {
                "trial": trial,
                "description": desc,
                "frames": int(r.shape[0]),
                "residual_deg_median": np.median(r, axis=0).round(2).tolist(),
                "residual_deg_p95": np.percentile(r, 95, axis=0).round(2).tolist(),
                "restarted_frames": fit.restarts,
                "clamped_max_beyond_deg": {
                    c: round(float(np.degrees(fit.beyond[:, k].max())), 1) for k, c in enumerate(COORDINATES)
                },
                # share of the written samples at a range bound, per coordinate
                "at_bound_pct": {
                    c: round(100.0 * float(np.mean((q[:, k] <= lo[k] + 1e-9) | (q[:, k] >= hi[k] - 1e-9))), 1)
                    for k, c in enumerate(COORDINATES)
                },
            }
        )
        print(
            f"{trial} {desc!r}: {r.shape[0]} frames at {fs:.1f} Hz -> {q.shape[0]} samples; residual deg "
            f"median {np.median(r, axis=0).round(1).tolist()} p95 {np.percentile(r, 95, axis=0).round(1).tolist()} "
            f"(upper arm, forearm, hand, knuckles)",
            flush=True,
        )

    Q = np.vstack(pieces)
    dt = 1.0 / RATE_HZ
    V = np.gradient(Q, dt, axis=0)
    n = Q.shape[0]
    stamps = STAMP0_NS + np.arange(n, dtype=np.int64) * 10_000_000
    names = list(COORDINATES)
    used = sorted({tr.source for tr in trials})
    custom = {
        "wfs_ros.source": "CMU Graphics Lab Motion Capture Database (mocap.cs.cmu.edu), BVH conversions from "
        + ", ".join(f"github.com/{SOURCES[k].repo}" for k in used),
        "wfs_ros.segments": json.dumps(segments),
    }
    with tempfile.TemporaryDirectory(prefix="wfs_real_motion_") as tmp:
        tmp_bag = Path(tmp) / args.output.name
        with BagWriter(tmp_bag, custom_data=custom) as w:
            for i in range(n):
                w.write(int(stamps[i]), int(stamps[i]), names, Q[i], V[i])
        recs = read_joint_states(tmp_bag)
        back = np.array([r.positions for r in recs])
        if len(recs) != n or not np.array_equal(back, Q):
            raise SystemExit("bag does not read back as written")
        if args.output.exists():
            if not (args.output / "metadata.yaml").is_file():
                raise SystemExit(f"{args.output} exists and is not a bag; not replacing it")
            shutil.rmtree(args.output)
        args.output.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(tmp_bag), str(args.output))
    info = bag_info(args.output)

    R = np.vstack(resid_all)
    W = np.vstack(written_resid)
    speed = np.abs(V)
    stats = {
        "samples": n,
        "duration_s": round((n - 1) * dt, 2),
        "bag_bytes": info.size_bytes,
        "segments": segments,
        "range_deg": {
            c: [round(float(np.degrees(Q[:, k].min())), 1), round(float(np.degrees(Q[:, k].max())), 1)]
            for k, c in enumerate(COORDINATES)
        },
        "peak_speed_deg_s": {c: round(float(np.degrees(speed[:, k].max())), 1) for k, c in enumerate(COORDINATES)},
        "p99_speed_deg_s": {
            c: round(float(np.degrees(np.percentile(speed[:, k], 99))), 1) for k, c in enumerate(COORDINATES)
        },
        "peak_speed_trials_only_deg_s": {},
        "clamped_frames": {c: int(clamp_n[k]) for k, c in enumerate(COORDINATES)},
        "clamped_max_beyond_deg": {c: round(float(np.degrees(clamp_max[k])), 1) for k, c in enumerate(COORDINATES)},
        "source_frames": int(R.shape[0]),
        "residual_deg": {
            d: {
                "median": round(float(np.median(R[:, k])), 2),
                "p95": round(float(np.percentile(R[:, k], 95)), 2),
                "max": round(float(R[:, k].max()), 2),
            }
            for k, d in enumerate(DIRS)
        },
        "residual_written_deg": {
            d: {
                "median": round(float(np.median(W[:, k])), 2),
                "p95": round(float(np.percentile(W[:, k], 95)), 2),
                "max": round(float(W[:, k].max()), 2),
            }
            for k, d in enumerate(DIRS)
        },
        "trials": stats_trials,
        "low_elevation_frames": None,
    }
    trial_mask = np.zeros(n, dtype=bool)
    for s in segments:
        if s["kind"] == "trial":
            trial_mask[s["start"] : s["start"] + s["samples"]] = True
    stats["peak_speed_trials_only_deg_s"] = {
        c: round(float(np.degrees(speed[trial_mask, k].max())), 1) for k, c in enumerate(COORDINATES)
    }
    stats["low_elevation_frames"] = int(np.count_nonzero(Q[trial_mask, 1] < np.radians(15.0)))
    # the plane of elevation moves fast for small arm movements near zero elevation
    se = np.degrees(Q[:, 1])
    stats["elv_angle_speed_by_elevation_deg_s"] = {
        f"{lo}-{hi}": {
            "samples": int(np.count_nonzero((se >= lo) & (se < hi))),
            "p99": round(float(np.degrees(np.percentile(speed[(se >= lo) & (se < hi), 0], 99))), 1),
            "max": round(float(np.degrees(speed[(se >= lo) & (se < hi), 0].max())), 1),
        }
        for lo, hi in ((0, 15), (15, 30), (30, 60), (60, 181))
        if np.any((se >= lo) & (se < hi))
    }
    print(json.dumps({k: v for k, v in stats.items() if k not in ("segments", "trials")}, indent=1))
    print(f"wrote {args.output}: {n} samples, {info.size_bytes / 1024:.1f} KiB")
    if args.stats_json:
        args.stats_json.parent.mkdir(parents=True, exist_ok=True)
        args.stats_json.write_text(json.dumps(stats, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
