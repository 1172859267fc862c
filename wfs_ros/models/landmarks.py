"""Glenoid-fossa landmarks gf1, gf2, gf3 (paper eq. gh_frame).

The landmarks are three points on the glenoid rim, given in **scapula-body coordinates** of
the OpenSim-convention scapula frame (MoBL-ARMS body ``scapula`` == MyoArm body ``scapula_r``;
both are attached by the same ``acromioclavicular`` joint with the same offsets, see
docs/frames.md).  Metres.

:func:`load_landmarks` reads them from a YAML file (search order in its docstring).
:func:`derive_myoarm_landmarks` re-derives the shipped values from a MyoArm model's scapula mesh with
the documented, reproducible method, so the YAML file can be checked (tests) or regenerated.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from .base import ModelError

LANDMARK_KEYS = ("gf1", "gf2", "gf3")
ENV_VAR = "WFS_GLENOID_LANDMARKS"
_REL = Path("config") / "glenoid_landmarks.yaml"


def landmark_search_paths(path=None) -> list[Path]:
    """Candidate files, in search order (argument, env var, source tree, installed share)."""
    out: list[Path] = []
    if path is not None:
        return [Path(path)]
    env = os.environ.get(ENV_VAR)
    if env:
        return [Path(env)]
    out.append(Path(__file__).resolve().parents[2] / _REL)
    out.append(Path(sys.prefix) / "share" / "wfs_ros" / _REL)
    return out


def load_landmarks(path=None) -> dict[str, np.ndarray]:
    """Load gf1, gf2, gf3 (each (3,), metres, scapula-body coordinates).

    Search order: ``path`` argument -> env ``WFS_GLENOID_LANDMARKS`` ->
    ``<repo>/config/glenoid_landmarks.yaml`` -> ``<sys.prefix>/share/wfs_ros/config/glenoid_landmarks.yaml``.
    An explicit argument or env var that points to a missing file is an error (no fallback).
    Raises :class:`ModelError` if no file is found or the content is malformed.
    """
    import yaml

    candidates = landmark_search_paths(path)
    found = next((p for p in candidates if p.is_file()), None)
    if found is None:
        raise ModelError("glenoid landmark file not found; looked in: " + ", ".join(str(p) for p in candidates))
    try:
        with open(found, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError) as exc:
        raise ModelError(f"cannot read glenoid landmarks {found}: {exc}") from exc
    if isinstance(data, dict) and "landmarks" in data:
        data = data["landmarks"]
    if not isinstance(data, dict):
        raise ModelError(f"{found}: expected a mapping with keys {list(LANDMARK_KEYS)}")
    out: dict[str, np.ndarray] = {}
    for key in LANDMARK_KEYS:
        if key not in data:
            raise ModelError(f"{found}: missing landmark {key!r}")
        try:
            arr = np.asarray(data[key], dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{found}: landmark {key!r} is not numeric: {data[key]!r}") from exc
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ModelError(f"{found}: landmark {key!r} must be 3 finite numbers, got {data[key]!r}")
        out[key] = arr
    return validate_landmarks(out, source=str(found))


def validate_landmarks(lm, source: str = "landmarks") -> dict[str, np.ndarray]:
    """Check a landmark mapping (keys gf1..gf3, (3,) finite, not collinear); return float copies."""
    try:
        out = {k: np.asarray(lm[k], dtype=float).reshape(3).copy() for k in LANDMARK_KEYS}
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{source}: need keys {list(LANDMARK_KEYS)} with 3 numbers each") from exc
    if not all(np.all(np.isfinite(v)) for v in out.values()):
        raise ModelError(f"{source}: landmarks contain NaN or inf")
    a = out["gf2"] - out["gf3"]
    b = out["gf1"] - out["gf3"]
    if (
        np.linalg.norm(np.cross(a, b)) < 1e-8 * max(1e-12, np.linalg.norm(a) * np.linalg.norm(b))
        or min(np.linalg.norm(a), np.linalg.norm(b)) < 1e-6
    ):
        raise ModelError(f"{source}: landmarks are coincident or collinear")
    return out


def derive_myoarm_landmarks(mj_model) -> dict:
    """Re-derive gf1, gf2, gf3 from the ``scapula_r`` mesh of a compiled MyoArm ``mj_model``
    (:func:`~.myoarm.load_myoarm_mjmodel`; method of docs/frames.md).

    1. Mesh vertices -> scapula_r body coordinates (geom pose applied); area-weighted vertex
       normals from the mesh faces.
    2. c = GH centre in scapula_r coordinates (position of body ``scapphant_r``).
    3. Candidates: vertices with |v - c| < 45 mm whose normal faces c (cos >= 0.5).
    4. Seed: the candidate nearest to c among those lying medially of c (unit direction from
       c with -z component > 0.5; this excludes the acromion undersurface above the head).
    5. The glenoid rim = the edge-connected region of candidates grown from the seed.
    6. Least-squares plane of the rim (SVD), normal n oriented towards c; in-plane "up" u =
       scapula +y projected on the plane; in-plane "anterior" a = u x n.
    7. gf3 = rim vertex of minimum u (inferior); gf1 = max of (u - a) (postero-superior);
       gf2 = max of (u + a) (antero-superior).

    Returns a dict with the landmarks, the vertex indices and diagnostics.
    """
    import mujoco

    m = mj_model
    g = m.geom("scapula_r").id
    mid = int(m.geom_dataid[g])
    va, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
    fa, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
    verts = np.asarray(m.mesh_vert[va : va + nv], dtype=float)
    faces = np.asarray(m.mesh_face[fa : fa + nf], dtype=int)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.geom_quat[g])
    vb = verts @ rot.reshape(3, 3).T + m.geom_pos[g]
    fnorm = np.cross(vb[faces[:, 1]] - vb[faces[:, 0]], vb[faces[:, 2]] - vb[faces[:, 0]])
    vnorm = np.zeros_like(vb)
    for k in range(3):
        np.add.at(vnorm, faces[:, k], fnorm)
    vnorm /= np.linalg.norm(vnorm, axis=1)[:, None]
    c = np.array(m.body_pos[m.body("scapphant_r").id], dtype=float)
    p = vb - c
    r = np.linalg.norm(p, axis=1)
    u = p / r[:, None]
    facing = -np.sum(vnorm * u, axis=1)
    cand = (r < 0.045) & (facing >= 0.5)
    medial = cand & (-u[:, 2] > 0.5)
    if not medial.any():
        raise ModelError("scapula mesh: no glenoid candidate vertices found")
    seed = int(np.flatnonzero(medial)[np.argmin(r[medial])])
    nbr: list[set[int]] = [set() for _ in range(nv)]
    for a, b, cc in faces:
        nbr[a].update((b, cc))
        nbr[b].update((a, cc))
        nbr[cc].update((a, b))
    region = {seed}
    stack = [seed]
    while stack:
        i = stack.pop()
        for j in nbr[i]:
            if cand[j] and j not in region:
                region.add(j)
                stack.append(j)
    idx = np.array(sorted(region))
    pts = vb[idx]
    cen = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - cen)
    n = vt[2] if vt[2] @ (c - cen) > 0 else -vt[2]
    up = np.array([0.0, 1.0, 0.0]) - n * n[1]
    up /= np.linalg.norm(up)
    ant = np.cross(up, n)
    uu, aa = (pts - cen) @ up, (pts - cen) @ ant
    i3 = int(np.argmin(uu))
    i1 = int(np.argmax(uu - aa))
    i2 = int(np.argmax(uu + aa))
    return {
        "gf1": pts[i1].copy(),
        "gf2": pts[i2].copy(),
        "gf3": pts[i3].copy(),
        "vertex_index": {"gf1": int(idx[i1]), "gf2": int(idx[i2]), "gf3": int(idx[i3])},
        "rim_vertices": idx,
        "rim_centroid": cen,
        "rim_normal": n,
        "gh_center": c,
    }
