"""Message types and CDR of the bags: the ROS 2 Jazzy type store of ``rosbags``, the ``.msg``
definitions of other types registered at run time, the JointState codec.

A type that is not part of Jazzy's standard set (``wfs_msgs/msg/...``) is registered from its
``.msg`` definition (:func:`register_msg_types`): the installed ``share/<package>/msg/<Name>.msg``
of a prefix on ``AMENT_PREFIX_PATH`` (what the publishing node was built with), else this
repository's ``msg_schemas/``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"


class BagError(RuntimeError):
    """A bag is missing, corrupt, or has no JointState data on the requested topic."""


_TYPESTORE = None


def jazzy_typestore():
    """The rosbags type store of ROS 2 Jazzy (built once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore

        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


_REPO_MSGS = Path(__file__).resolve().parents[2] / "msg_schemas"
_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 string wstring".split()
)


def msg_definition_path(msgtype: str) -> Path:
    """The ``.msg`` file of ``pkg/msg/Name``: installed (``AMENT_PREFIX_PATH``), else the repository's
    ``msg_schemas/`` for its own package.  Raises :class:`BagError` when there is none."""
    try:
        pkg, kind, name = msgtype.split("/")
    except ValueError:
        raise BagError(f"message type {msgtype!r} is not of the form package/msg/Name") from None
    tried = []
    for prefix in [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]:
        cand = Path(prefix) / "share" / pkg / kind / f"{name}.msg"
        tried.append(str(cand))
        if cand.is_file():
            return cand
    if (_REPO_MSGS / "package.xml").is_file() and f"<name>{pkg}</name>" in (_REPO_MSGS / "package.xml").read_text():
        cand = _REPO_MSGS / kind / f"{name}.msg"
        tried.append(str(cand))
        if cand.is_file():
            return cand
    raise BagError(f"no definition of {msgtype} found (looked for {tried or 'share/' + pkg + ' on AMENT_PREFIX_PATH'})")


def _referenced_types(text: str, pkg: str) -> set[str]:
    """``pkg/msg/Name`` of every non-primitive field type of a .msg text."""
    out = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or "=" in parts[1]:  # a constant: primitive type
            continue
        base = re.sub(r"\[.*\]$", "", parts[0])  # arrays
        base = re.sub(r"<=\d+$", "", base)  # bounded strings
        if base in _PRIMITIVES:
            continue
        if "/" in base:
            p, n = base.split("/", 1)
            out.add(f"{p}/msg/{n.split('/')[-1]}")
        else:
            out.add(f"{pkg}/msg/{base}")
    return out


def register_msg_types(msgtypes: Iterable[str], typestore=None):
    """Register message types (and the types they use) that the type store does not know yet,
    from their ``.msg`` definitions (:func:`msg_definition_path`).  Returns the store (default:
    this module's Jazzy store)."""
    from rosbags.typesys import get_types_from_msg

    ts = typestore if typestore is not None else jazzy_typestore()
    todo = [t for t in msgtypes if t not in ts.fielddefs]
    found: dict = {}
    while todo:
        t = todo.pop()
        if t in found or t in ts.fielddefs:
            continue
        text = msg_definition_path(t).read_text()
        try:
            found.update(get_types_from_msg(text, t))
        except Exception as exc:
            raise BagError(f"cannot parse the definition of {t}: {exc}") from exc
        todo += [r for r in _referenced_types(text, t.split("/")[0]) if r not in ts.fielddefs and r not in found]
    if found:
        ts.register(found)
    return ts


def _split_ns(t_ns: int) -> tuple[int, int]:
    t_ns = int(t_ns)
    return t_ns // 1_000_000_000, t_ns % 1_000_000_000


def serialize_joint_state(
    stamp_ns: int,
    names: Sequence[str],
    positions: Sequence[float],
    velocities: Sequence[float] = (),
    efforts: Sequence[float] = (),
    frame_id: str = "",
) -> bytes:
    """CDR bytes of a ``sensor_msgs/msg/JointState`` (as rclpy would serialise it)."""
    ts = jazzy_typestore()
    JointState = ts.types[JOINT_STATE_TYPE]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    sec, nsec = _split_ns(stamp_ns)
    names = [str(n) for n in names]
    pos = np.asarray(positions, dtype=np.float64).reshape(-1)
    vel = np.asarray(velocities, dtype=np.float64).reshape(-1)
    eff = np.asarray(efforts, dtype=np.float64).reshape(-1)
    for label, arr in (("positions", pos), ("velocities", vel), ("efforts", eff)):
        if arr.size not in (0, len(names)):
            raise ValueError(f"{label} has {arr.size} values for {len(names)} joint names")
    msg = JointState(
        header=Header(stamp=Time(sec=sec, nanosec=nsec), frame_id=str(frame_id)),
        name=names,
        position=pos,
        velocity=vel,
        effort=eff,
    )
    return bytes(ts.serialize_cdr(msg, JOINT_STATE_TYPE))


def deserialize_joint_state(data: bytes | memoryview) -> tuple[int, tuple[str, ...], np.ndarray, np.ndarray]:
    """Decode JointState CDR bytes -> ``(stamp_ns, names, positions, velocities)``.

    Raises :class:`BagError` when the bytes are not a valid JointState.
    """
    try:
        msg = jazzy_typestore().deserialize_cdr(data, JOINT_STATE_TYPE)
    except Exception as exc:  # rosbags raises assorted errors for bad bytes
        raise BagError(f"invalid JointState CDR data ({len(data)} bytes): {exc}") from exc
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return (
        stamp,
        tuple(msg.name),
        np.array(msg.position, dtype=np.float64),
        np.array(msg.velocity, dtype=np.float64),
    )


def reliable_qos(depth: int = 100):
    """A rosbags QoS description (reliable, volatile, keep-last) for a bag's topic metadata."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    inf = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(
        history=QosHistory.KEEP_LAST,
        depth=int(depth),
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.VOLATILE,
        deadline=inf,
        lifespan=inf,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=inf,
        avoid_ros_namespace_conventions=False,
    )
