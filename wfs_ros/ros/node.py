"""``wfs_node``: the GH-constrained Wrench Feasible Set of a human arm, every cycle, over ROS 2.

Run ``wfs_node --ros-args --params-file config/wfs.yaml`` (after ``colcon build``:
``ros2 run wfs_ros wfs_node ...``).  Each sensor_msgs/JointState on ``input_topic`` gets exactly
one wfs_msgs/WrenchCapacity answer on ``~/capacity`` with its stamp, and one
wfs_msgs/WrenchFeasibleSet (the full polytope) on ``~/wfs`` while someone subscribes there.  This module wires the
parameters (:mod:`.params`) to the capacity engine, the cycles (:mod:`.cycle`), the
publishers, the ``~/max_force`` service (:mod:`.service`) and ``/diagnostics``
(:mod:`.diagnostics`); :func:`spin` runs the callbacks and the cycles on one thread.
Interfaces, QoS, policies and the network setup: docs/node.md.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import (
    ConditionReachedException,
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
    TimeoutException,
)
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSPolicyKind, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker
from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet
from wfs_msgs.srv import MaxForce

from .. import enable_crash_tracebacks, limit_blas_threads
from ..conventions import Status
from ..core.engine import CapacityEngine
from . import params
from .cycle import CycleWorker, Item, Outputs, StageTrace
from .dds import loopback_profile
from .diagnostics import Diagnostics
from .frames import PoseBuffer
from .inputs import CopyFilter, InputPipeline, JointMapper, NodeStats, StampGate, parse_joint_map
from .params import StartupError
from .service import answer_max_force
from .wrench import WrenchBuffer

#: the QoS policies ``qos_overrides.<topic>.<publisher|subscription>.<policy>`` may set
QOS_OVERRIDABLE = (QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY, QoSPolicyKind.DURABILITY)
#: keep-last depth of the ~/capacity and ~/wfs publishers: a slow cycle ends with a burst of
#: superseded answers (input rate x cycle time), which a reliable reader must be able to get
OUTPUT_DEPTH = 1000


def _reliable(depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def _overridable() -> QoSOverridingOptions:
    return QoSOverridingOptions(policy_kinds=QOS_OVERRIDABLE)


class WFSNode(Node):
    """Parameters -> model and engine -> worker and publishers.  Raises :class:`StartupError`
    on bad parameters or a bad model."""

    def __init__(self, node_name: str = "wfs_node", argv: list | None = None, **kwargs):
        """``argv``: the process' command line, to check that every ``-p NAME:=VALUE`` was applied."""
        super().__init__(node_name, **kwargs)
        self.worker = self.sink = self.rerun = None
        self._closed = False
        params.declare(self)
        params.check_command_line(self, argv, node_name)
        v = params.values(self)
        self.fqn = self.get_fully_qualified_name()
        self.side = str(v["side"])
        try:
            cfg = params.build_runtime_config(v, self.fqn)
        except ValueError as exc:
            raise StartupError(f"bad parameters: {exc}") from exc
        t0 = time.perf_counter()
        self.model = self._load_model(v)
        self.model_name = getattr(self.model, "name", str(v["model"]))
        self.engine = CapacityEngine(self.model, cfg.options, directions=cfg.directions, warm=cfg.warm)
        try:
            self.mapper = JointMapper(
                self.model.ranges,
                parse_joint_map(v["joint_map"] or [], side=self.side),
                out_of_range=cfg.out_of_range,
            )
            gate = StampGate(future_tolerance_s=cfg.future_tolerance_s)
        except ValueError as exc:
            raise StartupError(f"bad parameters: {exc}") from exc
        rerun_mode = self._start_rerun(v, cfg, node_name)
        free_engine = None  # the polytope without GH constraints: computed by the worker, logged by rerun
        if self.rerun is not None and v["rerun_unconstrained"]:
            free_engine = CapacityEngine(self.model, cfg.options.with_(constraints="none"), warm=cfg.warm)

        self.stats = NodeStats(window_s=5.0)
        # JIT and one cold cycle before any endpoint exists: the first answer is a normal cycle
        self.warmup_s = self._warm_up(cfg, free_engine)
        qo = _overridable
        self.pub_capacity = self.create_publisher(
            WrenchCapacity, v["capacity_topic"], _reliable(OUTPUT_DEPTH), qos_overriding_options=qo()
        )
        self.pub_wfs = self.create_publisher(
            WrenchFeasibleSet, v["output_topic"], _reliable(OUTPUT_DEPTH), qos_overriding_options=qo()
        )
        self.pub_marker = self.create_publisher(Marker, v["marker_topic"], _reliable(10), qos_overriding_options=qo())
        self.pub_jrf = self.create_publisher(Vector3Stamped, v["jrf_topic"], _reliable(10), qos_overriding_options=qo())
        self.pub_diag = self.create_publisher(DiagnosticArray, v["diagnostics_topic"], _reliable(10))
        wrench_topic = str(v["hand_wrench_topic"]).strip()
        self.wrenches = WrenchBuffer(self.resolve_topic_name(wrench_topic)) if wrench_topic else None
        self.poses = self.sub_pose = None
        if v["thorax_pose_topic"]:
            self.poses = PoseBuffer(cfg.base_frame, self.resolve_topic_name(str(v["thorax_pose_topic"])))
            # best effort: matches reliable and best-effort (motion capture) publishers alike
            pose_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
            self.sub_pose = self.create_subscription(PoseStamped, v["thorax_pose_topic"], self._on_pose, pose_qos)
        self.worker = CycleWorker(
            self.engine,
            InputPipeline(self.mapper, gate),
            self.stats,
            Outputs(self.pub_capacity, self.pub_wfs, self.pub_marker, self.pub_jrf),
            cfg,
            self.get_logger(),
            self.model_name,
            max_rate=float(v["max_rate"]),
            free_engine=free_engine,
            rerun=self.rerun,
            poses=self.poses,
            wrenches=self.wrenches,
            trace=StageTrace(str(v["stage_trace"])) if v["stage_trace"] else None,
        )
        # named after the node's fully qualified name: two nodes never share a diagnostics entry
        self.diagnostics = Diagnostics(
            f"{self.fqn}: wrench feasible set ({self.side} arm)", self.model_name, self.stats, self.rerun
        )
        # the input: a reliable subscription (QoS overridable) and, while that one is reliable, a
        # best-effort one for best-effort publishers; a reliable publisher reaches both, and the
        # copy filter passes each of its messages once
        self.copies = CopyFilter()
        depth = int(v["qos_depth"])
        self.sub = self.create_subscription(
            JointState,
            v["input_topic"],
            self._on_joint_state,
            _reliable(depth),
            qos_overriding_options=qo(),
            # a best-effort publisher does not match this one (rclpy would warn): the other takes it
            event_callbacks=SubscriptionEventCallbacks(incompatible_qos=lambda _event: None),
        )
        self.sub_wrench = None
        if self.wrenches is not None:
            # best effort matches reliable and best-effort F/T publishers alike
            wq = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
            self.sub_wrench = self.create_subscription(WrenchStamped, wrench_topic, self._on_wrench, wq)
        self.sub_best_effort = None
        if self.sub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
            be = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=self.sub.qos_profile.depth or depth,
                reliability=ReliabilityPolicy.BEST_EFFORT,
            )
            # raw: a copy of a reliable publisher's message is dropped before it is deserialised
            self.sub_best_effort = self.create_subscription(
                JointState, v["input_topic"], self._on_joint_state, be, raw=True
            )
        self.srv = self.create_service(MaxForce, v["service_name"], self._on_max_force)
        self.timer = self.create_timer(float(v["diagnostics_period"]), self._on_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        o = cfg.options
        self.get_logger().info(
            f"model {self.model_name} ({len(getattr(self.model, 'muscles', ()))} muscles); constraints "
            f"{o.constraints}, tol {o.tol} N, lp {o.lp}, warm {self.engine.warm}; {self.side} arm; input "
            f"{self.sub.topic_name} ({self._qos_text(self.sub)}{' + best effort' if self.sub_best_effort else ''})"
            f" -> {self.pub_capacity.topic_name} ({self._qos_text(self.pub_capacity)}), {self.pub_wfs.topic_name} "
            f"in frame {cfg.frame_id}"
            + (f" (thorax pose from {self.sub_pose.topic_name})" if self.sub_pose is not None else "")
            + (f"; hand wrench {self.sub_wrench.topic_name}" if self.sub_wrench is not None else "")
            + f"; rerun {rerun_mode}; ready {time.perf_counter() - t0:.2f} s after the start (warm-up "
            f"{self.warmup_s:.2f} s: JIT and one cold cycle)"
        )

    def take_inputs(self) -> int:
        """Takes every message waiting in the input subscriptions' queues, each through the
        subscription callback (the executor takes one per subscription per wait, ~0.3 ms of
        Python each: too slow for 1 kHz input); returns how many."""
        return sum(self._take(sub, self._on_joint_state) for sub in (self.sub, self.sub_best_effort))

    def take_wrenches(self, limit: int = 1000) -> int:
        """Takes every hand wrench waiting in its subscription's queue into the buffer (as
        :meth:`take_inputs`); returns how many.  Called right before a cycle, so the wrench stamped
        like its joint state is there when it arrived."""
        return self._take(self.sub_wrench, lambda msg, _info: self._on_wrench(msg), limit)

    def _take(self, sub, callback, limit: int | None = None) -> int:
        """Takes up to ``limit`` (None: all) waiting messages of ``sub`` (None: none) straight from
        its queue, each to ``callback(msg, info)``."""
        n = 0
        while sub is not None and (limit is None or n < limit):
            try:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
            except Exception as exc:  # noqa: BLE001 - e.g. destroyed at shutdown
                self.get_logger().error(f"take: {type(exc).__name__}: {exc}", throttle_duration_sec=10.0)
                break
            if got is None:
                break
            callback(*got)
            n += 1
        return n

    @staticmethod
    def _qos_text(entity) -> str:
        q = entity.qos_profile
        hist = f"keep last {q.depth}" if q.history == HistoryPolicy.KEEP_LAST else "keep all"
        return f"{q.reliability.name.lower()}, {hist}"

    def _warm_up(self, cfg: params.RuntimeConfig, free_engine) -> float:
        """One cycle at the middle of the model's ranges through the engine(s) and the message
        builders (numba loads or compiles the kernels, HiGHS and the caches start), then the warm
        state is dropped: the first input starts cold as before, without the one-off costs."""
        from .convert import capacity_message, wfs_message

        t0 = time.perf_counter()
        q = np.mean(np.asarray(self.model.ranges, float), axis=1)
        for eng in (self.engine, free_engine):
            if eng is None:
                continue
            try:
                cyc = eng.compute(q)
                if eng is self.engine:
                    kw = dict(frame_id=cfg.frame_id, directions=cfg.directions)
                    capacity_message(cyc, 1, jrf_direction=cfg.jrf_direction, **kw)
                    wfs_message(cyc, 1, model=self.model_name, options=cfg.options, **kw)
            except Exception as exc:  # noqa: BLE001 - the first input will say what is wrong
                self.get_logger().warning(f"warm-up cycle failed: {type(exc).__name__}: {exc}")
            eng.reset()
            eng.last = None
        return time.perf_counter() - t0

    def _load_model(self, v: dict):
        from .. import models
        from ..models.mirror import for_side

        hand = params.hand_spec(v)
        try:
            model = models.load_model(
                str(v["model"]), forces=str(v["forces"]), hand_point=hand, surrogate=bool(v["model_surrogate"])
            )
            return for_side(model, self.side)
        except Exception as exc:
            raise StartupError(f"cannot load model {v['model']!r}: {type(exc).__name__}: {exc}") from exc

    def _start_rerun(self, v: dict, cfg: params.RuntimeConfig, node_name: str) -> str:
        """The rerun sink (opt-in) and its logging thread; returns the mode's kind."""
        from ..sinks.rerun_sink import RerunSink, RerunWorker, parse_rerun_mode

        try:
            mode = parse_rerun_mode(str(v["rerun"]))
            self.sink = RerunSink(
                mode, scale_m_per_n=cfg.marker_scale, jrf_direction=cfg.jrf_direction, recording_name=node_name
            )
        except Exception as exc:
            raise StartupError(f"parameter 'rerun': {exc}") from exc
        if mode.kind == "serve":
            self.get_logger().warning(f"rerun gRPC server listening on ALL interfaces: {self.sink.url}")
        elif mode.kind == "spawn":
            self.get_logger().warning("rerun viewer spawned: it listens on port 9876 (all interfaces)")
        if self.sink.enabled:
            self.rerun = RerunWorker(self.sink, on_error=self._on_rerun_error)
        return mode.kind

    @property
    def config(self) -> params.RuntimeConfig:
        return self.worker.config

    # -- callbacks: each hands off or answers, none computes a polytope ------------------------------
    def _on_joint_state(self, msg, info) -> None:
        """``msg``: a JointState, or its CDR bytes (the best-effort subscription); ``info``:
        rclpy's message info (None when called directly)."""
        try:
            if info is not None and self.copies.seen(info):
                return  # the same message from a reliable publisher through the other subscription
            if isinstance(msg, bytes):  # DDS matched its type: a JointState
                msg = deserialize_message(msg, JointState)
            self.stats.on_receive()
            dds = int(info.get("received_timestamp", 0)) if info is not None else 0
            self.worker.put(Item(msg, time.monotonic(), self.get_clock().now().nanoseconds, dds))
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"joint state callback: {type(exc).__name__}: {exc}")

    def _on_pose(self, msg) -> None:
        try:
            reason = self.poses.add_msg(msg)
            if reason:
                self.stats.count("pose_invalid_received")
                self.get_logger().warning(f"thorax pose: {reason}", throttle_duration_sec=5.0)
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"thorax pose callback: {type(exc).__name__}: {exc}")

    def _on_wrench(self, msg) -> None:
        try:
            st, f = msg.header.stamp, msg.wrench.force
            self.wrenches.put(
                st.sec * 1_000_000_000 + st.nanosec,
                msg.header.frame_id,
                (f.x, f.y, f.z),
                self.get_clock().now().nanoseconds,
            )
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"hand wrench callback: {type(exc).__name__}: {exc}", throttle_duration_sec=5.0)

    def _on_set_parameters(self, changed):
        try:
            cfg = params.changed_config(params.values(self), changed, self.fqn)
        except Exception as exc:  # noqa: BLE001 - any invalid value: refused with the reason
            return SetParametersResult(successful=False, reason=f"refused: {exc}")
        self.worker.set_config(cfg)
        self.get_logger().info("parameters changed: " + ", ".join(f"{p.name}={p.value}" for p in changed))
        return SetParametersResult(successful=True, reason="")

    def _on_max_force(self, request, response):
        latest, cfg = self.worker.snapshot()
        response = answer_max_force(request, response, latest, cfg)
        if not response.success and response.status == Status.SOLVER_FAILURE.code:
            self.get_logger().error(f"max_force: {response.message}")
        return response

    def _on_diagnostics(self) -> None:
        try:
            self.pub_diag.publish(self.diagnostics.message(self.get_clock().now().to_msg()))
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"diagnostics: {type(exc).__name__}: {exc}", throttle_duration_sec=10.0)

    def _on_rerun_error(self, exc: Exception) -> None:
        self.get_logger().error(f"rerun: {type(exc).__name__}: {exc}", throttle_duration_sec=10.0)

    # -- for in-process tests and tools ------------------------------------------------------------
    def process_now(self, msg, recv_clock_ns: int | None = None) -> None:
        """One cycle on ``msg`` in the calling thread, as the worker would (do not mix with a
        running input subscription)."""
        self.stats.on_receive()
        now = self.get_clock().now().nanoseconds if recv_clock_ns is None else int(recv_clock_ns)
        self.worker.cycle([], Item(msg, time.monotonic(), now))

    def close(self) -> None:
        """Close the cycles (stage trace), log the pending rerun cycle and flush the sink (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.worker is not None:
            self.worker.close()
        try:
            if self.rerun is not None:
                self.rerun.close()
            elif self.sink is not None:
                self.sink.close()
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"rerun close: {exc}")


def run_ready(executor, timeout: float | None, limit: int = 1000) -> int:
    """Runs the callbacks that are ready (at most ``limit``), waiting up to ``timeout`` s (None:
    no limit) for the first one; returns how many ran (0 on timeout or shutdown)."""
    n = 0
    while n < limit:
        try:
            handler, _entity, _node = executor.wait_for_ready_callbacks(timeout_sec=timeout)
        except (TimeoutException, ShutdownException, ConditionReachedException):
            return n
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        n += 1
        timeout = 0.0
    return n


def spin(executor, node: WFSNode, idle_timeout: float = 0.1, stop=None) -> None:
    """The node's loop, on the calling thread: the ready callbacks (inputs into the slot, the
    service, the timer, parameters), then one cycle on the newest input; again.  The computation
    and the ROS work never run at the same time, so no thread waits for the GIL; the inputs that
    arrive during a cycle wait in the subscriptions' queues (``qos_depth``) and are all taken
    right after it.  Returns when the context shuts down (or ``stop``, a threading.Event, is set)."""
    worker = node.worker
    while executor.context.ok() and not (stop is not None and stop.is_set()):
        due = worker.due_in()
        if due is None or due > 0:  # nothing waiting (or max_rate: newer inputs supersede it)
            run_ready(executor, idle_timeout if due is None else min(due, idle_timeout), limit=1)
            node.take_inputs()
            node.take_wrenches()
            worker.answer_superseded()
        else:
            node.take_inputs()  # everything that arrived during the last cycle, at once
            worker.answer_superseded()
            run_ready(executor, 0.0, limit=16)  # the service, timer, parameters
            node.take_inputs()
            node.take_wrenches()
            worker.run_pending()


def _error(text: str) -> None:
    print(f"wfs_node: error: {text}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    """``wfs_node``: init, spin, shutdown.  Exit code 0, 2 on a startup error, 130 if interrupted
    while loading the model.

    SIGINT and SIGTERM only ask :func:`spin` to return (within ``idle_timeout`` or the cycle
    under way); the context is then shut down on this thread, after the node.  rclpy's own
    handler would shut the context down from its signal thread while this thread is inside rcl
    (waiting, taking, publishing)."""
    enable_crash_tracebacks()
    argv = list(sys.argv if argv is None else argv)
    limit_blas_threads()
    with loopback_profile(os.environ) as net_note:  # Fast DDS reads it when the participant is created
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # noqa: BLE001 - e.g. an unparsable --params-file
            lines = str(exc).strip().splitlines()
            _error(
                f"cannot initialise ROS (command line / parameter file): {lines[0] if lines else type(exc).__name__}"
            )
            return 2
        try:
            node = WFSNode(argv=argv)
        except StartupError as exc:
            _error(str(exc))
            rclpy.try_shutdown()
            return 2
        except KeyboardInterrupt:
            rclpy.try_shutdown()
            return 130
    node.get_logger().info(net_note)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda _signum, _frame: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    rc = 0
    try:
        spin(executor, node, stop=stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for s, handler in previous.items():  # a second signal interrupts the shutdown
            signal.signal(s, handler)
        for step in (node.close, executor.shutdown, node.destroy_node, rclpy.try_shutdown):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - report, keep shutting down
                print(f"wfs_node: shutdown: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                rc = 1
    return rc


if __name__ == "__main__":
    sys.exit(main())
