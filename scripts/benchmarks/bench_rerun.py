#!/usr/bin/env python3
"""What rerun logging costs the node's cycle thread.  Prints a table, writes JSON.

Runs the node's cycle the way its worker does (warm-started engine on the bundled recording's
postures, then ``RerunWorker.submit`` of the finished cycle) in alternating blocks with the
rerun sink off and on (``file:`` sink, the logging on its own thread), side by side in one
process, with the node's GIL switch interval.  Measured per cycle: the computation (``engine.compute``), the time the worker spends
in ``submit`` and, on the rerun thread, the time ``log_cycle`` takes.  ``--period-ms`` paces
the cycles like the recording's 100 Hz input (the worker waits for the next input between
cycles, as in the node); ``--period-ms 0`` runs them back to back, the worst case for the GIL
the two threads share.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_rerun.py [--json out/bench_rerun.json]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.bags import bundled_recording
from wfs_ros.bags.bag import read_joint_states
from wfs_ros.conventions import TOL
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.problem import WFSOptions
from wfs_ros.models import load_model
from wfs_ros.sinks.rerun_sink import CycleInfo, RerunSink
from wfs_ros.sinks.rerun_worker import RerunWorker

from common import machine_info, pct, write_json


def run_block(eng, Q, worker, period_s):
    comp, sub = [], []
    t_next = time.perf_counter()
    for k, q in enumerate(Q):
        if period_s > 0:
            t_next += period_s
        t0 = time.perf_counter()
        c = eng.compute(q)
        t1 = time.perf_counter()
        if worker is not None:
            worker.submit(1.75e9 + 0.01 * k, c, info=CycleInfo(None, "", t1 - t0))
        t2 = time.perf_counter()
        comp.append(t1 - t0)
        sub.append(t2 - t1)
        if period_s > 0:
            while time.perf_counter() < t_next:
                time.sleep(max(0.0, min(t_next - time.perf_counter(), 0.002)))
    return comp, sub


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=3, help="blocks per mode (alternating off/on)")
    ap.add_argument("--cycles", type=int, default=500, help="cycles per block")
    ap.add_argument("--period-ms", type=float, default=10.0, help="pace cycles (0 = back to back)")
    ap.add_argument("--tol", type=float, default=TOL, help="N, ICHM tolerance")
    ap.add_argument("--json", default="out/bench_rerun.json")
    args = ap.parse_args()
    limit_blas_threads()

    model = load_model("myoarm")
    Q = np.array([r.positions for r in read_joint_states(bundled_recording())])
    opts = WFSOptions(tol=args.tol)
    period = args.period_ms * 1e-3
    res = {"off": {"compute": [], "submit": []}, "on": {"compute": [], "submit": []}}
    log_times: list[float] = []
    logged = skipped = 0
    rrd_bytes = 0
    with tempfile.TemporaryDirectory() as tmp:
        for b in range(2 * args.blocks):
            mode = "off" if b % 2 == 0 else "on"
            start = (b * args.cycles) % max(1, len(Q) - args.cycles)
            block = Q[start : start + args.cycles]
            eng = CapacityEngine(model, opts)
            eng.compute(block[0])  # the block starts warm, as a running node does
            worker = None
            if mode == "on":
                path = Path(tmp) / f"b{b}.rrd"
                worker = RerunWorker(RerunSink(f"file:{path}"))
            comp, sub = run_block(eng, block, worker, period)
            if worker is not None:
                worker.close()
                log_times += list(worker.log_times)
                logged += worker.logged
                skipped += worker.skipped
                rrd_bytes += path.stat().st_size
            res[mode]["compute"] += comp
            res[mode]["submit"] += sub
            print(f"block {b + 1}/{2 * args.blocks} ({mode}): compute p50 {1e3 * pct(comp, 50):.2f} ms", flush=True)

    c_off, c_on = np.array(res["off"]["compute"]), np.array(res["on"]["compute"])
    sub_on = np.array(res["on"]["submit"])
    report = {
        "machine": machine_info(),
        "cycles_per_mode": int(len(c_on)),
        "period_ms": args.period_ms,
        "compute_off_p50_ms": 1e3 * pct(c_off, 50),
        "compute_off_p99_ms": 1e3 * pct(c_off, 99),
        "compute_on_p50_ms": 1e3 * pct(c_on, 50),
        "compute_on_p99_ms": 1e3 * pct(c_on, 99),
        "compute_ratio_p50": pct(c_on, 50) / pct(c_off, 50),
        "compute_ratio_p99": pct(c_on, 99) / pct(c_off, 99),
        "submit_p50_us": 1e6 * pct(sub_on, 50),
        "submit_p99_us": 1e6 * pct(sub_on, 99),
        "submit_max_us": 1e6 * float(sub_on.max()) if sub_on.size else float("nan"),
        "log_p50_ms": 1e3 * pct(log_times, 50),
        "log_p99_ms": 1e3 * pct(log_times, 99),
        "logged": logged,
        "skipped": skipped,
        "rrd_kb_per_cycle": rrd_bytes / 1e3 / max(logged, 1),
    }
    print()
    print(f"cycle thread, {report['cycles_per_mode']} cycles per mode, paced at {args.period_ms:g} ms:")
    print(
        f"  compute p50/p99   rerun off {report['compute_off_p50_ms']:.2f} / {report['compute_off_p99_ms']:.2f} ms,"
        f"  on {report['compute_on_p50_ms']:.2f} / {report['compute_on_p99_ms']:.2f} ms"
        f"  (ratio {report['compute_ratio_p50']:.3f} / {report['compute_ratio_p99']:.3f})"
    )
    print(
        f"  submit p50/p99/max {report['submit_p50_us']:.1f} / {report['submit_p99_us']:.1f} / "
        f"{report['submit_max_us']:.1f} us"
    )
    print(
        f"rerun thread: log_cycle p50/p99 {report['log_p50_ms']:.2f} / {report['log_p99_ms']:.2f} ms; "
        f"logged {logged}, skipped {skipped}; {report['rrd_kb_per_cycle']:.1f} kB per cycle in the .rrd"
    )
    write_json(args.json, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
