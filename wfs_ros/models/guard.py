"""Plausibility guard of an :class:`~wfs_ros.models.base.ArmState`: no physically impossible entry
is passed on silently.

Every backend hands its state through :func:`guard_state` with the :class:`StateLimits` of its
model (how each backend derives them: docs/surrogate.md, "The guard").  Checked per muscle:

* its row of ``L``: finite and ``|L_ij| <= moment_arm[i, j]`` (a bound from the model's geometry);
* its musculotendon length (if the state carries lengths): finite and within ``length[i]``;
* its ``C_JRF`` column: finite; a zero column for a muscle that does not cross the GH joint, a
  unit vector for one that crosses it once (``cjrf_kind`` 0 / 1; kind 2: norm at most 2).

Rules.  A unit column whose norm is off by more than :data:`UNIT_TOL` and at most
:data:`RENORM_TOL` is renormalised (its direction is kept).  A muscle with any other finding is *left out*: its row of
``L`` and its column of ``C_JRF`` are set to 0 and ``t_min = t_max = 0``.  Tension 0 was
admissible for every muscle (``t_min`` is 0 with constant forces), so the wrench set computed
without it is a subset of the one with it: the guard can make a capacity smaller, never larger.
Non-finite kinematics (``J``, hand, GH centre, glenoid frame, ``tau_bias``) cannot be repaired:
:class:`~wfs_ros.models.base.ModelError`.  What was found and done is in the returned state's
``guard_issues`` (one text per finding), for the caller to report.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .base import ArmState, ModelError

#: largest |norm - 1| of a C_JRF column that is a unit vector (the exact backend's are exact;
#: the surrogate renormalises them)
UNIT_TOL = 1e-3
#: a unit column off by at most this is renormalised; farther off (a path crossing the GH joint
#: several times where it crosses once: a failed wrap) the muscle is left out
RENORM_TOL = 0.1
#: bound (m/rad) of a moment arm about a coordinate the muscle's path does not cross (its length
#: does not depend on it: finite-difference noise only, ~1e-5 m/rad)
NOT_CROSSED = 1e-4


@dataclass(frozen=True)
class StateLimits:
    """What a physical :class:`ArmState` of one model can hold (SI units)."""

    moment_arm: np.ndarray  # (m, 7) m/rad: bound on |L|
    length: np.ndarray  # (m, 2) m: plausible musculotendon length range
    cjrf_kind: np.ndarray  # (m,) int: 0 zero column, 1 unit column, 2 several GH crossings

    def __post_init__(self):
        ma, ln, ck = (np.asarray(x) for x in (self.moment_arm, self.length, self.cjrf_kind))
        m = ma.shape[0]
        if ma.ndim != 2 or ln.shape != (m, 2) or ck.shape != (m,):
            raise ValueError("state limits: moment_arm (m, 7), length (m, 2) and cjrf_kind (m,) do not match")
        if not (np.all(ma > 0) and np.all(ln[:, 0] < ln[:, 1])):
            raise ValueError("state limits must be positive bounds and increasing ranges")

    def to_json_dict(self) -> dict:
        return {
            "moment_arm": np.asarray(self.moment_arm).tolist(),
            "length": np.asarray(self.length).tolist(),
            "cjrf_kind": np.asarray(self.cjrf_kind).astype(int).tolist(),
        }

    @classmethod
    def from_json_dict(cls, d: dict) -> StateLimits:
        return cls(
            moment_arm=np.asarray(d["moment_arm"], dtype=float),
            length=np.asarray(d["length"], dtype=float),
            cjrf_kind=np.asarray(d["cjrf_kind"], dtype=int),
        )


def cjrf_kinds(columns: np.ndarray) -> np.ndarray:
    """(m,) the :attr:`StateLimits.cjrf_kind` of C_JRF columns sampled at several postures
    (``(n, 3, m)``): 0 if zero at all of them, 1 if a unit vector at three quarters of them at
    least (a failed wrap at a sampled posture crosses the GH joint three times), else 2."""
    n = np.linalg.norm(np.asarray(columns, dtype=float), axis=-2)  # (n, m)
    kind = np.full(n.shape[-1], 2, dtype=int)
    kind[np.all(n <= 1e-9, axis=0)] = 0
    kind[np.mean(np.abs(n - 1.0) <= 1e-6, axis=0) >= 0.75] = 1
    return kind


def guard_state(state: ArmState, limits: StateLimits) -> ArmState:
    """``state`` itself when every entry is physical, else a repaired copy listing its findings in
    ``guard_issues`` (module doc); ModelError for non-finite kinematics."""
    kin = (state.J, state.hand, state.gh_center, state.R_0_GF, state.tau_bias)
    if not np.isfinite(sum(float(x.sum()) for x in kin)):
        for name, x in zip(("J", "hand", "gh_center", "R_0_GF", "tau_bias"), kin):
            if not np.all(np.isfinite(x)):
                raise ModelError(
                    f"{state.model_name}: non-finite {name} at q = {np.degrees(state.q).round(3).tolist()} deg"
                )
    L, C = state.L, state.C_JRF
    nm = L.shape[0]
    if limits.moment_arm.shape != L.shape:
        raise ModelError(f"state limits for {limits.moment_arm.shape[0]} muscles, state has {nm}")
    norms = np.sqrt(np.einsum("ij,ij->j", C, C))
    lengths = state.lengths
    kind = limits.cjrf_kind
    # the common case in a few vector operations (NaN fails every comparison)
    fine = (
        bool((np.abs(L) <= limits.moment_arm).all())
        and bool((np.abs(norms[kind == 1] - 1.0) <= UNIT_TOL).all())
        and bool((norms[kind == 0] <= 1e-9).all())
        and bool((norms[kind == 2] <= 2.0 + UNIT_TOL).all())
        and (not lengths.size or bool(((lengths >= limits.length[:, 0]) & (lengths <= limits.length[:, 1])).all()))
    )
    if fine:
        return state
    with np.errstate(invalid="ignore"):
        bad_l = ~(np.abs(L) <= limits.moment_arm)
        cj_bad = ~np.isfinite(norms)
        cj_bad |= (kind == 0) & ~(norms <= 1e-9)
        cj_bad |= (kind == 2) & ~(norms <= 2.0 + UNIT_TOL)
        off_unit = (kind == 1) & ~(np.abs(norms - 1.0) <= UNIT_TOL)
        renorm = off_unit & (np.abs(norms - 1.0) <= RENORM_TOL)
        cj_bad |= off_unit & ~renorm
        bad_len = np.zeros(nm, dtype=bool)
        if lengths.size:
            bad_len = ~((lengths >= limits.length[:, 0]) & (lengths <= limits.length[:, 1]))
    drop = bad_l.any(axis=1) | cj_bad | bad_len
    issues = []
    names = state.muscles or tuple(f"muscle {i}" for i in range(nm))
    coords = state.coordinates
    for i in np.flatnonzero(drop | renorm):
        what = []
        for j in np.flatnonzero(bad_l[i]):
            what.append(
                f"moment arm about {coords[j]} {L[i, j] * 1e3:.4g} mm/rad beyond its bound "
                f"{limits.moment_arm[i, j] * 1e3:.4g} mm/rad"
            )
        if bad_len[i]:
            lo, hi = limits.length[i] * 1e3
            what.append(f"length {lengths[i] * 1e3:.4g} mm outside [{lo:.4g}, {hi:.4g}] mm")
        if cj_bad[i] or renorm[i]:
            what.append(f"C_JRF column of norm {norms[i]:.4g}")
        action = "left out (t_max = 0)" if drop[i] else "C_JRF column renormalised"
        issues.append(f"{names[i]}: {'; '.join(what)}: {action}")
    L = np.where(drop[:, None], 0.0, L)
    C = C.copy()
    C[:, renorm & ~drop] /= norms[renorm & ~drop]
    C[:, drop] = 0.0
    t_min = np.where(drop, 0.0, state.t_min)
    t_max = np.where(drop, 0.0, state.t_max)
    return replace(state, L=L, C_JRF=C, t_min=t_min, t_max=t_max, guard_issues=state.guard_issues + tuple(issues))


__all__ = ["StateLimits", "guard_state", "cjrf_kinds", "UNIT_TOL", "RENORM_TOL", "NOT_CROSSED"]
