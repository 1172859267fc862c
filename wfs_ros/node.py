"""``wfs_node``: the GH-constrained Wrench Feasible Set of a human arm, every cycle, over ROS 2.

Run (pip-only venv)::

    wfs_node --ros-args --params-file config/wfs.yaml

or, on an apt ROS 2 Jazzy install after ``colcon build``::

    ros2 run wfs_ros wfs_node --ros-args --params-file install/wfs_ros/share/wfs_ros/config/wfs.yaml

Interfaces (names relative to the node, default node name ``wfs_node``):

======================  =====================================  =====================================
``input_topic``         sensor_msgs/JointState (sub)           default ``/human/joint_states``
``~/wfs``               wfs_msgs/WrenchFeasibleSet (pub)       one answer per input stamp
``~/polytope_marker``   visualization_msgs/Marker (pub)        TRIANGLE_LIST at the hand
``~/gh_jrf``            geometry_msgs/Vector3Stamped (pub)     GH JRF, model world frame (below)
``/diagnostics``        diagnostic_msgs/DiagnosticArray (pub)  every ``diagnostics_period`` s
``~/max_force``         wfs_msgs/srv/MaxForce (service)        exact LP at the latest posture
======================  =====================================  =====================================

Processing: the subscription callback only stores the message in a newest-only slot
(:class:`~wfs_ros.node_io.LatestSlot`) and wakes the worker thread.  The worker takes every
message stored since its last cycle: all but the newest are answered at once with
``STATUS_SUPERSEDED`` (no geometry), the newest goes through the stamp policy and the input
layer (:mod:`wfs_ros.node_io`) and is computed.  A slow cycle therefore never builds a
backlog, and every input stamp gets exactly one answer (a duplicate of an already answered
stamp gets none; it is counted in the diagnostics).

GH JRF topic: the JRF F_H/S (N, model world frame, frame ``frame_id``) of the polytope vertex
that maximises the *first* configured output direction (``front`` = +x when
``output_directions`` is empty): the shoulder load of the strongest push that way.

Every callback body is guarded: an exception becomes a status answer
(``STATUS_INTERNAL_ERROR``) and a log line, never a dead node.  Bad startup parameters or a
bad model print one error line and exit with code 2.
"""
from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass

import numpy as np

from .core import result as core_status
from .core.problem import CONSTRAINT_MODES, WFSOptions
from .core.constraints import POLYGON_KINDS
from .lp import BACKENDS
from .models.base import COORDINATES, FORCE_MODELS, NAMED_DIRECTIONS
from .node_io import (
    DUPLICATE, OUT_OF_RANGE_POLICIES, REJECTED, STAMP_DROPPED, JointMapper, LatestSlot,
    NodeStats, StampGate, parse_joint_map, stamp_to_ns,
)

try:  # rclpy is needed to run the node, not to import the pure helpers of this module
    import rclpy
    from rclpy.node import Node
except ImportError:  # pragma: no cover
    rclpy = None
    Node = object

#: parameters that may change while the node runs (validated in _on_set_parameters)
RUNTIME_PARAMETERS = (
    "constraints", "ratio_cc", "ratio_ap", "sides", "polygon", "f_max", "tol", "max_lps", "lp",
    "gravity", "warm_start", "output_directions", "out_of_range", "future_stamp_tolerance",
    "frame_id", "marker_scale",
)
SWITCH_INTERVAL_S = 0.0005
DEFAULT_DIRECTIONS = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0]  # front, up, left


class StartupError(RuntimeError):
    """Bad parameters or model: printed as one line, exit code 2."""


@dataclass(frozen=True)
class RuntimeConfig:
    """The part of the configuration that may change at runtime (immutable snapshot)."""

    options: WFSOptions
    directions: np.ndarray  # (n, 3) unit
    out_of_range: str
    future_tolerance_s: float
    frame_id: str
    marker_scale: float
    warm: bool

    @property
    def jrf_direction(self) -> np.ndarray:
        return self.directions[0] if len(self.directions) else NAMED_DIRECTIONS["front"]


