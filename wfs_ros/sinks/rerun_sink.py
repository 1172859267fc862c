"""rerun logging of the node's cycles (rerun-sdk 0.41).

Modes (the node's ``rerun`` parameter, :func:`parse_rerun_mode`):

* ``off`` - nothing (default of the node);
* ``file:PATH.rrd`` - write a recording file (default of ``wfs_demo``; what the tests use);
* ``spawn`` - start a local rerun viewer process and stream to it (opt-in);
* ``serve`` - host a rerun gRPC server for viewers to connect to (opt-in).  rerun binds it to
  **all interfaces (0.0.0.0)**, i.e. it is reachable from the network: only use it on a
  trusted network.

Every mode sends the layout of :func:`blueprint` with the recording (as its default
blueprint), so the viewer opens on it: the 3-D arm with the polytope and the GH JRF arrow
(drawn at :data:`JRF_DRAW_FACTOR` of the hand-force scale),
then plots of the capacities, joint angles, GH load, compute time, LP count, latency,
tolerance and status.  The entities, their archetypes and units are :data:`ENTITIES` (the
README's rerun table lists the same).  Positions are in the model world frame (m); forces are
drawn at ``scale`` m per N.  Time: timeline ``stamp`` (timestamp = the JointState header stamp).

Only computed cycles are logged (the node's worker submits each one after its answer is
published).  The cycles are buffered and sent as columns (``send_columns``, one call per
entity) every ``batch`` cycles or ``max_delay_s`` seconds, whichever comes first, and at
:meth:`RerunSink.close`: the Python work per cycle, which holds the GIL the node's worker needs,
is a fraction of one ``log`` call per entity and cycle (``scripts/bench_rerun.py`` measures it).  A cycle without a polytope clears the polytope / arrow entities so the viewer never
shows a stale set as current, and logs no capacities or GH values (its status says why).

:class:`RerunWorker` runs a sink on its own thread, newest-only: the node hands it each
finished cycle (and the unconstrained polytope, which the node computes) and never waits for
rerun; a cycle still pending when the next one arrives is skipped (counted).  The time the
caller spends in :meth:`RerunWorker.submit` is kept (``submit_times``).  The sink only logs:
it never calls a model or an engine.  Network: only ``spawn`` (the viewer process it starts
listens on port 9876) and ``serve`` open a listener; ``off`` and ``file:`` open none.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions import COORDINATES, NAMED_DIRECTIONS, Status

SKELETON_ORDER = ("thorax", "sc", "gh", "elbow", "wrist", "hand")
TIMELINE = "stamp"
#: the GH JRF arrow is drawn at this fraction of the hand-force scale (the JRF is several times
#: the hand force: at the same scale the arrow would dwarf the arm)
JRF_DRAW_FACTOR = 0.2
#: ``status/text``: a line when the status changes, and for the same status with another text at
#: most once per this many seconds of the stamp timeline
STATUS_TEXT_PERIOD_S = 1.0


@dataclass(frozen=True)
class Entity:
    """One logged entity: path (``<name>`` stands for each of ``names``), archetype, unit."""

    path: str
    archetype: str
    unit: str
    what: str
    names: tuple[str, ...] = ()
    optional: str = ""  # when it is logged only under a condition

    def paths(self) -> list[str]:
        if "<name>" in self.path:
            return [self.path.replace("<name>", n) for n in self.names]
        return [self.path]


ENTITIES: tuple[Entity, ...] = (
    Entity("world/skeleton/points", "Points3D", "m", "thorax, sc, gh, elbow, wrist, hand (labelled)"),
    Entity("world/skeleton/links", "LineStrips3D", "m", "the chain thorax - sc - gh - elbow - wrist - hand"),
    Entity("world/polytope", "Mesh3D", "m (hand + scale * F)", "the WFS with the node's GH constraints, at the hand"),
    Entity(
        "world/polytope_unconstrained",
        "Mesh3D",
        "m (hand + scale * F)",
        "the WFS without GH constraints",
        optional="with rerun_unconstrained",
    ),
    Entity(
        "world/gh_jrf",
        "Arrows3D",
        "m (scale / 5 * F)",
        "GH JRF F_H/S at the GH centre, of the strongest vertex (the one maximising the first output direction)",
    ),
    Entity("capacity/<name>", "Scalars", "N", "capacity along each named direction", names=tuple(NAMED_DIRECTIONS)),
    Entity("joints/<name>", "Scalars", "rad", "the posture computed (after clamping)", names=tuple(COORDINATES)),
    Entity("gh/compression", "Scalars", "N", "GH compression magnitude at the strongest vertex"),
    Entity("gh/compression_max", "Scalars", "N", "largest GH compression over the polytope's vertices"),
    Entity("gh/f_max", "Scalars", "N", "the compression limit", optional="with constraints disloc+comp"),
    Entity(
        "gh/ellipse_measure",
        "Scalars",
        "1",
        "shear/compression ellipse measure at the strongest vertex (1 = on the ellipse)",
    ),
    Entity("gh/ellipse_measure_max", "Scalars", "1", "largest ellipse measure over the polytope's vertices"),
    Entity("gh/ellipse_limit", "Scalars", "1", "the ellipse (1)", optional="with constraints disloc or disloc+comp"),
    Entity("timing/compute_ms", "Scalars", "ms", "capacity computation of the cycle"),
    Entity("timing/lp_count", "Scalars", "1", "LPs solved in the cycle"),
    Entity("timing/latency_ms", "Scalars", "ms", "input received -> answer published, in the node"),
    Entity("ichm/tolerance_reached", "Scalars", "N", "largest gap between the inner hull and the outer bound"),
    Entity("ichm/tolerance", "Scalars", "N", "the requested tolerance"),
    Entity("status/code", "Scalars", "1", "STATUS_* code of the answer (0 ok, 1 iteration cap, 5 clamped, ...)"),
    Entity("status/text", "TextLog", "", "status name and text: at a status change, else at most once a second"),
)


def entity_paths(include_optional: bool = True) -> list[str]:
    """Every logged entity path (``/``-prefixed, as rerun lists them)."""
    return ["/" + p for e in ENTITIES if include_optional or not e.optional for p in e.paths()]


def blueprint():
    """The viewer layout sent with every recording."""
    import rerun.blueprint as rrb

    arm = rrb.Spatial3DView(
        name="Arm, WFS at the hand, GH JRF (m; hand forces at marker_scale m/N, JRF at a fifth of it)",
        origin="/world",
        # from front-right, above the shoulder, towards the arm (model world: x front, y left, z up)
        eye_controls=rrb.archetypes.EyeControls3D(
            position=[1.1, -1.3, 0.5], look_target=[0.15, -0.25, -0.25], eye_up=[0.0, 0.0, 1.0]
        ),
    )
    status = rrb.TextLogView(name="Status", origin="/status/text")
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="Capacity (N)", origin="/capacity"),
        rrb.TimeSeriesView(name="Joint angles (rad)", origin="/joints"),
        rrb.TimeSeriesView(
            name="GH compression (N) vs f_max",
            origin="/gh",
            contents=["/gh/compression", "/gh/compression_max", "/gh/f_max"],
        ),
        rrb.TimeSeriesView(
            name="GH ellipse measure (1 = ellipse)",
            origin="/gh",
            contents=["/gh/ellipse_measure", "/gh/ellipse_measure_max", "/gh/ellipse_limit"],
        ),
    )
    timing = rrb.Vertical(
        rrb.TimeSeriesView(name="Compute time (ms)", origin="/timing/compute_ms"),
        rrb.TimeSeriesView(name="LP count", origin="/timing/lp_count"),
        rrb.TimeSeriesView(name="Latency (ms)", origin="/timing/latency_ms"),
        rrb.TimeSeriesView(name="ICHM tolerance (N)", origin="/ichm"),
        rrb.TimeSeriesView(name="Status code", origin="/status/code"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(arm, status, row_shares=[4, 1]), series, timing, column_shares=[2.2, 1.4, 1.0]),
        collapse_panels=False,
    )


@dataclass(frozen=True)
class RerunMode:
    kind: str  # off | file | spawn | serve
    path: str = ""


def parse_rerun_mode(spec: str) -> RerunMode:
    """``off`` | ``file:PATH.rrd`` | ``spawn`` | ``serve``; raises ValueError with the reason."""
    s = (spec or "").strip()
    if s in ("", "off", "none", "false"):
        return RerunMode("off")
    if s in ("spawn", "serve"):
        return RerunMode(s)
    if s.startswith("file:"):
        path = s[len("file:") :].strip()
        if not path.endswith(".rrd"):
            raise ValueError(f"rerun file sink needs a path ending in .rrd, got {path!r}")
        return RerunMode("file", path)
    raise ValueError(f"rerun must be 'off', 'file:PATH.rrd', 'spawn' or 'serve' (opt-in), got {spec!r}")


@dataclass(frozen=True)
class CycleInfo:
    """What the node knows about a cycle besides the result: the answer's status (``None``:
    the result's), the input layer's note (e.g. what was clamped) and the latency (s)."""

    status: str | None = None
    note: str = ""
    latency_s: float | None = None


_LEVELS = {Status.OK: "INFO", Status.ITERATION_CAP: "WARN", Status.INPUT_CLAMPED: "WARN"}


class RerunSink:
    """Logs cycles to rerun.  ``RerunSink('off')`` is a no-op sink."""

    def __init__(
        self,
        mode: str | RerunMode,
        *,
        scale_m_per_n: float = 0.001,
        jrf_direction=(1.0, 0.0, 0.0),
        application_id: str = "wfs_ros",
        recording_name: str | None = None,
        batch: int = 20,
        max_delay_s: float = 0.2,
    ):
        self.mode = mode if isinstance(mode, RerunMode) else parse_rerun_mode(mode)
        self.scale = float(scale_m_per_n)
        self.jrf_direction = np.asarray(jrf_direction, float).reshape(3)
        self.batch = max(1, int(batch))
        self.max_delay_s = float(max_delay_s)
        self.rec = None
        self.url = ""
        self.cycles = 0
        self._last_status: tuple[str, str, float] | None = None  # status, text, stamp (s) last logged
        self._series: dict[str, tuple[list[float], list[float]]] = {}  # scalar entity -> (stamps s, values)
        self._rows: dict[str, tuple[str, list[float], dict[str, list]]] = {}  # entity -> (archetype, stamps, fields)
        self._pending = 0  # cycles buffered
        self._first_pending = 0.0  # time.monotonic() of the oldest buffered cycle
        if self.mode.kind == "off":
            return
        import rerun as rr

        self._rr = rr
        self.rec = rr.RecordingStream(application_id)
        bp = blueprint()
        if self.mode.kind == "file":
            p = Path(self.mode.path)
            p.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(p), default_blueprint=bp)
        elif self.mode.kind == "spawn":
            self.rec.spawn(default_blueprint=bp)
        elif self.mode.kind == "serve":
            self.url = self.rec.serve_grpc(default_blueprint=bp)
        if recording_name:
            self.rec.send_recording_name(recording_name)
        self._log_static()

    def _log_static(self) -> None:
        rr, rec = self._rr, self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/skeleton/points", rr.Points3D.from_fields(radii=0.008), static=True)
        rec.log("world/skeleton/links", rr.LineStrips3D.from_fields(radii=0.004), static=True)
        names = {
            "gh/compression": "compression at the strongest vertex",
            "gh/compression_max": "max compression over vertices",
            "gh/f_max": "f_max",
            "gh/ellipse_measure": "ellipse measure at the strongest vertex",
            "gh/ellipse_measure_max": "max over vertices",
            "gh/ellipse_limit": "ellipse",
            "ichm/tolerance_reached": "reached",
            "ichm/tolerance": "requested",
        }
        for path, name in names.items():
            rec.log(path, rr.SeriesLines(names=name), static=True)
        for path in ("gh/f_max", "gh/ellipse_limit", "ichm/tolerance"):
            rec.log(path, rr.SeriesLines(names=names[path], colors=[(200, 30, 30)], widths=1.0), static=True)

    @property
    def enabled(self) -> bool:
        return self.rec is not None

    def _mesh(self, entity: str, hand, result, rgba) -> None:
        pos = np.asarray(hand, float) + self.scale * np.asarray(result.vertices, float)
        tri = np.asarray(result.faces, dtype=np.uint32).reshape(-1, 3)
        self._row(entity, "Mesh3D", vertex_positions=pos, triangle_indices=tri, albedo_factor=[rgba])

    def _scalar(self, path: str, value: float) -> None:
        stamps, values = self._series.setdefault(path, ([], []))
        stamps.append(self._stamp)
        values.append(float(value))

    def _row(self, entity: str, archetype: str, **fields) -> None:
        """One row of ``entity`` at the current stamp: each field a sequence of that row's items
        (``strips``: the row's line strips)."""
        _, stamps, buf = self._rows.setdefault(entity, (archetype, [], {}))
        stamps.append(self._stamp)
        for k, v in fields.items():
            buf.setdefault(k, []).append(v)

    @property
    def buffered(self) -> int:
        """Cycles logged but not sent yet."""
        return self._pending

    def flush(self) -> None:
        """Send the buffered cycles (one ``send_columns`` per entity)."""
        if self.rec is None or not self._pending:
            return
        rr, rec = self._rr, self.rec
        series, rows = self._series, self._rows
        self._series, self._rows, self._pending = {}, {}, 0
        for path, (stamps, values) in series.items():
            rec.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, timestamp=np.array(stamps, dtype=np.float64))],
                columns=rr.Scalars.columns(scalars=np.array(values, dtype=np.float64)),
            )
        for entity, (archetype, stamps, buf) in rows.items():
            arch = getattr(rr, archetype)
            cols: list = []
            for name, items in buf.items():
                if name == "strips":
                    cols += arch.columns(strips=[s for row in items for s in row]).partition([len(r) for r in items])
                elif name == "labels" or name == "albedo_factor":
                    cols += arch.columns(**{name: [x for row in items for x in row]}).partition([len(r) for r in items])
                else:
                    cols += arch.columns(**{name: np.concatenate(items)}).partition([len(r) for r in items])
            rec.send_columns(
                entity, indexes=[rr.TimeColumn(TIMELINE, timestamp=np.array(stamps, dtype=np.float64))], columns=cols
            )

    def due(self) -> bool:
        """Buffered cycles older than ``max_delay_s``."""
        return self._pending > 0 and time.monotonic() - self._first_pending >= self.max_delay_s

    def log_cycle(self, stamp_s: float, cycle, unconstrained=None, info: CycleInfo | None = None) -> None:
        """Log one computed cycle (``cycle``: wfs_ros.core.engine.Cycle; ``unconstrained``: an
        optional WFSResult without GH constraints at the same posture)."""
        if self.rec is None:
            return
        info = info or CycleInfo()
        rr, rec = self._rr, self.rec
        self._stamp = float(stamp_s)
        rec.set_time(TIMELINE, timestamp=self._stamp)
        if self._pending == 0:
            self._first_pending = time.monotonic()
        self._pending += 1
        state, res = cycle.state, cycle.result
        sk = getattr(state, "skeleton", {}) or {}
        pts = [np.asarray(sk[k], float) for k in SKELETON_ORDER if k in sk]
        labels = [k for k in SKELETON_ORDER if k in sk]
        if pts:
            P = np.array(pts)
            self._row("world/skeleton/points", "Points3D", positions=P, labels=labels)
            self._row("world/skeleton/links", "LineStrips3D", strips=[P])
        for name, v in zip(COORDINATES, np.asarray(cycle.q, float).reshape(-1)):
            self._scalar(f"joints/{name}", v)
        if res.ok:
            self._mesh("world/polytope", state.hand, res, (60, 140, 240, 150))
            self._log_gh(state, sk, res)
            for k, v in (cycle.named or {}).items():
                self._scalar(f"capacity/{k}", v)
        else:
            rec.log("world/polytope", rr.Clear(recursive=False))
            rec.log("world/gh_jrf", rr.Clear(recursive=False))
        if unconstrained is not None and getattr(unconstrained, "ok", False):
            self._mesh("world/polytope_unconstrained", state.hand, unconstrained, (150, 150, 150, 60))
        self._scalar("timing/compute_ms", 1e3 * float(cycle.timings.get("total", res.time_s)))
        self._scalar("timing/lp_count", res.lp_count)
        if info.latency_s is not None and math.isfinite(info.latency_s):
            self._scalar("timing/latency_ms", 1e3 * float(info.latency_s))
        if math.isfinite(float(res.tol_reached)):
            self._scalar("ichm/tolerance_reached", res.tol_reached)
        if math.isfinite(float(res.tol)):
            self._scalar("ichm/tolerance", res.tol)
        self._log_status(rec, rr, res, info)
        self.cycles += 1
        if self._pending >= self.batch or self.due():
            self.flush()

    def _log_gh(self, state, sk, res) -> None:
        """The GH JRF arrow and the GH load of the strongest vertex (and the worst vertex)."""
        V = np.asarray(res.vertices, float)
        if not len(V):
            return
        i = int(np.argmax(V @ self.jrf_direction))
        if len(res.jrf_world) > i:
            gh = np.asarray(getattr(state, "gh_center", sk.get("gh", np.zeros(3))), float)
            self._row(
                "world/gh_jrf",
                "Arrows3D",
                vectors=JRF_DRAW_FACTOR * self.scale * np.asarray(res.jrf_world[i], float).reshape(1, 3),
                origins=gh.reshape(1, 3),
                colors=np.array([[230, 60, 40, 255]], dtype=np.uint8),
                radii=np.array([0.004], dtype=np.float32),
            )
        if len(res.jrf_gf) > i:
            comp = np.maximum(-np.asarray(res.jrf_gf, float)[:, 0], 0.0)  # compression is negative x_GF
            self._scalar("gh/compression", comp[i])
            self._scalar("gh/compression_max", comp.max())
        ell = np.asarray(res.ellipse_ratio, float)
        if len(ell) > i:
            finite = ell[np.isfinite(ell)]
            if math.isfinite(ell[i]):
                self._scalar("gh/ellipse_measure", ell[i])
            if finite.size:
                self._scalar("gh/ellipse_measure_max", finite.max())
        opts = res.options
        constraints = str(getattr(opts, "constraints", "none"))
        if constraints == "disloc+comp":
            self._scalar("gh/f_max", opts.f_max)
        if constraints != "none":
            self._scalar("gh/ellipse_limit", 1.0)

    def _log_status(self, rec, rr, res, info: CycleInfo) -> None:
        try:
            status = Status(info.status or res.status)
        except ValueError:
            status = Status.INTERNAL_ERROR
        self._scalar("status/code", status.code)
        parts = [info.note, res.status if res.status != status.value else "", res.detail]
        text = "; ".join(x for x in parts if x)
        last = self._last_status
        # a new status at once; the same status with another text (the solver's counters change
        # every cycle) at most every STATUS_TEXT_PERIOD_S of the stamp timeline
        if (
            last is None
            or last[0] != status.value
            or (last[1] != text and self._stamp - last[2] >= STATUS_TEXT_PERIOD_S)
        ):
            self._last_status = (status.value, text, self._stamp)
            line = f"{status.value}: {text}" if text else status.value
            rec.log("status/text", rr.TextLog(line, level=_LEVELS.get(status, "ERROR")))

    def close(self) -> None:
        """Flush and close (the .rrd footer is written here)."""
        if self.rec is None:
            return
        try:
            self.flush()
            self.rec.flush()
        finally:
            self.rec.disconnect()
            self.rec = None


