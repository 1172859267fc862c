#!/usr/bin/env python3
"""The node end to end: player process -> ``wfs_node`` process -> consumer process, over DDS.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_node.py
        [--recording real_motion paper_postures smooth_reach PATH] [--model myoarm surrogate:PATH.osim]
        [--wfs] [--best-effort] [--max-samples N] [--json out/bench_node.json] [--domain-id 25]

For each recording (bundled ``paper_postures``, the real-motion set and a slow smooth reach
P1 -> P2 -> P3 by default; a path for any other JointState recording) and each model
(``--model``: ``myoarm`` by default; ``surrogate:PATH.osim`` for an OpenSim model's fitted
surrogate, built beforehand with ``wfs surrogate build``; several run one after the other):

* the node (``python -m wfs_ros.ros.node`` with config/wfs.yaml and ``stage_trace``) is started
  and its start-up time taken (launch -> its ``~/capacity`` publisher matched by the consumer);
* the consumer (this script with ``--consumer``, its own process) subscribes ``~/capacity``
  with the default QoS a user writes (reliable, keep-last, depth 10; ``--consumer-depth``),
  optionally ``~/wfs`` (``--wfs``), takes the serialised bytes (their size) and deserialises
  them, and stamps every arrival with the wall clock;
* the player (``wfs_ros.apps.playback.player --restamp``: current stamps, recorded 100 Hz
  intervals; ``--best-effort`` for a best-effort publisher) starts once the node's input is
  matched;
* then the node is stopped (SIGINT) and writes its stage trace.

Figures (printed, and written as JSON): share of inputs whose answer has exact capacities; per
stage p50/p99/max — *receive* (input stamp -> DDS reception), *callback* (-> the node's
callback), *queue* (callback -> cycle start), *capacities* (stage 1), *build* (the message),
*publish* (the ``publish`` call), *deliver* (publish -> consumer callback); *end-to-end* on
``~/capacity`` (input stamp -> answer in the consumer) for computed answers and for all, and its
part that is not stage 1; the polytope (stage 2, from the node's stage trace): the share of
input stamps whose polytope was final within 12 ms of the stamp, cut, or preempted; answers lost
(stamps sent but never received) and duplicated; message sizes; node RSS; the named capacities
of up to ``--check`` answers against a cold LP at the same posture (exact within ``tol``); and the
core for the same inputs in this process afterwards (stage 1 and the polytope on exactly the
postures the node computed, in the same order, warm, back to back), with the ratio node stage 1 /
core stage 1.  Every process uses its own ``ROS_DOMAIN_ID``
(``--domain-id``), localhost discovery and the loopback DDS profile; waits are on matched
endpoints (no fixed sleeps).  The machine is usually shared: compare ratios of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from common import load_average, load_line, machine_info, pct, percentiles, smooth_reach, write_json

REPO = Path(__file__).resolve().parents[2]
INPUT_TOPIC = "/joint_states"  # the node's relative input topic (config/wfs.yaml), root namespace
CAPACITY_TOPIC = "/wfs_node/capacity"
WFS_TOPIC = "/wfs_node/wfs"
GEOMETRY = (0, 1, 5)  # STATUS_OK, STATUS_ITERATION_CAP, STATUS_INPUT_CLAMPED
POLYTOPE_DEADLINE_MS = 12.0  # a polytope counts as on time within this long of its input stamp


def dist_ms(ns) -> dict:
    ms = np.asarray(ns, dtype=float) * 1e-6
    ms = ms[np.isfinite(ms)]
    return {"n": int(ms.size), "p50": pct(ms, 50), "p99": pct(ms, 99), "max": float(np.max(ms)) if ms.size else None}


# -- consumer process -------------------------------------------------------------------------------
def consumer(args) -> int:
    """Subscribes the answers; prints ``ready`` once matched with the node (its publishers and one
    diagnostics message), then records until stdin says ``expect N`` and N stamps have arrived
    (or ``--drain-timeout`` passed); writes ``--out`` (.npz)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import deserialize_message
    from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet

    rclpy.init()
    node = rclpy.create_node("bench_consumer")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=args.consumer_depth, reliability=ReliabilityPolicy.RELIABLE)
    rows: list[tuple] = []  # (stamp, status, recv_ns, size, compute_time_ns, exact, polytope_stamp)
    named: list = []  # the named capacities of each row
    wfs_rows: list[tuple] = []
    diag = [0]

    def on_cap(raw):
        t = time.time_ns()
        m = deserialize_message(raw, WrenchCapacity)
        s = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        ct = m.compute_time
        ps = m.polytope_stamp.sec * 1_000_000_000 + m.polytope_stamp.nanosec
        rows.append((s, m.status, t, len(raw), int(ct * 1e9) if ct == ct else -1, int(m.capacities_exact), ps))
        named.append(np.asarray(m.named_capacities, float))

    def on_wfs(raw):
        t = time.time_ns()
        m = deserialize_message(raw, WrenchFeasibleSet)
        tr = m.tolerance_reached
        row = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.status, t, len(raw), 0, 0, 0)
        wfs_rows.append(row[:4] + (int(tr * 1e6) if tr == tr else -1,) + row[5:])

    def on_diag(_m):
        diag[0] += 1

    sub = node.create_subscription(WrenchCapacity, CAPACITY_TOPIC, on_cap, qos, raw=True)
    subs = [sub]
    if args.wfs:
        subs.append(node.create_subscription(WrenchFeasibleSet, WFS_TOPIC, on_wfs, qos, raw=True))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    expect = [None]

    def read_stdin():
        for line in sys.stdin:
            if line.startswith("expect"):
                expect[0] = int(line.split()[1])
        if expect[0] is None:
            expect[0] = -1  # stdin closed: stop

    threading.Thread(target=read_stdin, daemon=True).start()
    t_end = time.monotonic() + 180.0
    while not (all(s.get_publisher_count() >= 1 for s in subs) and diag[0] >= 1):
        ex.spin_once(timeout_sec=0.05)
        if time.monotonic() > t_end:
            print("timeout", flush=True)
            return 3
    print("ready", flush=True)
    deadline = None
    while True:
        ex.spin_once(timeout_sec=0.05)
        if expect[0] is not None:
            if deadline is None:
                deadline = time.monotonic() + args.drain_timeout
            if expect[0] < 0 or len({r[0] for r in rows}) >= expect[0] or time.monotonic() > deadline:
                break
    np.savez(
        args.out,
        cap=np.array(rows, dtype=np.int64).reshape(-1, 7),
        named=np.array(named, dtype=float).reshape(-1, 6),
        wfs=np.array(wfs_rows, dtype=np.int64).reshape(-1, 7),
    )
    print("done", flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# -- orchestration --------------------------------------------------------------------------------
def _env(domain: int, tmp: Path) -> dict:
    from wfs_ros.ros.dds import loopback_env

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return loopback_env(env, tmp)


def _readline(proc, want: str, timeout: float, node=None, log_path: Path | None = None) -> None:
    """Wait for the line ``want`` from ``proc``; give up at once if ``node`` exits meanwhile."""
    box: list[str] = []

    def rd():
        while True:
            line = proc.stdout.readline()
            if not line or line.strip() in (want, "timeout"):
                box.append(line.strip())
                return

    t = threading.Thread(target=rd, daemon=True)
    t.start()
    deadline = time.monotonic() + timeout
    while t.is_alive() and time.monotonic() < deadline:
        t.join(0.2)
        if node is not None and node.poll() is not None:
            tail = log_path.read_text()[-1500:] if log_path is not None and log_path.is_file() else ""
            raise RuntimeError(f"the node exited with code {node.returncode} before the consumer was ready:\n{tail}")
    if not box or box[0] != want:
        raise RuntimeError(f"consumer did not say {want!r} within {timeout:g} s ({box})")


def model_node_args(spec: str) -> list[str]:
    """Node parameters of a model spec: ``myoarm``, ``PATH.osim`` or ``surrogate:PATH.osim``."""
    if spec == "myoarm":
        return ["model:=myoarm"]
    if spec.startswith("surrogate:"):
        return [f"model:={Path(spec.split(':', 1)[1]).resolve()}", "model_surrogate:=true"]
    return [f"model:={Path(spec).resolve()}"]


def run_one(args, name: str, tmp: Path, model: str = "myoarm") -> dict:
    import psutil

    from wfs_ros.bags import BUNDLED_RECORDING
    from wfs_ros.bags.bag import read_joint_states

    bag = recording_bag(name, tmp, BUNDLED_RECORDING.parent)
    name = bag.name
    recs = read_joint_states(bag)
    n_total = len(recs)
    if args.max_samples and args.max_samples < n_total:
        # a cut of the bag for the player: the first N samples
        cut = tmp / f"{name}_cut"
        bag = cut if cut.exists() else _cut_bag(bag, args.max_samples, cut)
        recs = recs[: args.max_samples]
    Q = np.array([r.positions for r in recs])
    offs = np.array([r.stamp_ns for r in recs], dtype=np.int64)
    offs -= offs[0]
    env = _env(args.domain_id, tmp)
    tag = f"{name}_{''.join(c if c.isalnum() else '_' for c in Path(model).name)}"
    trace = tmp / f"{tag}_trace.npz"
    cons_out = tmp / f"{tag}_consumer.npz"
    node_cmd = [
        sys.executable,
        "-m",
        "wfs_ros.ros.node",
        "--ros-args",
        "--params-file",
        str(REPO / "config" / "wfs.yaml"),
        "-p",
        f"stage_trace:={trace}",
    ]
    for a in [*model_node_args(model), *args.node_arg]:
        node_cmd += ["-p", a]
    log_path = tmp / f"{tag}_node.log"
    t_launch = time.monotonic()
    with open(log_path, "w") as log:
        node = subprocess.Popen(node_cmd, env=env, cwd=str(REPO), stdout=log, stderr=subprocess.STDOUT)
    ccmd = [
        sys.executable,
        __file__,
        "--consumer",
        "--out",
        str(cons_out),
        "--consumer-depth",
        str(args.consumer_depth),
    ]
    if args.wfs:
        ccmd.append("--wfs")
    cons = subprocess.Popen(ccmd, env=env, cwd=str(REPO), stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    player = None
    rss: list[float] = []
    try:
        _readline(cons, "ready", 180.0, node, log_path)
        startup_s = time.monotonic() - t_launch
        pnode = psutil.Process(node.pid)
        pcmd = [
            sys.executable,
            "-m",
            "wfs_ros.apps.playback.player",
            str(bag),
            "--topic",
            INPUT_TOPIC,
            "--rate",
            "1",
            "--restamp",
            "--wait-subscribers",
            "1",
            "--wait-timeout",
            "60",
            "--json",
        ]
        if args.best_effort:
            pcmd.append("--best-effort")
        player = subprocess.Popen(
            pcmd, env=env, cwd=str(REPO), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        while player.poll() is None:
            rss.append(pnode.memory_info().rss / 1e6)
            time.sleep(0.5)
        out, err = player.communicate()
        try:
            play = json.loads(out.strip().splitlines()[-1])
        except (IndexError, ValueError):
            raise RuntimeError(f"player exited with {player.returncode}: {out[-500:]} {err[-1500:]}") from None
        print(f"  player: {play.get('sent')} sent in {play.get('duration_s', float('nan')):.1f} s", flush=True)
        cons.stdin.write(f"expect {play['sent']}\n")
        cons.stdin.flush()
        cons.wait(args.drain_timeout + 30)
        rss.append(pnode.memory_info().rss / 1e6)
    finally:
        if player is not None and player.poll() is None:
            player.kill()
        if cons.poll() is None:
            cons.kill()
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(30)
            except subprocess.TimeoutExpired:
                node.kill()
    tr = np.load(trace)
    cols = [str(c) for c in tr["columns"]]
    T = {c: tr["rows"][:, i] for i, c in enumerate(cols)}
    C = np.load(cons_out)
    cap, wfs = C["cap"], C["wfs"]
    r = analyse(args, name, play, T, cap, C["named"], wfs, Q, offs, startup_s, rss, log_path, n_total, model)
    r["model"] = model
    return r


def recording_bag(name: str, tmp: Path, bundled: Path) -> Path:
    """The bag of a recording name: a bundled one, ``smooth_reach`` (written here at 100 Hz) or a path."""
    if name == "smooth_reach":
        from wfs_ros.bags.bag import write_joint_states
        from wfs_ros.conventions import COORDINATES

        out = tmp / "smooth_reach"
        if not out.exists():
            Q = smooth_reach()
            t0 = 1_700_000_000_000_000_000
            rows = [(t0 + k * 10_000_000, COORDINATES, q) for k, q in enumerate(Q)]
            write_joint_states(out, [_record(s, n, q) for s, n, q in rows])
        return out
    if (bundled / name).is_dir():
        return bundled / name
    return Path(name)


def _record(stamp: int, names, q):
    from wfs_ros.bags.bag import JointStateRecord

    return JointStateRecord(stamp, stamp, tuple(names), np.asarray(q, float), np.zeros(len(q)))


def _cut_bag(bag: Path, n: int, out: Path) -> Path:
    """The first ``n`` JointState messages of ``bag`` as a bag of their own (rosbags writer)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as r, Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        conn = [c for c in r.connections if c.msgtype == "sensor_msgs/msg/JointState"][0]
        wc = w.add_connection(conn.topic, conn.msgtype, typestore=ts)
        for k, (_c, t, raw) in enumerate(r.messages(connections=[conn])):
            if k >= n:
                break
            w.write(wc, t, raw)
    return out


def analyse(args, name, play, T, cap, named, wfs, Q, offs, startup_s, rss, log_path, n_total, model="myoarm") -> dict:
    sent = int(play["sent"])
    stamps_c = cap[:, 0]
    uniq, counts = np.unique(stamps_c, return_counts=True)
    t0_stamp = int(T["stamp"].min()) if len(T["stamp"]) else 0
    # every sent stamp: t0 + recorded offset (the player's restamp keeps the recorded intervals)
    sent_stamps = t0_stamp + offs[:sent]
    lost = int(np.sum(~np.isin(sent_stamps, uniq)))
    dup = int(np.sum(counts > 1))
    comp = T["computed"] == 1
    recv_by = dict(zip(cap[:, 0].tolist(), cap[:, 2].tolist()))
    pub = T["published"]
    deliver = np.array([recv_by.get(s, -1) for s in T["stamp"].tolist()], dtype=np.int64)
    ok = deliver > 0
    dds = T["dds"] > 0
    stages = {
        # input stamp (the player's clock at the send) -> DDS reception in the node
        "receive": dist_ms((T["dds"] - T["stamp"])[dds]),
        # DDS reception -> the node's callback (waits for the cycle in progress)
        "callback": dist_ms((T["recv"] - T["dds"])[dds]),
        # callback -> start of the cycle that answers it
        "queue": dist_ms((T["start"] - T["recv"])[comp]),
        "capacities": dist_ms((T["c1"] - T["c0"])[comp]),
        "build": dist_ms((T["built"] - T["c1"])[comp]),
        "publish": dist_ms((pub - T["built"])[comp]),  # the publish call
        # publish call -> consumer callback (the consumer may get it before the call returns)
        "deliver": dist_ms((deliver - T["built"])[ok & comp]),
        "deliver_all": dist_ms((deliver - np.where(comp, T["built"], pub))[ok]),
    }
    geo = np.isin(cap[:, 1], GEOMETRY)
    exact = geo & (cap[:, 5] == 1)
    # the part of the computed answers' end to end that is not stage 1
    c_by = dict(zip(T["stamp"][comp].tolist(), (T["c1"] - T["c0"])[comp].tolist()))
    e2e_c = cap[geo, 2] - cap[geo, 0]
    not_compute = e2e_c - np.array([c_by.get(s, np.nan) for s in cap[geo, 0].tolist()], dtype=float)
    e2e = {
        "computed": dist_ms(e2e_c),
        "all": dist_ms(cap[:, 2] - cap[:, 0]),
        "computed_minus_stage1": dist_ms(not_compute),
    }
    # the polytope of each computed stamp (the node's trace): final and on time, cut, preempted
    pst = T.get("polytope_status", np.full(len(T["stamp"]), -1))
    pdone = T.get("polytope_done", np.zeros(len(T["stamp"]), np.int64))
    has_p = comp & (pdone > 0)
    p_lat = (pdone - T["stamp"])[has_p] * 1e-6
    final_on_time = int(np.sum((pst[has_p] == 0) & (p_lat <= POLYTOPE_DEADLINE_MS)))
    polytope = {
        "stamps": int(has_p.sum()),
        "final": int(np.sum(pst[has_p] == 0)),
        "budget_cut": int(np.sum(pst[has_p] == 1)),
        "preempted": int(np.sum(pst[has_p] == 2)),
        "final_within_12ms": final_on_time,
        "share_final_within_12ms_of_sent": final_on_time / max(sent, 1),
        "stamp_to_done_ms": dist_ms((pdone - T["stamp"])[has_p]),
        "lps": {"p50": pct(T["polytope_lps"][has_p], 50), "p99": pct(T["polytope_lps"][has_p], 99)}
        if "polytope_lps" in T
        else None,
    }
    if len(wfs):
        wgeo = np.isin(wfs[:, 1], GEOMETRY)
        wfinal = wgeo & (wfs[:, 1] != 1)
        polytope["wfs_answers"] = int(len(wfs))
        polytope["wfs_final_within_12ms"] = int(
            np.sum(wfinal & ((wfs[:, 2] - wfs[:, 0]) * 1e-6 <= POLYTOPE_DEADLINE_MS))
        )
        polytope["wfs_stamp_to_receipt_ms"] = dist_ms(wfs[wgeo, 2] - wfs[wgeo, 0])
    statuses = {int(k): int(v) for k, v in zip(*np.unique(T["status"], return_counts=True))}
    # the first computed answer after each superseded run: how late
    order = np.argsort(T["stamp"])
    st_sorted, comp_sorted = T["stamp"][order], comp[order]
    after_sup = [i for i in range(1, len(order)) if comp_sorted[i] and not comp_sorted[i - 1]]
    late_after = [(recv_by.get(int(st_sorted[i]), 0) - int(st_sorted[i])) * 1e-6 for i in after_sup]
    # the core on the postures the node computed, same order, warm, back to back, in this process
    idx = np.searchsorted(offs[:sent], T["stamp"][comp] - t0_stamp)
    idx = np.clip(idx, 0, len(Q) - 1)
    opts = node_options(args.node_arg)
    core = core_on(Q[idx], opts, model)
    # the named capacities of computed answers against a cold LP at the same (clamped) posture
    check = exactness(cap, named, Q, offs, t0_stamp, opts, model, args.check)
    node_ct = (T["c1"] - T["c0"])[comp] * 1e-9
    ratio = node_ct / np.maximum(core["stage1_s"], 1e-6)
    sizes = cap[:, 3]
    out = {
        "recording": name,
        "samples_in_recording": n_total,
        "sent": sent,
        "player": {k: play.get(k) for k in ("duration_s", "lateness_us")},
        "startup_s": startup_s,
        "answers_received": int(len(cap)),
        "answered_stamps": int(len(uniq)),
        "lost": lost,
        "duplicated": dup,
        "computed": int(comp.sum()),
        "share_computed": float(comp.sum() / max(sent, 1)),
        "share_exact_of_sent": float(np.sum(exact) / max(sent, 1)),
        "exactness_check": check,
        "statuses": statuses,
        "stages_ms": stages,
        "end_to_end_ms": e2e,
        "polytope": polytope,
        "first_after_superseded_ms": {
            "n": len(late_after),
            "p50": pct(late_after, 50),
            "max": max(late_after) if late_after else None,
        },
        "stage1_lps": {"p50": pct(T["lps"][comp], 50)},
        "capacity_bytes": {
            "computed_p50": pct(sizes[geo], 50),
            "computed_max": float(sizes[geo].max()) if geo.any() else None,
            "status_only": pct(sizes[~geo], 50),
        },
        "wfs_bytes": {"p50": pct(wfs[:, 3], 50), "max": float(wfs[:, 3].max()) if len(wfs) else None},
        "wfs_answers": int(len(wfs)),
        "node_rss_mb": {"max": max(rss) if rss else None, "end": rss[-1] if rss else None},
        "core_same_inputs_ms": {
            "stage1": percentiles(core["stage1_s"], scale=1e3),
            "polytope": percentiles(core["polytope_s"], scale=1e3),
        },
        "node_stage1_ms": percentiles(node_ct, scale=1e3),
        "ratio_node_over_core_stage1": {
            "p50_of_ratios": pct(ratio, 50),
            "p50s": pct(node_ct, 50) / pct(core["stage1_s"], 50),
        },
        "core_options": {
            "tol": opts.tol,
            "constraints": opts.constraints,
            "time_budget": getattr(opts, "time_budget", 0.0),
        },
        "node_log": str(log_path),
    }
    return out


def exactness(cap, named, Q, offs, t0_stamp, opts, model: str, n_check: int) -> dict:
    """Up to ``n_check`` computed answers (evenly spread): their named capacities against cold
    LPs at the same posture, clamped into the model's ranges as the node does."""
    from wfs_ros.conventions import NAMED_DIRECTIONS
    from wfs_ros.core.exact import ray_lp
    from wfs_ros.core.problem import build_lp
    from wfs_ros.models import load_model

    geo = np.flatnonzero(np.isin(cap[:, 1], GEOMETRY) & (cap[:, 5] == 1))
    if not len(geo) or n_check <= 0:
        return {"checked": 0}
    pick = geo[np.unique(np.linspace(0, len(geo) - 1, min(n_check, len(geo))).astype(int))]
    m = load_model(model)
    U = list(NAMED_DIRECTIONS.values())
    errs = []
    for i in pick:
        k = int(np.clip(np.searchsorted(offs, cap[i, 0] - t0_stamp), 0, len(Q) - 1))
        q = np.clip(Q[k], m.ranges[:, 0], m.ranges[:, 1])
        lp = build_lp(m.state(q), opts)
        cold = np.array([ray_lp(lp, u)[0] for u in U])
        errs.append(float(np.max(np.abs(cold - named[i]))))
    e = np.array(errs)
    return {
        "checked": int(len(e)),
        "within_tol": int(np.sum(e <= opts.tol)),
        "err_p50_n": pct(e, 50),
        "err_max_n": float(e.max()),
    }


def node_options(node_args):
    """The WFSOptions the node runs with: config/wfs.yaml, then the ``--node-arg`` overrides."""
    import yaml

    from wfs_ros.ros import param_table

    v = {p.name: p.default for p in param_table.PARAMETERS}
    v.update(yaml.safe_load((REPO / "config" / "wfs.yaml").read_text())["/**"]["ros__parameters"])
    for a in node_args:
        name, raw = a.split(":=", 1)
        if name in v:
            v[name] = yaml.safe_load(raw)
    return param_table.build_runtime_config(v).options


def core_on(Q, options, model: str = "myoarm") -> dict:
    from wfs_ros import limit_blas_threads
    from wfs_ros.core.engine import CapacityEngine
    from wfs_ros.models import load_model

    limit_blas_threads()
    eng = CapacityEngine(load_model(model), options, warm=True)
    # the node clamps postures outside the model's ranges (out_of_range: clamp, config/wfs.yaml)
    Q = np.clip(Q, eng.model.ranges[:, 0], eng.model.ranges[:, 1])
    eng.compute(Q[0])  # JIT and one cold cycle, as the node does before answering
    eng.reset()
    s1, s2 = np.zeros(len(Q)), np.zeros(len(Q))
    for i, q in enumerate(Q):
        cyc = eng.capacities(q)
        eng.refine(cyc)
        s1[i], s2[i] = cyc.timings["stage1"], cyc.timings["ichm"]
    return {"stage1_s": s1, "polytope_s": s2}


def report(r: dict) -> str:
    s = r["stages_ms"]
    ex = r["exactness_check"]
    lines = [
        f"== {r.get('model', 'myoarm')} / {r['recording']}: {r['sent']} inputs at 100 Hz, computed {r['computed']} "
        f"({100 * r['share_computed']:.1f} %), exact capacities {100 * r['share_exact_of_sent']:.1f} % of inputs; "
        f"lost {r['lost']}, duplicated {r['duplicated']}; start-up {r['startup_s']:.2f} s; node RSS max "
        f"{r['node_rss_mb']['max']:.0f} MB",
        f"  exactness: {ex.get('within_tol', 0)}/{ex['checked']} checked answers within tol of a cold LP "
        f"(err p50 {ex.get('err_p50_n', float('nan')):.2g} N, max {ex.get('err_max_n', float('nan')):.2g} N)",
        f"  {'stage':12s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}",
    ]
    for k, v in s.items():
        lines.append(f"  {k:12s} {v['p50']:8.2f} {v['p99']:8.2f} {(v['max'] or float('nan')):8.2f}")
    for k, v in r["end_to_end_ms"].items():
        lines.append(f"  e2e {k:22s} {v['p50']:8.2f} {v['p99']:8.2f} {(v['max'] or float('nan')):8.2f}")
    p = r["polytope"]
    d = p["stamp_to_done_ms"]
    lines.append(
        f"  polytope: {p['stamps']} stamps, final {p['final']}, cut by budget {p['budget_cut']}, preempted "
        f"{p['preempted']}; final within 12 ms {p['final_within_12ms']} ({100 * p['share_final_within_12ms_of_sent']:.1f} % "
        f"of inputs); stamp -> done p50/p99/max {d['p50']:.1f}/{d['p99']:.1f}/{d['max'] or float('nan'):.1f} ms"
    )
    f = r["first_after_superseded_ms"]
    lines.append(f"  first computed answer after superseded inputs: n {f['n']}, p50 {f['p50']:.1f} ms, max {f['max']}")
    c, nc, rr = r["core_same_inputs_ms"], r["node_stage1_ms"], r["ratio_node_over_core_stage1"]
    lines.append(
        f"  stage 1 node p50/p99/max {nc['p50']:.2f}/{nc['p99']:.2f}/{nc['max']:.2f} ms, core on the same inputs "
        f"{c['stage1']['p50']:.2f}/{c['stage1']['p99']:.2f} ms (ratio p50s {rr['p50s']:.2f}); core polytope "
        f"p50/p99 {c['polytope']['p50']:.2f}/{c['polytope']['p99']:.2f} ms"
    )
    lines.append(
        f"  capacity bytes computed p50 {r['capacity_bytes']['computed_p50']:.0f} max "
        f"{r['capacity_bytes']['computed_max']}, status-only {r['capacity_bytes']['status_only']:.0f}; "
        f"wfs answers {r['wfs_answers']} p50 {r['wfs_bytes']['p50']:.0f} B"
    )
    lines.append(f"  statuses {r['statuses']}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--recording",
        nargs="+",
        default=["paper_postures", "real_motion", "smooth_reach"],
        help="bundled recording names, smooth_reach, or paths of JointState recordings",
    )
    ap.add_argument("--check", type=int, default=300, help="answers checked against cold LPs per run")
    ap.add_argument("--wfs", action="store_true", help="the consumer also subscribes ~/wfs")
    ap.add_argument("--best-effort", action="store_true", help="best-effort JointState publisher")
    ap.add_argument("--consumer-depth", type=int, default=10)
    ap.add_argument("--max-samples", type=int, default=0, help="play only the first N samples (0 = all)")
    ap.add_argument("--node-arg", action="append", default=[], metavar="NAME:=VALUE")
    ap.add_argument(
        "--model",
        nargs="+",
        default=["myoarm"],
        help="model specs run one after the other on each recording: myoarm, PATH.osim or surrogate:PATH.osim "
        "(build the surrogate first: wfs surrogate build PATH.osim)",
    )
    ap.add_argument("--domain-id", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "25")))
    ap.add_argument("--drain-timeout", type=float, default=10.0)
    ap.add_argument("--json", type=Path, default=REPO / "out" / "bench_node.json")
    ap.add_argument("--consumer", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.consumer:
        return consumer(args)
    tmp = Path(tempfile.mkdtemp(prefix="wfs_bench_node_"))
    load0 = load_average()
    results = {
        "machine": machine_info(load0),
        "options": {k: v for k, v in vars(args).items() if k not in ("consumer", "out", "json")},
        "runs": [],
    }
    for name in args.recording:
        for model in args.model:
            r = run_one(args, name, tmp, model)
            print(report(r), flush=True)
            results["runs"].append(r)
    results["machine"] = machine_info(load0)
    write_json(args.json, results)
    print(load_line(results["machine"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