def build_runtime_config(v: dict) -> RuntimeConfig:
    """From parameter values (a dict name -> value); raises ValueError with the reason."""
    if v["lp"] not in BACKENDS:
        raise ValueError(f"lp must be one of {list(BACKENDS)}, got {v['lp']!r}")
    opts = WFSOptions(constraints=v["constraints"], ratio_cc=float(v["ratio_cc"]), ratio_ap=float(v["ratio_ap"]),
                      sides=int(v["sides"]), polygon=v["polygon"], f_max=float(v["f_max"]), gravity=bool(v["gravity"]),
                      tol=float(v["tol"]), max_lps=int(v["max_lps"]), lp=v["lp"])
    d = np.asarray(list(v["output_directions"] or []), dtype=float)
    if d.size % 3:
        raise ValueError(f"output_directions needs 3 numbers per direction, got {d.size}")
    d = d.reshape(-1, 3)
    n = np.linalg.norm(d, axis=1)
    if not np.all(np.isfinite(d)) or np.any(n < 1e-12):
        raise ValueError("output_directions must be finite and non-zero")
    if v["out_of_range"] not in OUT_OF_RANGE_POLICIES:
        raise ValueError(f"out_of_range must be one of {list(OUT_OF_RANGE_POLICIES)}, got {v['out_of_range']!r}")
    fid = str(v["frame_id"]).strip()
    if not fid:
        raise ValueError("frame_id must not be empty")
    return RuntimeConfig(options=opts, directions=d / n[:, None] if len(d) else d,
                         out_of_range=v["out_of_range"], future_tolerance_s=float(v["future_stamp_tolerance"]),
                         frame_id=fid, marker_scale=float(v["marker_scale"]), warm=bool(v["warm_start"]))


@dataclass
class _Item:
    msg: object
    recv_mono: float
    recv_clock_ns: int


