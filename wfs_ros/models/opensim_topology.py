"""The structure of an OpenSim arm model, read once when it is loaded (no posture-dependent work).

* :func:`read_coordinates`: the 7 independent coordinates, every coordinate driven by a
  ``CoordinateCouplerConstraint`` in evaluation order (a coupler after the couplers of its
  independent coordinates), the default values of the others and the ranges.
* :func:`read_bodies`: the GH joint and the distal chain D (the subtree below the first massless
  phantom body under the scapula, see :mod:`.opensim_model`), the shoulder-girdle, elbow and
  wrist joints of the skeleton and the leaf body of the hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..conventions import COORDINATES
from .base import ModelError

#: Bodies lighter than this (kg) and without muscle attachments are "phantom" bodies.
PHANTOM_MASS = 1e-3


class Coupler:
    """Coordinate ``dep`` = ``scale * func(coordinates indep)`` (indices into all coordinates)."""

    __slots__ = ("dep", "indep", "func", "scale")

    def __init__(self, dep: int, indep: list[int], func, scale: float):
        self.dep, self.indep, self.func, self.scale = dep, indep, func, scale


@dataclass
class Coordinates:
    coords: list  # every OpenSim Coordinate, in model order
    full_names: tuple[str, ...]
    indep: np.ndarray  # indices of COORDINATES among them
    couplers: list[Coupler]  # in evaluation order
    q_default: np.ndarray  # every coordinate's default value (free, non-coupled ones stay there)
    extra_free: list[int]  # free coordinates that are neither independent nor coupled
    ranges: np.ndarray  # (7, 2) rad, the independent coordinates' ranges


@dataclass
class Bodies:
    bodies: dict[str, Any]  # name -> Body
    parent_of: dict[str, tuple[Any, str | None]]  # child body -> (joint, parent body or None for ground)
    gh_joint: Any  # its reaction on its parent (the scapula) is F_H/S
    scapula: str | None
    gh_root: str  # the root body of the distal chain
    distal: frozenset[str]
    sc_joint: Any  # the shoulder girdle's joint to ground
    elbow_joint: Any
    wrist_joint: Any
    hand_leaf: str  # the body reached from the wrist through single children


def read_coordinates(osim, m, label: str) -> Coordinates:
    """The coordinates and couplers of model ``m`` (``label``: its file name, for errors)."""
    cs = m.getCoordinateSet()
    coords = [cs.get(i) for i in range(cs.getSize())]
    full_names = tuple(c.getName() for c in coords)
    index = {n: i for i, n in enumerate(full_names)}
    missing = [c for c in COORDINATES if c not in index]
    if missing:
        raise ModelError(f"{label}: missing independent coordinates {missing}")
    indep = np.array([index[c] for c in COORDINATES])
    couplers: dict[int, Coupler] = {}
    for k in range(m.getConstraintSet().getSize()):
        con = m.getConstraintSet().get(k)
        cc = osim.CoordinateCouplerConstraint.safeDownCast(con)
        if cc is None:
            continue
        if not con.get_isEnforced():
            continue
        dep = cc.getDependentCoordinateName()
        names = cc.getIndependentCoordinateNames()
        ind = [names.get(i) for i in range(names.getSize())]
        unknown = [n for n in [dep, *ind] if n not in index]
        if unknown:
            raise ModelError(f"{label}: coupler {cc.getName()} names unknown coordinates {unknown}")
        scale = osim.PropertyHelper.getValueDouble(cc.getPropertyByName("scale_factor"))
        couplers[index[dep]] = Coupler(index[dep], [index[n] for n in ind], cc.getFunction(), scale)
    for name in COORDINATES:
        if index[name] in couplers:
            raise ModelError(f"{label}: coordinate {name} is driven by a coupler, expected independent")
    # evaluation order: a coupler after the couplers of its independent coordinates
    order, done = [], set(int(i) for i in range(len(coords)) if i not in couplers)
    pending = dict(couplers)
    while pending:
        ready = [d for d, c in pending.items() if all(i in done for i in c.indep)]
        if not ready:
            raise ModelError(f"{label}: cyclic coordinate couplers {sorted(pending)}")
        for d in ready:
            order.append(pending.pop(d))
            done.add(d)
    free = [i for i in range(len(coords)) if i not in couplers and i not in set(indep.tolist())]
    return Coordinates(
        coords=coords,
        full_names=full_names,
        indep=indep,
        couplers=order,
        # other free coordinates are held at their default value (locked ones at their value)
        q_default=np.array([c.getDefaultValue() for c in coords]),
        extra_free=free,
        ranges=np.array([[coords[i].getRangeMin(), coords[i].getRangeMax()] for i in indep]),
    )


def joint_of_coordinate(m, name: str, label: str):
    for j in m.getJointSet():
        for k in range(j.numCoordinates()):
            if j.get_coordinates(k).getName() == name:
                return j
    raise ModelError(f"{label}: no joint owns coordinate {name}")


def muscle_attachment_bodies(m) -> set[str]:
    """Every body a muscle path point is fixed to."""
    out = set()
    for mu in m.getMuscles():
        try:
            ps = mu.getGeometryPath().getPathPointSet()
        except Exception as exc:
            raise ModelError(f"muscle {mu.getName()}: only GeometryPath muscle paths are supported") from exc
        for i in range(ps.getSize()):
            out.add(ps.get(i).getParentFrame().findBaseFrame().getName())
    return out


def read_bodies(m, label: str) -> Bodies:
    """The GH joint, the distal chain, the skeleton's joints and the hand's leaf body of ``m``."""
    bodies = {b.getName(): b for b in m.getBodySet()}
    parent_of: dict[str, tuple[Any, str | None]] = {}
    for j in list(m.getJointSet()):
        cb = j.getChildFrame().findBaseFrame().getName()
        pb = j.getParentFrame().findBaseFrame().getName()
        parent_of[cb] = (j, pb if pb in bodies else None)
    # --- GH joint and distal chain D
    sh0 = joint_of_coordinate(m, "elv_angle", label)
    root = sh0.getParentFrame().findBaseFrame().getName()
    if root not in bodies:
        raise ModelError(f"{label}: elv_angle joint hangs from ground; no scapula")
    attached = muscle_attachment_bodies(m)
    while (
        root in parent_of
        and parent_of[root][1] is not None
        and bodies[root].getMass() < PHANTOM_MASS
        and root not in attached
    ):
        up = parent_of[root][1]
        if bodies[up].getMass() < PHANTOM_MASS and up not in attached:
            root = up
        else:
            break
    # root is now the first body below the scapula on the GH side (scapphant), unless the
    # elv_angle joint hangs from a massive body directly: then the child of that joint.
    if bodies[root].getMass() >= PHANTOM_MASS or root in attached:
        root = sh0.getChildFrame().findBaseFrame().getName()
    gh_joint, scapula = parent_of[root]
    children: dict[str | None, list[str]] = {}
    for cb, (_, pb) in parent_of.items():
        children.setdefault(pb, []).append(cb)
    distal, stack = set(), [root]
    while stack:
        b = stack.pop()
        distal.add(b)
        stack.extend(children.get(b, []))
    # --- named joints for the skeleton
    clav_joint = None
    b: str | None = scapula
    while b is not None and b in parent_of:
        jb, pb = parent_of[b]
        if pb is None:
            clav_joint = jb
            break
        b = pb
    if clav_joint is None:
        raise ModelError(f"{label}: cannot find the joint of the shoulder girdle to ground")
    elbow = joint_of_coordinate(m, "elbow_flexion", label)
    wrist = joint_of_coordinate(m, "deviation", label)
    # --- hand body: follow single children from the wrist joint to the leaf
    hb = wrist.getChildFrame().findBaseFrame().getName()
    while len(children.get(hb, [])) == 1:
        hb = children[hb][0]
    return Bodies(
        bodies=bodies,
        parent_of=parent_of,
        gh_joint=gh_joint,
        scapula=scapula,
        gh_root=root,
        distal=frozenset(distal),
        sc_joint=clav_joint,
        elbow_joint=elbow,
        wrist_joint=wrist,
        hand_leaf=hb,
    )
