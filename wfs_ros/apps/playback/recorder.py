"""``wfs_record``: record the joint states, and the node's answers, into a rosbag2/MCAP bag.

Topics: the ``sensor_msgs/msg/JointState`` input topic, plus the node outputs chosen with
``--outputs`` (names of :data:`OUTPUTS`, comma-separated; default ``capacity``: the compact
answer; ``none``: joint states only), each under the node's name (``--node``, default
``/wfs_node``).  The subscriptions take the serialized CDR bytes (no decode/re-encode), so
the bag holds exactly what was published; each message is stored at its receive time (the
middleware's reception timestamp, system clock, ns).  Message types outside ROS 2 Jazzy's
standard set are registered from their ``.msg`` definitions
(:func:`wfs_ros.bags.msgtypes.register_msg_types`).  A default output whose message type is
not installed is left out with a warning; one asked for explicitly is an error (exit code 2).

Metadata: ``metadata.yaml`` ``custom_data`` gets the recorder's version, the node, the
outputs, the node's parameters (read through its parameter services when it is first seen, and
again at the stop: ``parameters_at_stop`` when one changed), its model and the model file's
sha256 (:mod:`wfs_ros.apps.playback.provenance`; keys prefixed ``wfs_ros.``).  Without a node
(or with ``--no-node``) ``parameters_error`` says why there are none.

The callbacks only queue the messages; ``main()`` spins the node and moves the queue into the
bag, and stops on SIGINT/SIGTERM, after ``--duration`` seconds or after ``--count`` joint
states, then closes the bag (MCAP summary + ``metadata.yaml``).

Settings come from the command line or from ROS parameters (``--ros-args -p topic:=...``);
a command-line option wins over a parameter.  Parameters: ``topic``, ``output``,
``duration`` (s, 0 = unlimited), ``count`` (0 = unlimited), ``overwrite``, ``depth``,
``best_effort``, ``outputs``, ``node``.

Example::

    wfs_record -o /tmp/arm_bag --outputs capacity,wfs --duration 30
"""

from __future__ import annotations

import argparse
import collections
import importlib
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from wfs_ros import enable_crash_tracebacks
from wfs_ros.apps.playback.provenance import custom_data, model_fingerprint, wfs_ros_version
from wfs_ros.bags.bag import DEFAULT_TOPIC, BagWriter
from wfs_ros.bags.msgtypes import BagError, register_msg_types

__all__ = ["OUTPUTS", "DEFAULT_OUTPUTS", "TopicRecorder", "JointStateRecorder", "main", "parse_args"]

_INFINITE = (2147483647, 4294967295)

#: ``--outputs`` names: topic (relative to the node, or absolute) and message type
OUTPUTS: dict[str, tuple[str, str]] = {
    "capacity": ("capacity", "wfs_msgs/msg/WrenchCapacity"),
    "wfs": ("wfs", "wfs_msgs/msg/WrenchFeasibleSet"),
    "gh_jrf": ("gh_jrf", "geometry_msgs/msg/Vector3Stamped"),
    "marker": ("polytope_marker", "visualization_msgs/msg/Marker"),
    "diagnostics": ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
}
DEFAULT_OUTPUTS = ("capacity",)
DEFAULT_NODE = "/wfs_node"


def message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name``; raises :class:`BagError` if not installed."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError) as exc:
        raise BagError(f"message type {msgtype} is not available here ({type(exc).__name__}: {exc})") from None


def output_topics(names: Sequence[str], node: str) -> list[tuple[str, str, str]]:
    """``(name, topic, type)`` of each ``--outputs`` name; raises :class:`BagError` for an unknown one."""
    out = []
    for n in names:
        if n not in OUTPUTS:
            raise BagError(f"unknown output {n!r}: choose from {', '.join(OUTPUTS)} (or 'none')")
        rel, msgtype = OUTPUTS[n]
        topic = rel if rel.startswith("/") else node.rstrip("/") + "/" + rel
        out.append((n, topic, msgtype))
    return out