def _param_specs():
    """(name, default or type, description, extra descriptor kwargs, read_only)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange
    from rclpy.parameter import Parameter

    def fr(a, b):
        return {"floating_point_range": [FloatingPointRange(from_value=float(a), to_value=float(b), step=0.0)]}

    def ir(a, b):
        return {"integer_range": [IntegerRange(from_value=int(a), to_value=int(b), step=1)]}

    T = Parameter.Type
    return [
        ("model", "myoarm", "arm model: 'myoarm' (embedded) or a path to an OpenSim .osim file", {}, True),
        ("forces", "constant", f"muscle force model: one of {list(FORCE_MODELS)}", {}, True),
        ("hand_body", "", "body carrying the hand point ('' = the model's default)", {}, True),
        ("hand_point", T.DOUBLE_ARRAY, "hand point [x, y, z] (m) in hand_body or the model's hand reference "
                                       "body; unset or [] = the model's default (MCP3 centre)", {}, True),
        ("constraints", "disloc+comp", f"GH constraints: one of {list(CONSTRAINT_MODES)}", {}, False),
        ("ratio_cc", 0.5, "non-dislocation ellipse ratio, cranio-caudal (|shear_y| / |compression|)", fr(0.01, 5.0), False),
        ("ratio_ap", 0.3, "non-dislocation ellipse ratio, antero-posterior (|shear_z| / |compression|)", fr(0.01, 5.0), False),
        ("sides", 16, "sides of the polygon approximating the ellipse", ir(3, 360), False),
        ("polygon", "inscribed", f"polygon kind: one of {list(POLYGON_KINDS)}", {}, False),
        ("f_max", 1500.0, "maximum GH compression (N), with constraints=disloc+comp", fr(1.0, 1e5), False),
        ("tol", 1.0, "ICHM convergence tolerance (N)", fr(1e-3, 1e3), False),
        ("max_lps", 20000, "LP budget per cycle (ICHM iteration cap)", ir(10, 10_000_000), False),
        ("lp", "highs", f"LP backend: one of {list(BACKENDS)}", {}, False),
        ("gravity", False, "include the arm segments' weight (the paper neglects it)", {}, False),
        ("warm_start", True, "seed each cycle with the previous one's LP bases (a large posture jump or a failure starts cold)", {}, False),
        ("output_directions", DEFAULT_DIRECTIONS, "capacity directions, model world frame, flat list with "
                                                  "3 numbers per direction (normalised)", {}, False),
        ("joint_map", T.STRING_ARRAY, "extra joint-name mappings 'source_joint=coordinate' on top of the "
                                      f"defaults (each of {list(COORDINATES)} and its '_r' variant)", {}, True),
        ("input_topic", "/human/joint_states", "sensor_msgs/JointState input topic", {}, True),
        ("output_topic", "~/wfs", "wfs_msgs/WrenchFeasibleSet output topic", {}, True),
        ("marker_topic", "~/polytope_marker", "visualization_msgs/Marker output topic", {}, True),
        ("jrf_topic", "~/gh_jrf", "geometry_msgs/Vector3Stamped GH JRF output topic", {}, True),
        ("diagnostics_topic", "/diagnostics", "diagnostic_msgs/DiagnosticArray topic", {}, True),
        ("service_name", "~/max_force", "wfs_msgs/srv/MaxForce service name", {}, True),
        ("qos_depth", 100, "input subscription queue depth (keep-last): must cover the input arriving during the longest GIL stall of a cycle (100 = 1 s at 100 Hz)", ir(1, 10000), True),
        ("out_of_range", "clamp", "angles outside the model range: 'clamp' (reported) or 'reject'", {}, False),
        ("future_stamp_tolerance", 1.0, "stamps further ahead of the node clock (s) are processed but "
                                        "reported", fr(0.0, 3600.0), False),
        ("frame_id", "wfs_model_world", "frame_id of every output (the model world frame)", {}, False),
        ("marker_scale", 0.001, "marker / rerun force scale, m per N (0.001 = 1 mm per N)", fr(1e-6, 1.0), False),
        ("diagnostics_period", 1.0, "diagnostics period (s)", fr(0.05, 60.0), True),
        ("rerun", "off", "rerun sink: 'off', 'file:PATH.rrd', 'spawn' (local viewer) or 'serve' (gRPC server "
                         "that rerun binds to ALL interfaces, 0.0.0.0: opt-in, trusted networks only)", {}, True),
        ("rerun_unconstrained", False, "also compute and log the unconstrained polytope (doubles the cost)", {}, True),
    ]


class WFSNode(Node):
    """See the module docstring.  Construction raises :class:`StartupError` on bad input."""

    def __init__(self, node_name: str = "wfs_node", **kwargs):
        super().__init__(node_name, **kwargs)
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import Vector3Stamped
        from rcl_interfaces.msg import ParameterDescriptor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from visualization_msgs.msg import Marker
        from wfs_msgs.msg import WrenchFeasibleSet
        from wfs_msgs.srv import MaxForce

        self._closed = False
        self._worker = None
        self.sink = None
        # -- parameters ------------------------------------------------------------------------
        self._specs = {s[0]: s for s in _param_specs()}
        for name, default, desc, extra, ro in self._specs.values():
            d = ParameterDescriptor(description=desc, read_only=ro, **extra)
            try:
                self.declare_parameter(name, default, d)
            except Exception as exc:  # noqa: BLE001 - wrong type / out of range in the params file
                raise StartupError(f"parameter '{name}': {exc}") from exc
        overrides = getattr(self, "_parameter_overrides", {}) or {}
        unknown = sorted(k for k in overrides if not self.has_parameter(k) and not k.startswith("qos_overrides."))
        if unknown:
            raise StartupError(f"unknown parameter(s) {unknown}; known: {sorted(self._specs)}")
        try:
            self.config = build_runtime_config(self._values())
        except ValueError as exc:
            raise StartupError(f"bad parameters: {exc}") from exc
        v = self._values()
        # -- model and engine -------------------------------------------------------------------
        from .models import load_model

        hand = None
        hp = v["hand_point"]
        if hp is not None and len(hp) not in (0, 3):
            raise StartupError(f"parameter 'hand_point' needs 3 numbers (m), got {len(hp)}")
        if hp is not None and len(hp) == 3:
            hand = (v["hand_body"], list(hp)) if v["hand_body"] else list(hp)
        elif v["hand_body"]:
            hand = (v["hand_body"], [0.0, 0.0, 0.0])
        t0 = time.perf_counter()
        try:
            self.model = load_model(str(v["model"]), forces=str(v["forces"]), hand_point=hand)
        except Exception as exc:  # noqa: BLE001 - missing / corrupt model file, bad body name
            raise StartupError(f"cannot load model {v['model']!r}: {type(exc).__name__}: {exc}") from exc
        self.model_name = getattr(self.model, "name", str(v["model"]))
        from .core.engine import CapacityEngine

        self.engine = CapacityEngine(self.model, self.config.options, directions=self.config.directions,
                                     warm=self.config.warm)
        self.free_engine = None
        if v["rerun_unconstrained"]:
            self.free_engine = CapacityEngine(self.model, self.config.options.with_(constraints="none"),
                                              warm=self.config.warm)
        try:
            jmap = parse_joint_map(v["joint_map"] or [])
            self.mapper = JointMapper(self.model.ranges, jmap, out_of_range=self.config.out_of_range)
            self.gate = StampGate(future_tolerance_s=self.config.future_tolerance_s)
        except ValueError as exc:
            raise StartupError(f"bad parameters: {exc}") from exc
        # -- rerun (opt-in) ------------------------------------------------------------------------
        from .sinks.rerun_sink import RerunSink, parse_rerun_mode

        try:
            mode = parse_rerun_mode(str(v["rerun"]))
            self.sink = RerunSink(mode, scale_m_per_n=self.config.marker_scale,
                                  jrf_direction=self.config.jrf_direction, recording_name=node_name)
        except Exception as exc:  # noqa: BLE001
            raise StartupError(f"parameter 'rerun': {exc}") from exc
        if mode.kind == "serve":
            self.get_logger().warning(f"rerun gRPC server listening on ALL interfaces: {self.sink.url}")
        # -- ROS interfaces -----------------------------------------------------------------------
        self._W = WrenchFeasibleSet
        self._MaxForce = MaxForce
        self.stats = NodeStats(window_s=5.0)
        self.slot = LatestSlot()
        self._lock = threading.Lock()  # guards self.config and self._latest
        self._latest = None  # (stamp_ns, Cycle) of the newest computed posture
        self._last_counts: dict = {}
        rel = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
        # a cycle may end with a burst of superseded answers (input rate x cycle time): deep history
        # so a reliable subscriber gets every one of them
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_wfs = self.create_publisher(WrenchFeasibleSet, v["output_topic"], out_qos)
        self.pub_marker = self.create_publisher(Marker, v["marker_topic"], rel)
        self.pub_jrf = self.create_publisher(Vector3Stamped, v["jrf_topic"], rel)
        self.pub_diag = self.create_publisher(DiagnosticArray, v["diagnostics_topic"], rel)
        in_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(v["qos_depth"]),
                            reliability=ReliabilityPolicy.RELIABLE)
        self.sub = self.create_subscription(JointState, v["input_topic"], self._on_joint_state, in_qos)
        self.srv = self.create_service(MaxForce, v["service_name"], self._on_max_force)
        self.timer = self.create_timer(float(v["diagnostics_period"]), self._on_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run_worker, name="wfs_worker", daemon=True)
        self._worker.start()
        o = self.config.options
        self.get_logger().info(
            f"model {self.model_name} ({len(getattr(self.model, 'muscles', ()))} muscles, loaded in "
            f"{time.perf_counter() - t0:.2f} s); constraints {o.constraints}, tol {o.tol} N, lp {o.lp}, "
            f"warm {self.engine.warm}; input {self.sub.topic_name} -> {self.pub_wfs.topic_name}; rerun {mode.kind}")

    # ---------------------------------------------------------------------------- parameters
    def _values(self) -> dict:
        from rclpy.exceptions import ParameterUninitializedException

        out = {}
        for name in self._specs:
            try:
                out[name] = self.get_parameter(name).value
            except ParameterUninitializedException:
                out[name] = None
        return out

    def _on_set_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult

        try:
            v = self._values()
            for p in params:
                if p.name not in self._specs:
                    continue
                if p.name not in RUNTIME_PARAMETERS:
                    return SetParametersResult(successful=False,
                                               reason=f"'{p.name}' can only be set at startup (restart the node)")
                v[p.name] = p.value
            cfg = build_runtime_config(v)
            if cfg.options.lp != self.config.options.lp:
                from .lp import make_backend

                make_backend(cfg.options.lp)  # importable?
        except Exception as exc:  # noqa: BLE001 - any invalid value: refused with the reason
            return SetParametersResult(successful=False, reason=f"refused: {exc}")
        with self._lock:
            self.config = cfg
        self.get_logger().info("parameters changed: " + ", ".join(f"{p.name}={p.value}" for p in params))
        return SetParametersResult(successful=True, reason="")

    def _apply_config(self, cfg: RuntimeConfig) -> None:
        """Worker thread, between cycles."""
        warm = cfg.warm
        if cfg.options != self.engine.options or warm != self.engine.warm:
            self.engine.set_options(cfg.options)
            self.engine.warm = warm
            if self.free_engine is not None:
                self.free_engine.set_options(cfg.options.with_(constraints="none"))
                self.free_engine.warm = warm
        if cfg.directions.shape != self.engine.directions.shape or not np.array_equal(cfg.directions,
                                                                                      self.engine.directions):
            self.engine.directions = cfg.directions
        self.mapper.out_of_range = cfg.out_of_range
        self.gate.future_tol_ns = int(round(cfg.future_tolerance_s * 1e9))
        if self.sink is not None:
            self.sink.scale = cfg.marker_scale
            self.sink.jrf_direction = np.asarray(cfg.jrf_direction, float)

    # ---------------------------------------------------------------------------- callbacks
    def _on_joint_state(self, msg) -> None:
        """Hand-off only: store, wake the worker."""
        try:
            self.stats.on_receive()
            self.slot.put(_Item(msg, time.monotonic(), self.get_clock().now().nanoseconds))
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"joint state callback: {type(exc).__name__}: {exc}")

    def _run_worker(self) -> None:
        while not self._stop.is_set():
            try:
                superseded, latest = self.slot.take(timeout=0.2)
                if latest is None:
                    continue
                with self._lock:
                    cfg = self.config
                self._apply_config(cfg)
                newer = self._stamp_of(latest)
                for item in superseded:
                    self._answer_superseded(item, newer, cfg)
                self._process(latest, cfg)
            except Exception as exc:  # noqa: BLE001 - the worker never dies
                self.get_logger().error(f"worker: {type(exc).__name__}: {exc}")

    @staticmethod
    def _stamp_of(item: _Item) -> int:
        try:
            return stamp_to_ns(item.msg.header.stamp.sec, item.msg.header.stamp.nanosec)
        except Exception:  # noqa: BLE001
            return 0

    def _publish_status(self, stamp_ns: int, status: str, text: str, cfg: RuntimeConfig, item: _Item | None,
                        q=None, delete_marker: bool = False) -> None:
        from .ros_convert import delete_marker as _del
        from .ros_convert import status_only_message

        m = status_only_message(stamp_ns, status, text, frame_id=cfg.frame_id, model=self.model_name,
                                coordinate_names=COORDINATES, options=cfg.options, directions=cfg.directions, q=q)
        self.pub_wfs.publish(m)
        if delete_marker:
            self.pub_marker.publish(_del(stamp_ns, frame_id=cfg.frame_id))
        lat = time.monotonic() - item.recv_mono if item is not None else None
        self.stats.on_answer(status, computed=False, latency_s=lat)

    def _gate(self, item: _Item, cfg: RuntimeConfig):
        stamp = self._stamp_of(item)
        v = self.gate.check(stamp, item.recv_clock_ns)
        if v.status == DUPLICATE:
            self.stats.count("duplicate_not_answered")
            self.get_logger().warning(v.reason, throttle_duration_sec=5.0)
            return stamp, None
        if v.status in (STAMP_DROPPED, REJECTED):
            status = "stamp_dropped" if v.status == STAMP_DROPPED else "rejected"
            self._publish_status(stamp, status, v.reason, cfg, item)
            self.get_logger().warning(v.reason, throttle_duration_sec=5.0)
            return stamp, None
        if v.future:
            self.stats.count("future_stamp")
            self.get_logger().warning(v.reason, throttle_duration_sec=5.0)
        return stamp, v

    def _answer_superseded(self, item: _Item, newer_ns: int, cfg: RuntimeConfig) -> None:
        try:
            stamp, v = self._gate(item, cfg)
            if v is None:
                return
            self._publish_status(stamp, "superseded", f"superseded by a newer joint state (stamp {newer_ns} ns) "
                                                      "before it could be processed", cfg, item)
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"superseded answer: {type(exc).__name__}: {exc}")

    def _process(self, item: _Item, cfg: RuntimeConfig) -> None:
        from .ros_convert import delete_marker, jrf_vector, polytope_marker, wfs_message

        stamp = self._stamp_of(item)
        try:
            stamp, v = self._gate(item, cfg)
            if v is None:
                return
            msg = item.msg
            r = self.mapper.map(getattr(msg, "name", None), getattr(msg, "position", None))
            notes = [s for s in (v.reason, r.reason if r.clamped else "") if s]
            if not r.ok:
                self._publish_status(stamp, "rejected", "; ".join([r.reason] + notes), cfg, item, delete_marker=True)
                self.get_logger().warning(f"input rejected: {r.reason}", throttle_duration_sec=5.0)
                return
            try:
                cyc = self.engine.compute(r.q)
            except Exception as exc:  # noqa: BLE001 - solver / model fault: status, then a cold restart
                self.engine.reset()
                self._publish_status(stamp, "internal_error", f"computation failed: {type(exc).__name__}: {exc}",
                                     cfg, item, q=r.q, delete_marker=True)
                self.get_logger().error(f"computation failed: {type(exc).__name__}: {exc}",
                                        throttle_duration_sec=5.0)
                return
            with self._lock:  # before the answer: a client reacting to it sees this posture
                self._latest = (stamp, cyc)
            out = wfs_message(cyc, stamp, frame_id=cfg.frame_id, model=self.model_name, options=cfg.options,
                              directions=cfg.directions, clamped=r.clamped, note="; ".join(notes))
            self.pub_wfs.publish(out)
            lat = time.monotonic() - item.recv_mono
            ok = cyc.result.ok
            if ok:
                self.pub_marker.publish(polytope_marker(cyc, stamp, frame_id=cfg.frame_id,
                                                        scale_m_per_n=cfg.marker_scale))
                j = jrf_vector(cyc, stamp, cfg.jrf_direction, frame_id=cfg.frame_id)
                if j is not None:
                    self.pub_jrf.publish(j)
            else:
                self.pub_marker.publish(delete_marker(stamp, frame_id=cfg.frame_id))
                self.get_logger().warning(f"cycle {stamp}: {cyc.result.status} {cyc.result.detail}",
                                          throttle_duration_sec=5.0)
            status = "clamped" if (ok and r.clamped) else cyc.result.status
            self.stats.on_answer(status, computed=True, latency_s=lat, compute_s=cyc.timings.get("total"))
            self._log_rerun(stamp, cyc, r.q)
        except Exception as exc:  # noqa: BLE001 - one answer even when something unexpected happens
            self.get_logger().error(f"cycle {stamp}: {type(exc).__name__}: {exc}")
            try:
                self._publish_status(stamp, "internal_error", f"{type(exc).__name__}: {exc}", cfg, item,
                                     delete_marker=True)
            except Exception:  # noqa: BLE001
                pass

    def _log_rerun(self, stamp: int, cyc, q) -> None:
        if self.sink is None or not self.sink.enabled:
            return
        try:
            free = self.free_engine.compute(q).result if self.free_engine is not None else None
            self.sink.log_cycle(stamp * 1e-9, cyc, unconstrained=free)
        except Exception as exc:  # noqa: BLE001 - a sink problem never stops the node
            self.get_logger().error(f"rerun: {type(exc).__name__}: {exc}", throttle_duration_sec=10.0)

    # ---------------------------------------------------------------------------- service
    def _on_max_force(self, request, response):
        from .core.exact import ray_lp
        from .core.problem import build_lp
        from .lp import make_backend
        from .ros_convert import time_msg

        R = self._MaxForce.Response
        W = self._W
        response.success = False
        try:
            with self._lock:
                latest, cfg = self._latest, self.config
            if latest is None:
                response.status = R.STATUS_INPUT_REJECTED
                response.message = "no joint state has been processed yet"
                return response
            stamp, cyc = latest
            response.stamp = time_msg(stamp)
            response.coordinates = [float(x) for x in cyc.q]
            u = np.array([request.direction.x, request.direction.y, request.direction.z], float)
            if not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-12:
                response.status = R.STATUS_INPUT_REJECTED
                response.message = "direction must be finite and non-zero"
                return response
            mode = request.constraints or cfg.options.constraints
            if mode not in CONSTRAINT_MODES:
                response.status = R.STATUS_INPUT_REJECTED
                response.message = f"constraints must be '' or one of {list(CONSTRAINT_MODES)}, got {mode!r}"
                return response
            opts = cfg.options.with_(constraints=mode)
            lp = build_lp(cyc.state, opts)
            lam, t = ray_lp(lp, u, None, backend=make_backend(opts.lp))
            if t is None or not math.isfinite(lam):
                response.status = W.STATUS_GH_INFEASIBLE if mode != "none" else W.STATUS_INFEASIBLE
                response.message = f"no feasible hand force along {np.round(u / np.linalg.norm(u), 4).tolist()} " \
                                   f"with constraints {mode!r} (LP infeasible or failed)"
                return response
            t = np.asarray(t, float)
            F = lp.force(t)
            jw = lp.jrf_world(t)
            jg = jw @ lp.R_0_GF
            response.success = True
            response.status = R.STATUS_OK
            response.message = f"constraints {mode}"
            response.force = float(lam)
            response.force_vector.x, response.force_vector.y, response.force_vector.z = (float(x) for x in F)
            response.muscle_names = list(cyc.state.muscles)
            response.tensions = [float(x) for x in t]
            response.jrf_world.x, response.jrf_world.y, response.jrf_world.z = (float(x) for x in jw)
            response.jrf_gf.x, response.jrf_gf.y, response.jrf_gf.z = (float(x) for x in jg)
        except Exception as exc:  # noqa: BLE001
            response.success = False
            response.status = R.STATUS_SOLVER_FAILURE
            response.message = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"max_force: {response.message}")
        return response

    # ---------------------------------------------------------------------------- diagnostics
    def _on_diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        try:
            s = self.stats.snapshot()
            counts = s["counts"]
            bad_keys = ("rejected", "stamp_dropped", "internal_error", core_status.SOLVER_FAILURE,
                        core_status.INFEASIBLE, core_status.GH_INFEASIBLE, core_status.DEGENERATE)
            new_bad = {k: counts.get(k, 0) - self._last_counts.get(k, 0) for k in bad_keys}
            self._last_counts = dict(counts)
            st = DiagnosticStatus()
            st.name = f"{self.get_name()}: wrench feasible set"
            st.hardware_id = self.model_name
            if counts.get("internal_error", 0) and new_bad["internal_error"]:
                st.level = DiagnosticStatus.ERROR
            elif any(new_bad.values()):
                st.level = DiagnosticStatus.WARN
            else:
                st.level = DiagnosticStatus.OK

            def ms(x):
                return f"{1e3 * x:.2f}" if math.isfinite(x) else "nan"

            st.message = (f"in {s['input_rate_hz']:.1f} Hz, out {s['output_rate_hz']:.1f} Hz, latency p50 "
                          f"{ms(s['latency_p50_s'])} ms p99 {ms(s['latency_p99_s'])} ms"
                          + ("; new problems: " + ", ".join(f"{k}={n}" for k, n in new_bad.items() if n)
                             if any(new_bad.values()) else ""))
            kv = [("input_rate_hz", f"{s['input_rate_hz']:.3f}"), ("output_rate_hz", f"{s['output_rate_hz']:.3f}"),
                  ("latency_p50_ms", ms(s["latency_p50_s"])), ("latency_p99_ms", ms(s["latency_p99_s"])),
                  ("compute_p50_ms", ms(s["compute_p50_s"])), ("compute_p99_ms", ms(s["compute_p99_s"])),
                  ("received", str(s["received"])), ("answered", str(s["answered"]))]
            kv += [(f"count_{k}", str(n)) for k, n in sorted(counts.items())]
            st.values = [KeyValue(key=k, value=v) for k, v in kv]
            arr = DiagnosticArray()
            arr.header.stamp = self.get_clock().now().to_msg()
            arr.status = [st]
            self.pub_diag.publish(arr)
        except Exception as exc:  # noqa: BLE001
            self.get_logger().error(f"diagnostics: {type(exc).__name__}: {exc}", throttle_duration_sec=10.0)

    # ---------------------------------------------------------------------------- shutdown
    def close(self) -> None:
        """Stop the worker and flush the rerun sink (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._worker is not None:
            self._stop.set()
            self.slot.close()
            self._worker.join(timeout=10.0)
        if self.sink is not None:
            try:
                self.sink.close()
            except Exception as exc:  # noqa: BLE001
                self.get_logger().error(f"rerun close: {exc}")


def main(argv=None) -> int:
    """Entry point of ``wfs_node``: owns init / spin / shutdown.  Exit code 0, or 2 on a
    startup error (bad parameters / model)."""
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    argv = list(sys.argv if argv is None else argv)
    # The worker thread (capacity core) and the executor thread share the GIL.  With CPython's
    # default 5 ms switch interval the executor gets the GIL only ~200 times per second, too few
    # for 1 kHz input: a short interval keeps the subscription drained (the DDS queue never
    # overflows) at a small cost to the worker.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    rclpy.init(args=argv)
    try:
        node = WFSNode()
    except StartupError as exc:
        print(f"wfs_node: error: {exc}", file=sys.stderr, flush=True)
        rclpy.try_shutdown()
        return 2
    except KeyboardInterrupt:  # interrupted while loading the model
        rclpy.try_shutdown()
        return 130
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    rc = 0
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for step in (node.close, executor.shutdown, node.destroy_node, rclpy.try_shutdown):
            try:
                step()
            except Exception as exc:  # noqa: BLE001 - report, keep shutting down
                print(f"wfs_node: shutdown: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                rc = 1
    return rc


if __name__ == "__main__":
    sys.exit(main())
