"""rosbag2 bags (MCAP storage) of ``sensor_msgs/msg/JointState`` and the node's outputs, without a ROS install.

Bags are written and read with the PyPI ``rosbags`` package: a bag is a directory holding
``metadata.yaml`` and one ``<name>.mcap`` file (rosbag2 metadata version 9, as written by
ROS 2 Jazzy; CDR serialisation; message definitions and RIHS01 type hashes of Jazzy), so
``ros2 bag info`` / ``ros2 bag play`` read them.  By default the MCAP chunks are zstd
compressed (the rosbag2 "storage" compression mode, i.e. what ``--storage-preset-profile
zstd_fast`` produces); ``compress=False`` writes plain chunks.

Every message carries two times:

* ``recv_time_ns`` - the bag timestamp (MCAP log time): when the recorder received it,
  ns since the Unix epoch (system clock);
* ``stamp_ns`` - ``header.stamp`` of the message, ns.

A bag may hold other topics besides the JointState one (:meth:`BagWriter.add_topic`, e.g. the
node's answers recorded by ``wfs_record --outputs``).  Message types that are not part of ROS 2
Jazzy's standard set (``wfs_msgs/msg/...``) are registered at run time from their ``.msg``
definitions (:func:`~.msgtypes.register_msg_types`, :mod:`.msgtypes`, with the JointState CDR
codec).  Each connection stores its full definition in the MCAP schema record, so a
bag stays readable (by field name) after the schema changes.

Public API: :class:`JointStateRecord`, :class:`BagWriter`, :func:`write_joint_states`,
:func:`read_joint_states`, :func:`read_serialized`, :func:`bag_info`, :func:`read_custom_data`,
:func:`bag_dir`; the message types, the JointState codec and :class:`~.msgtypes.BagError` are
in :mod:`.msgtypes`.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .msgtypes import (
    JOINT_STATE_TYPE,
    BagError,
    deserialize_joint_state,
    jazzy_typestore,
    register_msg_types,
    reliable_qos,
    serialize_joint_state,
)

DEFAULT_TOPIC = "joint_states"  # relative: resolved in the namespace of the node that uses it

__all__ = [
    "DEFAULT_TOPIC",
    "JointStateRecord",
    "SerializedRecord",
    "BagInfo",
    "BagWriter",
    "bag_dir",
    "write_joint_states",
    "read_joint_states",
    "read_serialized",
    "bag_info",
    "read_custom_data",
]


class JointStateRecord(NamedTuple):
    """One JointState message of a bag (SI units: rad, rad/s)."""

    recv_time_ns: int
    stamp_ns: int
    names: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray


class SerializedRecord(NamedTuple):
    """One message exactly as stored: bag timestamp, header stamp and the CDR bytes."""

    recv_time_ns: int
    stamp_ns: int
    data: bytes


@dataclass(frozen=True)
class BagInfo:
    path: Path
    topic: str
    message_count: int
    start_ns: int  # first bag timestamp
    end_ns: int  # last bag timestamp
    size_bytes: int  # metadata.yaml + storage files

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


# --------------------------------------------------------------------------- helpers


def bag_dir(path: Path) -> Path:
    """A bag is addressed by its directory; a path to its .mcap file is accepted too."""
    if path.is_file() and path.suffix == ".mcap" and (path.parent / "metadata.yaml").is_file():
        return path.parent
    return path


def _remove_bag(path: Path) -> None:
    """Delete an existing bag directory (refuses to delete anything that is not a bag)."""
    if not path.exists():
        return
    if not path.is_dir():
        raise BagError(f"{path} exists and is not a bag directory")
    entries = list(path.iterdir())
    allowed = all(e.is_file() and (e.name == "metadata.yaml" or e.suffix in (".mcap", ".db3")) for e in entries)
    if entries and not ((path / "metadata.yaml").exists() and allowed):
        raise BagError(f"{path} exists and does not look like a rosbag2 bag; not removing it")
    shutil.rmtree(path)


# --------------------------------------------------------------------------- writing


class BagWriter:
    """Incremental writer of a JointState topic (and, with :meth:`add_topic`, more topics) into a
    new rosbag2/MCAP bag.  ``custom_data`` (and :meth:`set_custom_data` until the bag is closed)
    goes into ``metadata.yaml``.

    Use as a context manager (or call :meth:`close`); messages are only fully on disk once
    the bag is closed (the MCAP summary and ``metadata.yaml`` are written then).
    """

    def __init__(
        self,
        path: str | Path,
        topic: str = DEFAULT_TOPIC,
        *,
        overwrite: bool = False,
        compress: bool = True,
        offered_qos: Sequence[Any] | None = None,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        self.path = Path(path)
        self.topic = str(topic)
        if not self.topic.startswith("/"):
            self.topic = "/" + self.topic
        if overwrite:
            _remove_bag(self.path)
        elif self.path.exists():
            raise BagError(f"{self.path} exists already (pass overwrite=True to replace it)")
        self.count = 0  # messages on the JointState topic
        self.counts: dict[str, int] = {self.topic: 0}
        self._closed = False
        self._conns: dict[str, Any] = {}
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        for k, v in (custom_data or {}).items():
            self._writer.set_custom_data(str(k), str(v))
        try:
            self._writer.open()
            self._conn = self._writer.add_connection(
                self.topic,
                JOINT_STATE_TYPE,
                typestore=jazzy_typestore(),
                offered_qos_profiles=list(offered_qos) if offered_qos is not None else [reliable_qos()],
            )
        except Exception as exc:
            if self._writer.storage is not None:
                self._writer.abort()
            shutil.rmtree(self.path, ignore_errors=True)
            raise BagError(f"cannot create bag {self.path}: {exc}") from exc
        self._conns[self.topic] = self._conn

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Any] | None = None) -> str:
        """Another topic of type ``msgtype`` (registered from its .msg definition when needed);
        returns the topic name as stored.  Raises :class:`BagError`."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        topic = topic if topic.startswith("/") else "/" + topic
        if topic in self._conns:
            raise BagError(f"topic {topic} is in bag {self.path} already")
        ts = register_msg_types([msgtype])
        try:
            self._conns[topic] = self._writer.add_connection(
                topic,
                msgtype,
                typestore=ts,
                offered_qos_profiles=list(offered_qos) if offered_qos else [reliable_qos()],
            )
        except Exception as exc:
            raise BagError(f"cannot add topic {topic} ({msgtype}) to {self.path}: {exc}") from exc
        self.counts[topic] = 0
        return topic

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of ``metadata.yaml`` (strings only)."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        self._writer.set_custom_data(str(key), str(value))

    def write_serialized(self, recv_time_ns: int, data: bytes | memoryview, topic: str | None = None) -> None:
        """Store CDR bytes exactly as received, at bag timestamp ``recv_time_ns``, on ``topic``
        (default: the JointState topic)."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        t = self.topic if topic is None else topic
        conn = self._conns.get(t)
        if conn is None:
            raise BagError(f"bag {self.path} has no topic {t} (add it with add_topic)")
        self._writer.write(conn, int(recv_time_ns), bytes(data))
        self.counts[t] += 1
        if t == self.topic:
            self.count += 1

    def write(
        self,
        recv_time_ns: int,
        stamp_ns: int,
        names: Sequence[str],
        positions: Sequence[float],
        velocities: Sequence[float] = (),
        efforts: Sequence[float] = (),
    ) -> None:
        self.write_serialized(recv_time_ns, serialize_joint_state(stamp_ns, names, positions, velocities, efforts))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _as_fields(item: Any) -> tuple[int, int, Sequence[str], Sequence[float], Sequence[float], Sequence[float]]:
    """Normalise one input of :func:`write_joint_states`."""
    if hasattr(item, "header") and hasattr(item, "name"):  # an rclpy JointState message
        stamp = int(item.header.stamp.sec) * 1_000_000_000 + int(item.header.stamp.nanosec)
        return stamp, stamp, list(item.name), list(item.position), list(item.velocity), list(item.effort)
    if len(item) not in (4, 5, 6):
        raise ValueError(
            "expected (recv_time_ns, stamp_ns, names, positions[, velocities[, efforts]]) "
            f"or a JointState message, got {len(item)} fields"
        )
    recv, stamp, names, pos = item[:4]
    vel = item[4] if len(item) > 4 else ()
    eff = item[5] if len(item) > 5 else ()
    return int(recv), int(stamp), names, pos, vel, eff


def write_joint_states(
    path: str | Path,
    msgs_or_samples: Iterable[Any],
    topic: str = DEFAULT_TOPIC,
    *,
    overwrite: bool = False,
    compress: bool = True,
) -> BagInfo:
    """Write JointState messages into a new bag at ``path`` (a directory).

    Each item is a :class:`JointStateRecord`, a tuple ``(recv_time_ns, stamp_ns, names,
    positions[, velocities[, efforts]])`` or an rclpy ``sensor_msgs.msg.JointState`` (its
    header stamp is used as bag time too).
    """
    with BagWriter(path, topic, overwrite=overwrite, compress=compress) as w:
        for item in msgs_or_samples:
            w.write(*_as_fields(item))
    return bag_info(path, w.topic)


# --------------------------------------------------------------------------- reading


def _open_reader(path: Path):
    from rosbags.rosbag2 import Reader

    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 bag (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:
        raise BagError(f"cannot open bag {path}: {exc}") from exc
    return reader


def _select_connections(reader, path: Path, topic: str | None):
    conns = list(reader.connections)
    if topic is not None:
        want = topic if topic.startswith("/") else "/" + topic
        on_topic = [c for c in conns if c.topic == want]
        if not on_topic:
            have = sorted({c.topic for c in conns})
            raise BagError(f"bag {path} has no topic {want!r} (topics: {have})")
        bad = [c for c in on_topic if c.msgtype != JOINT_STATE_TYPE]
        if bad:
            raise BagError(f"topic {want!r} of bag {path} has type {bad[0].msgtype}, not {JOINT_STATE_TYPE}")
        return want, on_topic
    js = [c for c in conns if c.msgtype == JOINT_STATE_TYPE]
    topics = sorted({c.topic for c in js})
    if not topics:
        have = sorted({f"{c.topic} [{c.msgtype}]" for c in conns})
        raise BagError(f"bag {path} has no {JOINT_STATE_TYPE} topic (topics: {have})")
    if len(topics) > 1:
        raise BagError(f"bag {path} has several JointState topics {topics}; choose one with topic=")
    return topics[0], js


def read_serialized(
    path: str | Path,
    topic: str | None = None,
    *,
    on_invalid: Callable[[int, Exception], None] | None = None,
) -> tuple[str, list[SerializedRecord]]:
    """All messages of the bag's JointState topic as stored, in bag-time order.

    Returns ``(topic, records)``.  ``topic=None`` picks the bag's only JointState topic.
    A message whose bytes are not a valid JointState raises :class:`BagError`, unless
    ``on_invalid`` is given: then it is called with ``(index, error)`` and the message skipped.
    """
    path = bag_dir(Path(path))
    reader = _open_reader(path)
    try:
        name, conns = _select_connections(reader, path, topic)
        out: list[SerializedRecord] = []
        index = 0
        try:
            for _conn, t_ns, data in reader.messages(connections=conns):
                try:
                    stamp, *_ = deserialize_joint_state(data)
                except BagError as exc:
                    if on_invalid is None:
                        raise BagError(f"bag {path}, message {index}: {exc}") from exc
                    on_invalid(index, exc)
                else:
                    out.append(SerializedRecord(int(t_ns), stamp, bytes(data)))
                index += 1
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"bag {path} is corrupt (after {index} messages): {exc}") from exc
    finally:
        reader.close()
    out.sort(key=lambda r: r.recv_time_ns)
    return name, out


def read_joint_states(path: str | Path, topic: str | None = None) -> list[JointStateRecord]:
    """All JointState messages of a bag: ``[(recv_time_ns, stamp_ns, names, positions, velocities)]``."""
    _, raw = read_serialized(path, topic)
    out = []
    for r in raw:
        stamp, names, pos, vel = deserialize_joint_state(r.data)
        out.append(JointStateRecord(r.recv_time_ns, stamp, names, pos, vel))
    return out


def read_custom_data(path: str | Path) -> dict[str, str]:
    """``custom_data`` of a bag's ``metadata.yaml`` (empty when it has none)."""
    import yaml

    path = bag_dir(Path(path))
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise BagError(f"{path} is not a rosbag2 bag (no metadata.yaml)")
    try:
        info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
    except yaml.YAMLError as exc:
        raise BagError(f"cannot parse {meta}: {exc}") from exc
    return {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}


def bag_info(path: str | Path, topic: str | None = None) -> BagInfo:
    """Summary of a bag's JointState topic (from the bag's index, without decoding messages)."""
    path = bag_dir(Path(path))
    reader = _open_reader(path)
    try:
        name, conns = _select_connections(reader, path, topic)
        count = sum(c.msgcount for c in conns)
        # rosbags reports end_time as "just after the last message"
        start = int(reader.start_time) if count else 0
        end = int(reader.end_time) - 1 if count else 0
    finally:
        reader.close()
    size = sum(f.stat().st_size for f in path.iterdir() if f.is_file())
    return BagInfo(path=path, topic=name, message_count=count, start_ns=start, end_ns=end, size_bytes=size)
