"""Recorded answers back into numpy / parquet: ``wfs bag export BAG --out FILE.npz|FILE.parquet``.

A topic of a bag (default: the node's compact answers ``wfs_msgs/msg/WrenchCapacity`` if the
bag has them, else ``wfs_msgs/msg/WrenchFeasibleSet``) becomes one row per message and one
column per field, by field name, decoded with the message definitions stored in the bag itself
(so a bag recorded with an older schema reads as it was recorded):

* ``log_time_ns`` - the bag timestamp (receive time, ns);
* ``header`` -> ``stamp_ns`` (int, ns) and ``frame_id``; a ``builtin_interfaces/Time`` field
  ``t`` -> ``t_ns``;
* numbers, bools, strings -> one value per row; numeric arrays -> one array per row;
* a message whose fields are all numbers (``Point``, ``Vector3``, ...) -> an array of them
  (``hand_position``: shape (3,)); a list of those -> shape (n, 3) per row;
* other nested messages -> ``outer.inner`` columns; lists of them -> one JSON string per row;
* the flat arrays of ``wfs_msgs`` that hold several numbers per item (:data:`STRIDES`: ``vertices``,
  ``jrf_gf``, ``directions`` 3 per item, ``triangles`` 3 indices per face, ``face_planes`` 4 per face)
  -> shape (n, k) per row (left flat if a length is not a multiple of k).

``.npz``: a column with the same shape on every row is one stacked array (rows first); a
ragged one (e.g. ``vertices``) is stored concatenated along its first axis, with
``<name>__offsets`` (rows + 1 indices) to split it; strings are unicode arrays; the bag's
``custom_data`` (model, hash, parameters) is ``__custom_data__`` (a JSON string).  Load with
``np.load(path)`` (no pickle).  ``.parquet`` (pyarrow): list columns for arrays, the same
metadata in the schema's key/value metadata (``wfs_ros.topic``, ``wfs_ros.type``,
``wfs_ros.custom_data``).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ...bags.bag import bag_dir, read_custom_data
from ...bags.msgtypes import BagError

__all__ = [
    "Answers",
    "read_topic",
    "to_numpy",
    "write_npz",
    "write_parquet",
    "export",
    "topics",
    "PREFERRED_TYPES",
    "STRIDES",
]

#: the default topic of an export: the first of these types the bag holds
PREFERRED_TYPES = ("wfs_msgs/msg/WrenchCapacity", "wfs_msgs/msg/WrenchFeasibleSet")
#: numbers per item of the flat array fields of the wfs_msgs answers (see the .msg comments)
STRIDES: dict[str, dict[str, int]] = {
    "wfs_msgs/msg/WrenchFeasibleSet": {"vertices": 3, "triangles": 3, "face_planes": 4, "jrf_gf": 3, "directions": 3},
    "wfs_msgs/msg/WrenchCapacity": {"face_planes": 4, "directions": 3},
}
_NUMERIC = frozenset("bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64".split())


@dataclass
class Answers:
    """One topic of a bag as columns (field name -> one value per message)."""

    topic: str
    msgtype: str
    columns: dict[str, list] = field(default_factory=dict)
    custom_data: dict[str, str] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.columns.get("log_time_ns", ()))


def _open(path: Path):
    from rosbags.highlevel import AnyReader

    path = bag_dir(Path(path))
    if not (path / "metadata.yaml").is_file():
        raise BagError(f"{path} is not a rosbag2 bag (no metadata.yaml)")
    try:
        reader = AnyReader([path])
        reader.open()
    except Exception as exc:
        raise BagError(f"cannot open bag {path}: {exc}") from exc
    return path, reader


def topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """topic -> (type, message count)."""
    _, reader = _open(Path(path))
    try:
        return {t: (i.msgtype or "", int(i.msgcount)) for t, i in sorted(reader.topics.items())}
    finally:
        reader.close()


class _Flattener:
    """Field definitions of a type store -> flat ``{column: value}`` of one message."""

    def __init__(self, typestore):
        self.defs = typestore.fielddefs

    def _vector_fields(self, msgtype: str) -> list[str] | None:
        """Field names when every field of the type is a number, else None."""
        _, fields = self.defs[msgtype]
        names = []
        for name, (nt, detail) in fields:
            if int(nt) != 1 or detail[0] not in _NUMERIC:
                return None
            names.append(name)
        return names or None

    def flatten(self, msg, msgtype: str, prefix: str = "", out: dict | None = None) -> dict:
        out = {} if out is None else out
        _, fields = self.defs[msgtype]
        for name, (nt, detail) in fields:
            value = getattr(msg, name)
            key = prefix + name
            kind = int(nt)
            if kind == 1:  # base type
                out[key] = value.item() if isinstance(value, np.generic) else value
            elif kind == 2:  # nested message
                self._nested(value, detail, key, prefix, out)
            else:  # array or sequence
                (etype, edetail), _ = detail
                if int(etype) == 1:
                    if edetail[0] in _NUMERIC:
                        out[key] = np.asarray(value)
                    else:
                        out[key] = [str(v) for v in value]
                else:
                    vec = self._vector_fields(edetail)
                    if vec is not None:
                        out[key] = np.array([[getattr(e, f) for f in vec] for e in value], dtype=float).reshape(
                            -1, len(vec)
                        )
                    else:
                        out[key] = json.dumps([self._plain(e, edetail) for e in value])
        return out

    def _nested(self, value, msgtype: str, key: str, prefix: str, out: dict) -> None:
        if msgtype == "builtin_interfaces/msg/Time":
            out[key + "_ns"] = int(value.sec) * 1_000_000_000 + int(value.nanosec)
        elif msgtype == "std_msgs/msg/Header":
            p = prefix if key == prefix + "header" else key + "."
            out[p + "stamp_ns"] = int(value.stamp.sec) * 1_000_000_000 + int(value.stamp.nanosec)
            out[p + "frame_id"] = str(value.frame_id)
        else:
            vec = self._vector_fields(msgtype)
            if vec is not None:
                out[key] = np.array([getattr(value, f) for f in vec], dtype=float)
            else:
                self.flatten(value, msgtype, key + ".", out)

    def _plain(self, msg, msgtype: str) -> dict:
        d = self.flatten(msg, msgtype)
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def _default_topic(reader, path: Path) -> str:
    by_type = {}
    for t, info in sorted(reader.topics.items()):
        by_type.setdefault(info.msgtype, t)
    for mt in PREFERRED_TYPES:
        if mt in by_type:
            return by_type[mt]
    have = sorted(f"{t} [{i.msgtype}]" for t, i in reader.topics.items())
    raise BagError(f"bag {path} has no recorded answers ({' or '.join(PREFERRED_TYPES)}); topics: {have}")


def read_topic(path: str | Path, topic: str | None = None) -> Answers:
    """All messages of one topic as columns (see the module doc).  Raises :class:`BagError`."""
    path, reader = _open(Path(path))
    try:
        if topic is None:
            topic = _default_topic(reader, path)
        topic = topic if topic.startswith("/") else "/" + topic
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise BagError(f"bag {path} has no topic {topic} (topics: {sorted(reader.topics)})")
        msgtype = conns[0].msgtype
        flat = _Flattener(reader.typestore)
        rows: list[dict] = []
        times: list[int] = []
        for i, (conn, t_ns, raw) in enumerate(reader.messages(connections=conns)):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:
                raise BagError(f"bag {path}, {topic} message {i}: cannot decode: {exc}") from exc
            row = flat.flatten(msg, conn.msgtype)
            for name, k in STRIDES.get(conn.msgtype, {}).items():
                v = row.get(name)
                if isinstance(v, np.ndarray) and v.ndim == 1 and v.size % k == 0:
                    row[name] = v.reshape(-1, k)
            rows.append(row)
            times.append(int(t_ns))
    finally:
        reader.close()
    columns: dict[str, list] = {"log_time_ns": times}
    for r in rows:
        for k in r:
            columns.setdefault(k, [])
    for k in list(columns):
        if k != "log_time_ns":
            columns[k] = [r.get(k) for r in rows]
    return Answers(topic, msgtype, columns, read_custom_data(path))


def _column_to_numpy(name: str, values: list) -> dict[str, np.ndarray]:
    if not values:
        return {name: np.zeros(0)}
    first = values[0]
    if isinstance(first, np.ndarray) or (isinstance(first, list) and all(isinstance(v, str) for v in first)):
        arrs = [np.asarray(v) for v in values]
        if all(a.shape == arrs[0].shape for a in arrs):
            return {name: np.stack(arrs)}
        lengths = np.array([len(a) for a in arrs], dtype=np.int64)
        tail = next((a.shape[1:] for a in arrs if a.size), arrs[0].shape[1:])
        parts = [a.reshape((-1, *tail)) if a.size else np.zeros((0, *tail), dtype=arrs[0].dtype) for a in arrs]
        return {name: np.concatenate(parts), name + "__offsets": np.concatenate([[0], np.cumsum(lengths)])}
    if isinstance(first, str):
        return {name: np.array(values, dtype=str)}
    return {name: np.array(values)}


def to_numpy(answers: Answers) -> dict[str, np.ndarray]:
    """The columns as numpy arrays (ragged ones concatenated, with ``<name>__offsets``)."""
    out: dict[str, np.ndarray] = {}
    for name, values in answers.columns.items():
        out.update(_column_to_numpy(name, values))
    return out


def _meta(answers: Answers) -> dict[str, str]:
    return {
        "wfs_ros.topic": answers.topic,
        "wfs_ros.type": answers.msgtype,
        "wfs_ros.custom_data": json.dumps(answers.custom_data),
    }


def write_npz(path: str | Path, answers: Answers) -> Path:
    arrays = to_numpy(answers)
    for k, v in _meta(answers).items():
        arrays["__" + k.split(".", 1)[1] + "__"] = np.array(v)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(p, **arrays)
    return p


def write_parquet(path: str | Path, answers: Answers) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    def py(v: Any):
        return v.tolist() if isinstance(v, np.ndarray) else v

    table = pa.table({k: pa.array([py(v) for v in vals]) for k, vals in answers.columns.items()})
    table = table.replace_schema_metadata(_meta(answers))
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, p)
    return p


def export(bag: str | Path, out: str | Path, topic: str | None = None) -> tuple[Path, Answers]:
    """Write ``out`` (.npz or .parquet) from one topic of ``bag``."""
    out = Path(out)
    if out.suffix not in (".npz", ".parquet"):
        raise BagError(f"--out must end in .npz or .parquet, got {out.name!r}")
    answers = read_topic(bag, topic)
    return (write_npz(out, answers) if out.suffix == ".npz" else write_parquet(out, answers)), answers


def add_parser(sub) -> None:
    """``wfs bag info|export`` (for :mod:`wfs_ros.apps.cli`)."""
    p = sub.add_parser("bag", help="recorded bags: topics and metadata, answers to numpy/parquet")
    bs = p.add_subparsers(dest="bag_cmd", required=True)
    a = bs.add_parser("info", help="topics, types, counts and the recording's metadata")
    a.add_argument("bag")
    a.add_argument("--json", action="store_true", help="one JSON object")
    a = bs.add_parser("export", help="one topic's messages as columns: .npz or .parquet")
    a.add_argument("bag")
    a.add_argument("--out", required=True, help="FILE.npz or FILE.parquet")
    a.add_argument("--topic", help="topic to export (default: the node's answers, capacity before wfs)")
    p.set_defaults(func=main)


def main(args) -> int:
    from .provenance import read_provenance

    try:
        if args.bag_cmd == "info":
            info = {"topics": {t: {"type": m, "count": n} for t, (m, n) in topics(args.bag).items()}}
            info["metadata"] = read_provenance(read_custom_data(args.bag))
            if args.json:
                print(json.dumps(info))
                return 0
            for t, d in info["topics"].items():
                print(f"{t}  {d['type']}  {d['count']} messages")
            for k, v in info["metadata"].items():
                text = json.dumps(v) if not isinstance(v, str) else v
                print(f"{k}: {text if len(text) < 200 else text[:200] + ' ...'}")
            return 0
        path, answers = export(args.bag, args.out, args.topic)
        print(
            f"wrote {len(answers)} rows x {len(answers.columns)} columns of {answers.topic} [{answers.msgtype}] to {path}"
        )
        return 0
    except BagError as exc:
        print(f"wfs: error: {exc}", file=sys.stderr)
        return 2
