"""The node's cycles: every input stamp gets exactly one answer.

The subscription callback only puts the message into a newest-only slot.  The node's spin loop
(:func:`wfs_ros.ros.loop.spin`) runs every ready callback, then :meth:`CycleWorker.run_pending`
on the same thread: it takes everything stored since the last cycle, answers all but the newest
at once as superseded (no geometry), and the newest goes through the input layer
(:mod:`.inputs`), is computed by the capacity engine and answered.  One Python thread does the
ROS work and the computation in turn, so the two never compete for the GIL (a second thread
made every cycle wait for it: the numba kernels and HiGHS release the GIL and had to win it
back each time).  A failed cycle drops the warm-start state and replaces the LP backend.  With
a ``base_frame``, each computed input first gets its thorax pose (:mod:`.frames`: fixed, or the
newest streamed one at or before its stamp; a stale or invalid pose is answered with its status,
not computed) and the answer is built from the cycle expressed in that frame
(:func:`.frames.express`).  Every model and engine call happens on this thread: with
``rerun_unconstrained`` the polytope without GH constraints is computed here too, after the
answer is published, and only the finished result goes to the rerun sink (its own thread).

With a hand wrench buffer (parameter ``hand_wrench_topic``), each computed answer also carries
the analysis of the wrench nearest in time to its joint state (:mod:`.wrench`,
:mod:`wfs_ros.core.force_analysis`), on this thread, before the answer is published.
"""

from __future__ import annotations

import copy
import math
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from std_msgs.msg import Header

from ..conventions import COORDINATES, Status
from ..core.certify import check_result
from ..core.force_analysis import ForceAnalyzer
from ..sinks.rerun_sink import CycleInfo
from .convert import (
    capacity_message,
    delete_marker,
    jrf_vector,
    polytope_marker,
    status_code,
    status_only_capacity,
    status_only_message,
    time_msg,
    wfs_message,
)
from .frames import OutputFrame, PoseBuffer, express, resolve
from .inputs import InputPipeline, LatestSlot
from .params import RuntimeConfig
from .stamps import DUPLICATE, stamp_to_ns
from .stats import NodeStats
from .wrench import WrenchBuffer


@dataclass
class Item:
    """One received message with its receive times (monotonic s, node clock ns at the callback;
    ``dds_ns``: when DDS received it, wall clock ns from the message info, 0 if unknown)."""

    msg: Any
    recv_mono: float
    recv_clock_ns: int
    dds_ns: int = 0


class StageTrace:
    """Per-answer stage times for benchmarks (``stage_trace`` parameter): one row per answer,
    wall-clock ``time.time_ns()`` values (the node clock is the system clock), saved as ``.npz``
    by :meth:`save`.  Columns :data:`COLUMNS`; 0 where a stage did not happen (not computed)."""

    COLUMNS = ("stamp", "status", "computed", "dds", "recv", "start", "c0", "c1", "built", "published", "lps")

    def __init__(self, path: str, capacity: int = 1 << 18):
        self.path = str(path)
        self.rows = np.zeros((capacity, len(self.COLUMNS)), dtype=np.int64)
        self.n = 0

    def add(self, *row: int) -> None:
        if self.n < len(self.rows):
            self.rows[self.n] = row
            self.n += 1

    def save(self) -> None:
        np.savez(self.path, rows=self.rows[: self.n], columns=np.array(self.COLUMNS))


@dataclass
class Outputs:
    """Where the answers go: rclpy publishers (anything with ``publish`` and ``get_subscription_count``).
    ``capacity`` gets every answer; ``wfs``, ``marker`` and ``jrf`` only while someone subscribes."""

    capacity: Any
    wfs: Any
    marker: Any
    jrf: Any


def stamp_of(item: Item) -> int | None:
    try:
        return stamp_to_ns(item.msg.header.stamp.sec, item.msg.header.stamp.nanosec)
    except Exception:  # noqa: BLE001 - the pipeline rejects it with the reason
        return None