class RerunWorker:
    """Logs cycles to a :class:`RerunSink` on a thread of its own, newest-only (see module doc).

    ``on_error(exc)`` is called for an exception while logging (the thread keeps running)."""

    def __init__(self, sink: RerunSink, on_error=None, timing_window: int = 1000):
        self.sink = sink
        self.on_error = on_error
        self._cv = threading.Condition()
        self._job = None
        self._closed = False
        self.submitted = 0
        self.logged = 0
        self.skipped = 0
        self.errors = 0
        self.submit_times: deque[float] = deque(maxlen=timing_window)  # s, on the caller's thread
        self.log_times: deque[float] = deque(maxlen=timing_window)  # s, on the rerun thread
        self._thread = threading.Thread(target=self._run, name="wfs_rerun", daemon=True)
        self._thread.start()

    def submit(
        self,
        stamp_s: float,
        cycle,
        unconstrained=None,
        scale_m_per_n: float | None = None,
        jrf_direction=None,
        info: CycleInfo | None = None,
    ) -> None:
        """Queue one finished cycle (``unconstrained``: an optional WFSResult without GH
        constraints at the same posture); replaces a pending one, which is counted as skipped.
        Never blocks on rerun."""
        t0 = time.perf_counter()
        with self._cv:
            if self._closed:
                return
            if self._job is not None:
                self.skipped += 1
            self._job = (float(stamp_s), cycle, unconstrained, scale_m_per_n, jrf_direction, info)
            self.submitted += 1
            self._cv.notify()
            self.submit_times.append(time.perf_counter() - t0)

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._closed:
                    if not self._cv.wait(self.sink.max_delay_s) and self.sink.due():
                        break  # idle with buffered scalars: send them
                job, self._job = self._job, None
                if job is None and self._closed:
                    return  # closed and drained
            if job is None:
                self._flush()
                continue
            t0 = time.perf_counter()
            try:
                self._log(*job)
                self.logged += 1
            except Exception as exc:  # noqa: BLE001 - a sink problem never stops the node
                self.errors += 1
                if self.on_error is not None:
                    try:
                        self.on_error(exc)
                    except Exception:  # noqa: BLE001
                        pass
            with self._cv:
                self.log_times.append(time.perf_counter() - t0)

    def _flush(self) -> None:
        try:
            self.sink.flush()
        except Exception as exc:  # noqa: BLE001 - a sink problem never stops the node
            self.errors += 1
            if self.on_error is not None:
                try:
                    self.on_error(exc)
                except Exception:  # noqa: BLE001
                    pass

    def _log(self, stamp_s, cycle, unconstrained, scale, jrf_direction, info) -> None:
        if scale is not None:
            self.sink.scale = float(scale)
        if jrf_direction is not None:
            self.sink.jrf_direction = np.asarray(jrf_direction, float).reshape(3)
        self.sink.log_cycle(stamp_s, cycle, unconstrained=unconstrained, info=info)

    def timing(self) -> dict[str, float]:
        """p50 / p99 (s) of the submit time on the caller's thread and of the logging time."""

        def pct(dq, p):
            a = np.array(dq)
            return float(np.percentile(a, p)) if a.size else float("nan")

        with self._cv:
            sub, log = list(self.submit_times), list(self.log_times)
        return {
            "submit_p50_s": pct(sub, 50),
            "submit_p99_s": pct(sub, 99),
            "log_p50_s": pct(log, 50),
            "log_p99_s": pct(log, 99),
        }

    @property
    def pending(self) -> bool:
        with self._cv:
            return self._job is not None

    def close(self, timeout: float = 30.0) -> None:
        """Log the pending cycle, stop the thread, close the sink (the .rrd footer is written)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout)
        self.sink.close()