class TopicRecorder:
    """A raw subscription whose callback queues ``(topic, recv_ns, bytes)`` into ``queue``."""

    def __init__(self, node, topic: str, msg_cls, queue, depth: int = 1000, best_effort: bool = False) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        self.node = node
        self.topic = topic
        self.queue = queue
        self.errors = 0
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=int(depth),
            reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        )
        self.subscription = node.create_subscription(msg_cls, topic, self._on_message, qos, raw=True)

    def _on_message(self, data: bytes, info) -> None:  # two params: rclpy passes MessageInfo
        try:
            recv = 0
            if isinstance(info, dict):
                recv = int(info.get("received_timestamp") or 0)
            self.queue.append((self.topic, recv if recv > 0 else time.time_ns(), bytes(data)))
        except Exception as exc:  # noqa: BLE001 - never let a bad message kill the node
            self.errors += 1
            self.node.get_logger().warning(f"dropped a message on {self.topic}: {exc}")

    def offered_qos(self) -> list:
        """QoS offered by the topic's publishers, as rosbags QoS records (for the bag metadata)."""
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

        def qtime(d) -> QosTime:
            ns = int(d.nanoseconds)
            if ns <= 0 or ns >= 2**62:  # rmw "infinite"/"unspecified"
                return QosTime(*_INFINITE) if ns > 0 else QosTime(0, 0)
            return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

        out = []
        for info in self.node.get_publishers_info_by_topic(self.topic):
            p = info.qos_profile
            try:
                out.append(
                    Qos(
                        history=QosHistory(int(p.history)),
                        depth=int(p.depth),
                        reliability=QosReliability(int(p.reliability)),
                        durability=QosDurability(int(p.durability)),
                        deadline=qtime(p.deadline),
                        lifespan=qtime(p.lifespan),
                        liveliness=QosLiveliness(int(p.liveliness)),
                        liveliness_lease_duration=qtime(p.liveliness_lease_duration),
                        avoid_ros_namespace_conventions=bool(p.avoid_ros_namespace_conventions),
                    )
                )
            except ValueError:
                continue
        return out


class JointStateRecorder(TopicRecorder):
    """The JointState input topic, queued into its own deque (``queue``)."""

    def __init__(self, node, topic: str, depth: int = 1000, best_effort: bool = False, queue=None) -> None:
        from sensor_msgs.msg import JointState

        super().__init__(node, topic, JointState, collections.deque() if queue is None else queue, depth, best_effort)