class CycleWorker:
    """The cycles; ``engine`` (and ``free_engine``) are used by :meth:`run_pending` /
    :meth:`cycle` only, on the thread that runs them."""

    def __init__(
        self,
        engine,
        inputs: InputPipeline,
        stats: NodeStats,
        outputs: Outputs,
        config: RuntimeConfig,
        logger,
        model_name: str,
        *,
        max_rate: float = 0.0,
        free_engine=None,
        rerun=None,
        trace: StageTrace | None = None,
        poses: PoseBuffer | None = None,
        wrenches: WrenchBuffer | None = None,
    ):
        self.engine, self.free_engine, self.rerun = engine, free_engine, rerun
        self.wrenches = wrenches  # None: the hand force analysis is off
        self.analyzer = ForceAnalyzer() if wrenches is not None else None
        self.trace = trace
        self._t_start = 0  # time.time_ns() at the start of the current cycle (for the trace)
        self.inputs, self.stats, self.out, self.log = inputs, stats, outputs, logger
        self.model_name = model_name
        self.poses = poses  # the streamed thorax poses (None: fixed pose or no base frame)
        self.slot = LatestSlot()
        self._lock = threading.Lock()  # guards _config and latest
        self._config = config
        # (stamp_ns, Cycle in the thorax frame, its OutputFrame) of the newest good cycle: what the
        # service answers at
        self.latest: tuple[int, Any, OutputFrame] | None = None
        self._min_period = 1.0 / max_rate if max_rate > 0 else 0.0
        self._last_cycle = -math.inf
        self._template_cfg: RuntimeConfig | None = None
        self._template: tuple = ()

    # -- configuration and state shared with the callbacks
    @property
    def config(self) -> RuntimeConfig:
        with self._lock:
            return self._config

    def set_config(self, cfg: RuntimeConfig) -> None:
        """Applied before the next cycle."""
        with self._lock:
            self._config = cfg

    def snapshot(self):
        """``(latest, config)`` for the service."""
        with self._lock:
            return self.latest, self._config

    # -- hand-off and the cycle loop's step
    def put(self, item: Item) -> None:
        self.slot.put(item)

    def due_in(self) -> float | None:
        """Seconds until the next cycle may run (<= 0: now), None when no input is waiting."""
        if not len(self.slot):
            return None
        return self._last_cycle + self._min_period - time.monotonic()

    def run_pending(self) -> bool:
        """One cycle on the inputs stored since the last one, if any and ``max_rate`` allows it
        (the inputs arriving meanwhile supersede them); never raises."""
        try:
            due = self.due_in()
            if due is None or due > 0:
                return False
            superseded, latest = self.slot.take(timeout=0)
            if latest is None:
                return False
            self._last_cycle = time.monotonic()
            self.cycle(superseded, latest)
            return True
        except Exception as exc:  # noqa: BLE001 - the loop never dies
            self.log.error(f"cycle: {type(exc).__name__}: {exc}")
            return False

    def answer_superseded(self) -> int:
        """Answers every waiting input but the newest as superseded, now (not with the next
        cycle): the answers leave at the pace the inputs came, not as one burst after a wait
        (``max_rate``) or a slow cycle.  Returns how many."""
        try:
            older, newest = self.slot.take_older()
            if older:
                self._answer_superseded(older, stamp_of(newest), self.config)
            return len(older)
        except Exception as exc:  # noqa: BLE001 - the loop never dies
            self.log.error(f"superseded answers: {type(exc).__name__}: {exc}")
            return 0

    def _answer_superseded(self, items: list, newer, cfg: RuntimeConfig) -> None:
        for item in items:
            try:
                self._not_computed(self.inputs.supersede(stamp_of(item), item.recv_clock_ns, newer), cfg, item)
            except Exception as exc:  # noqa: BLE001 - one bad input never stops the answers to the others
                self.log.error(f"superseded answer: {type(exc).__name__}: {exc}")

    def close(self) -> None:
        """After the last cycle: writes the stage trace (``stage_trace``)."""
        self.slot.close()
        if self.trace is not None:
            self.trace.save()

    # -- one cycle
    def cycle(self, superseded: list, latest: Item) -> None:
        self._t_start = time.time_ns()
        cfg = self.config
        self.apply_config(cfg)
        self._answer_superseded(superseded, stamp_of(latest), cfg)
        self._process(latest, cfg)

    def apply_config(self, cfg: RuntimeConfig) -> None:
        """Between cycles."""
        eng = self.engine
        if cfg.options != eng.options or cfg.warm != eng.warm:
            eng.set_options(cfg.options)
            eng.warm = cfg.warm
        if self.free_engine is not None:
            free = cfg.options.with_(constraints="none")
            if free != self.free_engine.options or cfg.warm != self.free_engine.warm:
                self.free_engine.set_options(free)
                self.free_engine.warm = cfg.warm
        self.inputs.mapper.out_of_range = cfg.out_of_range
        self.inputs.gate.future_tol_ns = int(round(cfg.future_tolerance_s * 1e9))

    def _no_force_text(self) -> str:
        return "" if self.wrenches is None else "not analysed: the answer has no capacity"

    def _templates(self, cfg: RuntimeConfig):
        """Status-only answers of this configuration, built once: an answer without geometry is
        a shallow copy with its own header, status and text (~0.1 ms less per superseded input,
        which counts at 1 kHz)."""
        if self._template_cfg is not cfg:
            kw = dict(frame_id=cfg.frame_id, directions=cfg.directions)
            cap = status_only_capacity(0, Status.SUPERSEDED, "", force_text=self._no_force_text(), **kw)
            full = status_only_message(
                0, Status.SUPERSEDED, "", model=self.model_name, coordinate_names=COORDINATES, options=cfg.options, **kw
            )
            self._template_cfg, self._template = cfg, (cap, full)
        return self._template

    def _status(self, stamp_ns, status, text, cfg, item, q=None, clear_marker=False) -> None:
        cap_t, full_t = self._templates(cfg)
        header = Header(stamp=time_msg(stamp_ns), frame_id=cap_t.header.frame_id)
        code = status_code(status)
        cap = copy.copy(cap_t)  # shares the template's (never modified) arrays; own header
        cap.header, cap.status, cap.status_text = header, code, str(text)
        self.out.capacity.publish(cap)
        if self.out.wfs.get_subscription_count():
            if q is None:
                full = copy.copy(full_t)
                full.header, full.status, full.status_text = header, code, cap.status_text
            else:
                full = status_only_message(
                    stamp_ns,
                    status,
                    text,
                    frame_id=cfg.frame_id,
                    model=self.model_name,
                    coordinate_names=COORDINATES,
                    options=cfg.options,
                    directions=cfg.directions,
                    q=q,
                )
            self.out.wfs.publish(full)
        if self.trace is not None and item is not None:
            t = time.time_ns()
            self.trace.add(
                stamp_ns, status_code(status), 0, item.dds_ns, item.recv_clock_ns, self._t_start, 0, 0, 0, t, 0
            )
        if clear_marker and self.out.marker.get_subscription_count():
            self.out.marker.publish(delete_marker(stamp_ns, frame_id=cfg.frame_id))
        lat = time.monotonic() - item.recv_mono if item is not None else None
        self.stats.on_answer(status, computed=False, latency_s=lat)

    def _not_computed(self, d, cfg, item, clear_marker=False) -> None:
        """Answer (or, for a duplicate, count) a decision that is not computed."""
        if d.status == DUPLICATE:
            self.stats.on_not_answered("duplicate_not_answered")
            if d.warn:  # the first of a run (the input layer limits how often)
                self.log.warning(d.reason)
            return
        if d.future:
            self.stats.count("future_stamp")
        if d.status != Status.SUPERSEDED:
            self.log.warning(f"input {d.status}: {d.reason}", throttle_duration_sec=5.0)
        self._status(max(d.stamp_ns, 0), d.status, d.reason, cfg, item, clear_marker=clear_marker)

    def _recover(self, cfg: RuntimeConfig) -> None:
        """After a failed cycle: the next cycle starts cold, with a new LP backend (no solver
        state survives; a genuinely infeasible posture costs one backend construction)."""
        from ..lp import make_backend

        self.engine.reset()
        self.engine.backend = make_backend(cfg.options.lp)
        self.stats.count("cold_restart")

    def _process(self, item: Item, cfg: RuntimeConfig) -> None:
        """The newest message of a cycle: decide, compute, answer (exactly once)."""
        t_in = time.perf_counter()
        stamp = stamp_of(item) or 0
        answered = False
        try:
            msg = item.msg
            d = self.inputs.decide(
                stamp_of(item), item.recv_clock_ns, getattr(msg, "name", None), getattr(msg, "position", None)
            )
            stamp = max(d.stamp_ns, 0)
            if not d.compute:
                answered = d.status != DUPLICATE
                self._not_computed(d, cfg, item, clear_marker=d.status == Status.INPUT_REJECTED)
                return
            if d.future:
                self.stats.count("future_stamp")
                self.log.warning(d.reason, throttle_duration_sec=5.0)
            pose = resolve(stamp, cfg, self.poses)
            frame = pose.frame
            if frame is None:  # stale or invalid thorax pose: its status, not computed
                answered = True
                self._status(stamp, pose.status, pose.reason, cfg, item, q=d.q, clear_marker=True)
                self.log.warning(f"cycle {stamp}: {pose.status}: {pose.reason}", throttle_duration_sec=5.0)
                return
            self.engine.directions = frame.to_model(cfg.directions)
            t_c0 = time.perf_counter()
            w_c0 = time.time_ns()
            try:
                cyc = self.engine.compute(d.q)
            except Exception as exc:  # noqa: BLE001 - solver / model fault: status, then a cold restart
                self._recover(cfg)
                answered = True
                text = f"computation failed: {type(exc).__name__}: {exc}"
                self._status(stamp, Status.INTERNAL_ERROR, text, cfg, item, q=d.q, clear_marker=True)
                self.log.error(text, throttle_duration_sec=5.0)
                return
            t_c1 = time.perf_counter()
            w_c1 = time.time_ns()
            res = cyc.result
            problem = check_result(res) if res.ok else ""
            if problem:  # the core claimed a polytope that is not one: never published as such
                self._recover(cfg)
                answered = True
                text = f"result rejected by the node: {problem}"
                self._status(stamp, Status.SOLVER_FAILURE, text, cfg, item, q=d.q, clear_marker=True)
                self.log.error(f"cycle {stamp}: result rejected: {problem}", throttle_duration_sec=5.0)
                return
            ok = res.ok
            if not ok:  # empty set, solver failure, degenerate
                self._recover(cfg)
            with self._lock:  # before the answer: a client reacting to it sees this posture
                if ok:
                    self.latest = (stamp, cyc, frame)
            clamped = d.status == Status.INPUT_CLAMPED
            force, force_text = self._force(stamp, cfg, res, frame) if ok else (None, self._no_force_text())
            cyc.force = force  # thorax frame; express() gives its applied force in the output frame
            out = express(cyc, frame)  # everything the answers carry, in the output frame
            cap = capacity_message(
                out,
                stamp,
                frame_id=cfg.frame_id,
                directions=cfg.directions,
                jrf_direction=cfg.jrf_direction,
                clamped=clamped,
                note=d.reason,
                force=out.force,
                force_text=force_text,
            )
            full = None
            if self.out.wfs.get_subscription_count():
                full = wfs_message(
                    out,
                    stamp,
                    frame_id=cfg.frame_id,
                    model=self.model_name,
                    options=cfg.options,
                    directions=cfg.directions,
                    clamped=clamped,
                    note=d.reason,
                )
            t_m = time.perf_counter()
            w_m = time.time_ns()
            self.out.capacity.publish(cap)
            answered = True
            if self.trace is not None:
                self.trace.add(
                    stamp,
                    cap.status,
                    1,
                    item.dds_ns,
                    item.recv_clock_ns,
                    self._t_start,
                    w_c0,
                    w_c1,
                    w_m,
                    time.time_ns(),
                    int(res.lp_count),
                )
            if full is not None:
                self.out.wfs.publish(full)
            t_p = time.perf_counter()
            status = Status.INPUT_CLAMPED if (ok and clamped) else res.status
            lat = time.monotonic() - item.recv_mono
            self.stats.on_answer(status, computed=True, latency_s=lat, compute_s=cyc.timings.get("total"))
            self._secondary(out, stamp, cfg, ok)
            t_mk = time.perf_counter()
            if not ok:
                self.log.warning(f"cycle {stamp}: {res.status} {res.detail}", throttle_duration_sec=5.0)
            st = self.stats.on_stage
            st("input", t_c0 - t_in)
            st("message", t_m - t_c1)
            st("publish", t_p - t_m)
            st("marker", t_mk - t_p)
            st("overhead", (t_mk - t_in) - (t_c1 - t_c0))
            self._to_sink(cyc, stamp, cfg, CycleInfo(status, d.reason, lat), frame.to_model(cfg.jrf_direction))
        except Exception as exc:  # noqa: BLE001 - one answer even when something unexpected happens
            self.log.error(f"cycle {stamp}: {type(exc).__name__}: {exc}")
            if not answered:
                try:
                    text = f"{type(exc).__name__}: {exc}"
                    self._status(stamp, Status.INTERNAL_ERROR, text, cfg, item, clear_marker=True)
                except Exception:  # noqa: BLE001 - already failing: the error is logged above
                    pass

    def _force(self, stamp: int, cfg: RuntimeConfig, res, frame: OutputFrame):
        """``(ForceAnalysis or None, reason)`` of the hand wrench matched to this cycle's joint state,
        in the thorax frame: a wrench in the thorax frame is used as is, one in ``base_frame`` is
        rotated by this joint state's thorax pose."""
        if self.wrenches is None or self.analyzer is None:
            return None, ""
        t0 = time.perf_counter()
        try:
            frames = {cfg.thorax_frame_id or cfg.frame_id: np.eye(3)}
            if cfg.base_frame and frame.thorax is not None:
                frames[cfg.base_frame] = frame.thorax.R.T  # F_thorax = R^T F_base
            match = self.wrenches.match(stamp, cfg.wrench_tolerance_s, frames, cfg.future_tolerance_s)
            if not match.ok:
                self.stats.count("force_not_matched")
                return None, match.reason
            fa = self.analyzer.analyse(res, match.force)
            self.stats.count(f"force_{fa.status}")
            return fa, ""
        except Exception as exc:  # noqa: BLE001 - NaN force fields with the reason, never a lost answer
            self.analyzer.reset()
            self.stats.count("force_error")
            return None, f"force analysis failed: {type(exc).__name__}: {exc}"
        finally:
            self.stats.on_stage("force", time.perf_counter() - t0)

    def _secondary(self, cyc, stamp: int, cfg: RuntimeConfig, ok: bool) -> None:
        """Marker and GH JRF: only built when someone listens."""
        if self.out.marker.get_subscription_count():
            self.out.marker.publish(
                polytope_marker(cyc, stamp, frame_id=cfg.frame_id, scale_m_per_n=cfg.marker_scale)
                if ok
                else delete_marker(stamp, frame_id=cfg.frame_id)
            )
        if ok and self.out.jrf.get_subscription_count():
            j = jrf_vector(cyc, stamp, cfg.jrf_direction, frame_id=cfg.frame_id)
            if j is not None:
                self.out.jrf.publish(j)

    def _to_sink(self, cyc, stamp: int, cfg: RuntimeConfig, info: CycleInfo, jrf_direction) -> None:
        """After the answer: the optional unconstrained polytope (computed here, on the worker
        thread), then the finished results (thorax frame) to the rerun thread (which never waits on us)."""
        if self.rerun is None:
            return
        free = None
        if self.free_engine is not None:
            t0 = time.perf_counter()
            try:
                free = self.free_engine.compute(cyc.q).result
            except Exception as exc:  # noqa: BLE001 - a visualisation extra: logged, never an answer
                self.free_engine.reset()
                self.stats.count("unconstrained_failed")
                self.log.error(f"unconstrained polytope: {type(exc).__name__}: {exc}", throttle_duration_sec=10.0)
            self.stats.on_stage("unconstrained", time.perf_counter() - t0)
        self.rerun.submit(
            stamp * 1e-9,
            cyc,
            unconstrained=free,
            scale_m_per_n=cfg.marker_scale,
            jrf_direction=jrf_direction,
            info=info,
        )