def _build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="wfs_record",
        description="Record the joint states and the node's answers into a rosbag2 bag (MCAP storage), "
        "with the node's model, its hash and parameters in the metadata.",
    )
    p.add_argument("-o", "--output", help="bag directory to create (default: joint_states_<date-time>)")
    p.add_argument("-t", "--topic", help=f"JointState topic (default {DEFAULT_TOPIC})")
    p.add_argument(
        "--outputs",
        help=f"node outputs to record, comma-separated: {', '.join(OUTPUTS)}, or none "
        f"(default {','.join(DEFAULT_OUTPUTS)})",
    )
    p.add_argument("--node", help=f"the node whose outputs and parameters are recorded (default {DEFAULT_NODE})")
    p.add_argument("--no-node", action="store_true", help="joint states only, no node parameters")
    p.add_argument(
        "--node-timeout",
        type=float,
        default=2.0,
        help="s to wait at the stop for the node's parameters (default 2)",
    )
    p.add_argument("-d", "--duration", type=float, help="stop after this many seconds (default: unlimited)")
    p.add_argument("-n", "--count", type=int, help="stop after this many joint states (default: unlimited)")
    p.add_argument("--overwrite", action="store_true", default=None, help="replace an existing bag at --output")
    p.add_argument("--depth", type=int, help="subscription queue depth (default 1000)")
    p.add_argument(
        "--best-effort", action="store_true", default=None, help="best-effort subscriptions (default reliable)"
    )
    p.add_argument("--no-compress", action="store_true", help="plain MCAP chunks (default zstd)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    return p


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the non-ROS part of ``argv`` (ROS arguments after ``--ros-args`` are ignored here)."""
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if argv is None else argv)
    return _build_parser().parse_args(remove_ros_args(argv)[1:])


def _settings(node, args: argparse.Namespace) -> dict:
    """Merge ROS parameters and CLI options (CLI wins)."""
    defaults = {
        "topic": DEFAULT_TOPIC,
        "output": "",
        "duration": 0.0,
        "count": 0,
        "overwrite": False,
        "depth": 1000,
        "best_effort": False,
        "outputs": ",".join(DEFAULT_OUTPUTS),
        "node": DEFAULT_NODE,
    }
    out = {}
    for name, default in defaults.items():
        value = node.declare_parameter(name, default).value
        cli = getattr(args, name)
        out[name] = cli if cli is not None else value
    if not out["output"]:
        out["output"] = time.strftime("joint_states_%Y_%m_%d-%H_%M_%S")
    if args.no_node:
        out["node"] = ""
    return out


def _choose_outputs(cfg: dict, explicit: bool, node, warn) -> list[tuple[str, str, str, object]]:
    """``(name, topic, type, message class)`` to record."""
    spec = str(cfg["outputs"]).strip()
    names = [] if spec in ("", "none") or not cfg["node"] else [n.strip() for n in spec.split(",") if n.strip()]
    chosen = []
    for name, topic, msgtype in output_topics(names, node.resolve_topic_name(cfg["node"])):
        try:
            cls = message_class(msgtype)
            register_msg_types([msgtype])
        except BagError as exc:
            if explicit:
                raise
            warn(f"default output {name} ({topic}) left out: {exc}")
            continue
        chosen.append((name, topic, msgtype, cls))
    return chosen


def _metadata(cfg, outputs, params_start, params_stop) -> dict[str, str]:
    fields: dict = {
        "recorded_by": f"wfs_record (wfs_ros {wfs_ros_version()})",
        "node": cfg["node"] or None,
        "outputs": [{"topic": t, "type": m} for _, t, m, _ in outputs],
    }
    if params_start is not None:
        fields["parameters"] = params_start
        if params_stop is not None and params_stop != params_start:
            fields["parameters_at_stop"] = params_stop
        model = params_start.get("model")
        if model:
            fields.update(model_fingerprint(str(model)))
    elif cfg["node"]:
        fields["parameters_error"] = f"no answer from the parameter services of {cfg['node']} during the recording"
    else:
        fields["parameters_error"] = "no node given (--no-node)"
    return custom_data(**fields)


def main(argv: Sequence[str] | None = None) -> int:
    enable_crash_tracebacks()
    argv = list(sys.argv if argv is None else argv)
    args = parse_args(argv)  # --help exits here, before ROS starts

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    from wfs_ros.apps.params_client import ParamSnapshot

    stop = {"reason": ""}

    def _on_signal(signum, _frame):
        stop["reason"] = signal.Signals(signum).name

    def say(text: str) -> None:
        if not args.quiet:
            print(f"wfs_record: {text}", flush=True)

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    old_handlers = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = rclpy.create_node("wfs_recorder")
    writer = None
    rc = 0
    try:
        cfg = _settings(node, args)
        topic = node.resolve_topic_name(cfg["topic"])
        queue: collections.deque = collections.deque()
        rec = JointStateRecorder(node, topic, depth=cfg["depth"], best_effort=cfg["best_effort"], queue=queue)
        outputs = _choose_outputs(
            cfg, args.outputs is not None, node, lambda t: print(f"wfs_record: warning: {t}", file=sys.stderr)
        )
        recs = {topic: rec}
        for _name, out_topic, _type, cls in outputs:
            recs[out_topic] = TopicRecorder(node, out_topic, cls, queue, cfg["depth"], cfg["best_effort"])
        snapshot = ParamSnapshot(node, node.resolve_topic_name(cfg["node"])) if cfg["node"] else None
        params_start = params_stop = None
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        count_limit = int(cfg["count"] or 0)
        duration = float(cfg["duration"] or 0.0)
        out_path = Path(cfg["output"])
        if out_path.exists() and not cfg["overwrite"]:
            raise BagError(f"{out_path} exists already (use --overwrite)")
        say(f"recording {' '.join(recs)} -> {out_path}")

        def open_writer() -> BagWriter:
            w = BagWriter(
                out_path,
                topic,
                overwrite=bool(cfg["overwrite"]),
                compress=not args.no_compress,
                offered_qos=rec.offered_qos() or None,
            )
            for _name, out_topic, msgtype, _cls in outputs:
                w.add_topic(out_topic, msgtype, recs[out_topic].offered_qos() or None)
            return w

        t_start = time.monotonic()
        t_first = t_last = None
        matched = 0
        matched_out: dict[str, int] = {}
        draining = False
        while True:
            if stop["reason"] and not draining:
                # stopped by a signal or the duration: take what the middleware already received
                draining, drain_deadline = True, time.monotonic() + 1.0
            before = len(queue)
            executor.spin_once(timeout_sec=0.0 if draining else 0.05)
            stop_now = draining and (len(queue) == before or time.monotonic() > drain_deadline)
            n_pub = rec.subscription.get_publisher_count()
            if n_pub != matched:
                matched = n_pub
                say(f"matched {n_pub} publisher(s)")  # a line other processes may wait for
            for t, r in recs.items():
                if t != topic and (n_out := r.subscription.get_publisher_count()) != matched_out.get(t, 0):
                    matched_out[t] = n_out
                    say(f"output {t}: matched {n_out} publisher(s)")
            if snapshot is not None and params_start is None and snapshot.poll():
                params_start = snapshot.values
                say(f"read {len(params_start)} parameters of {snapshot.node_name}")
            while queue and not (count_limit and writer is not None and writer.count >= count_limit):
                msg_topic, recv_ns, data = queue.popleft()
                if writer is None:  # create the bag on the first message, with the publishers' QoS
                    writer = open_writer()
                if msg_topic == topic and count_limit and writer.count >= count_limit:
                    continue
                writer.write_serialized(recv_ns, data, topic=msg_topic)
                if msg_topic == topic:
                    t_first = recv_ns if t_first is None else t_first
                    t_last = recv_ns
            if count_limit and writer is not None and writer.count >= count_limit:
                stop["reason"] = stop["reason"] or f"{count_limit} messages"
                break
            if stop_now:
                break
            if duration and not stop["reason"] and time.monotonic() - t_start >= duration:
                stop["reason"] = f"{duration:g} s"
        if snapshot is not None and (params_start is not None or snapshot.available):
            # the parameters at the stop (or, if not read yet, a last try while the node is there)
            if params_start is not None:
                snapshot.restart()
            deadline = time.monotonic() + float(args.node_timeout)
            while not snapshot.poll() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            if params_start is None:
                params_start = snapshot.values
            else:
                params_stop = snapshot.values
        n = writer.count if writer is not None else 0
        if writer is None:  # nothing received: still leave a valid (empty) bag
            writer = open_writer()
        for k, v in _metadata(cfg, outputs, params_start, params_stop).items():
            writer.set_custom_data(k, v)
        counts = dict(writer.counts)
        writer.close()
        span = (t_last - t_first) * 1e-9 if n > 1 else 0.0
        dropped = sum(r.errors for r in recs.values())
        extra = "".join(f", {c} on {t}" for t, c in counts.items() if t != topic)
        say(
            f"stopped ({stop['reason']}); wrote {n} messages spanning {span:.3f} s{extra} to {out_path}"
            + (f"; {dropped} dropped" if dropped else "")
        )
        if not args.quiet:
            print(json.dumps({"bag": str(out_path), "counts": counts}), flush=True)
    except BagError as exc:
        print(f"wfs_record: error: {exc}", file=sys.stderr, flush=True)
        rc = 2
    finally:
        if writer is not None:
            try:
                writer.close()
            except Exception as exc:  # noqa: BLE001 - report, keep shutting down
                print(f"wfs_record: error closing bag: {exc}", file=sys.stderr)
                rc = rc or 3
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for s, h in old_handlers.items():
            signal.signal(s, h)
    return rc


if __name__ == "__main__":
    sys.exit(main())
