#!/usr/bin/env python3
"""What muscle fatigue adds to the node's cycle.  Prints a table, writes JSON.

1. The 3CC-r update alone (:meth:`~wfs_ros.core.fatigue.MuscleFatigue.step`, 50 muscles) at the
   stamp spacings of 1 kHz, 100 Hz and 30 Hz inputs (one, one and two Euler sub-steps).
2. The worker's whole fatigue step (:meth:`~wfs_ros.core.fatigue.FatigueTracker.update`: loads from
   the minimum-effort tensions, the step, the group residuals, the endurance estimate) and
   :meth:`~wfs_ros.core.engine.CapacityEngine.set_residual`, on MyoArm cycles of the bundled
   recording at 100 Hz with a hand force at 30 % of the capacity along a fixed direction.
3. Stage 1 (the exact capacities) of those cycles with fatigue off and on: on, it also solves the
   six fresh named capacities (warm LPs of their own).

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_fatigue.py [--cycles 300] [--json out/bench_fatigue.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.bags import bundled_recording
from wfs_ros.bags.bag import read_joint_states
from wfs_ros.conventions import CONSTRAINTS
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.fatigue import FatigueTracker, MuscleFatigue, model_muscle_groups
from wfs_ros.core.force_analysis import ForceAnalyzer
from wfs_ros.core.problem import WFSOptions
from wfs_ros.models import load_model

from common import load_average, load_line, machine_info, percentiles, write_json

S = 1_000_000_000


def bench_step(groups, rate_hz: float, n: int) -> dict:
    f = MuscleFatigue.for_groups(groups)
    rng = np.random.default_rng(0)
    loads = rng.uniform(0.0, 0.5, (n, len(groups)))
    dt_ns = int(S / rate_hz)
    f.step(0, None)
    times = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter()
        f.step((k + 1) * dt_ns, loads[k])
        times[k] = time.perf_counter() - t0
    return percentiles(times, (50, 99), 1e3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=300, help="recording cycles at 100 Hz (parts 2 and 3)")
    ap.add_argument("--steps", type=int, default=2000, help="3CC-r steps per input rate (part 1)")
    ap.add_argument("--json", default="out/bench_fatigue.json")
    args = ap.parse_args()
    limit_blas_threads()
    load0 = load_average()

    model = load_model("myoarm")
    groups = model_muscle_groups(model)
    out: dict = {"muscles": len(groups), "step_ms": {}}
    for hz in (1000.0, 100.0, 30.0):
        out["step_ms"][f"{hz:g} Hz"] = bench_step(groups, hz, args.steps)

    Q = np.array([r.positions for r in read_joint_states(bundled_recording())])[: args.cycles]
    opts = WFSOptions(constraints=CONSTRAINTS)
    u = np.array([1.0, 0.0, 0.3]) / np.linalg.norm([1.0, 0.0, 0.3])
    warm = CapacityEngine(model, opts)  # compiles and caches the kernels before anything is timed
    for q in Q[:50]:
        warm.capacities(q, extra={"force": u})
    # the two engines take turns on every posture (the shared machine's load hits both alike)
    engines = {"off": CapacityEngine(model, opts), "on": CapacityEngine(model, opts)}
    analysers = {k: ForceAnalyzer() for k in engines}
    tr = FatigueTracker(groups)
    F = 0.3 * engines["off"].capacities(Q[0], extra={"force": u}).extra["force"] * u
    s1: dict[str, list] = {k: [] for k in engines}
    upd = []
    for k, q in enumerate(Q):
        for name, eng in engines.items():
            cyc = eng.capacities(q, extra={"force": F})
            s1[name].append(cyc.timings["stage1"])
            cyc.force = analysers[name].analyse_at(cyc.lp, F, cyc.extra["force"], opts)
            if name == "on":
                t0 = time.perf_counter()
                tr.update(k * S // 100, cyc)
                eng.set_residual(tr.residual)
                upd.append(time.perf_counter() - t0)
    stage1 = {k: percentiles(v[10:], (50, 99), 1e3) for k, v in s1.items()}
    out["tracker_update_ms"] = percentiles(upd[10:], (50, 99), 1e3)
    out["residual_after"] = float(np.min(tr.residual))
    out["stage1_ms"] = stage1
    info = machine_info(load0)
    out["machine"] = info

    print(f"3CC-r step, {len(groups)} muscles (ms):")
    for k, v in out["step_ms"].items():
        print(f"  {k:>8s}: p50 {v['p50']:.4f}  p99 {v['p99']:.4f}  max {v['max']:.4f}")
    v = out["tracker_update_ms"]
    print(f"tracker update + set_residual (ms): p50 {v['p50']:.4f}  p99 {v['p99']:.4f}  max {v['max']:.4f}")
    for k, v in stage1.items():
        print(f"stage 1, fatigue {k:>3s} (ms): p50 {v['p50']:.3f}  p99 {v['p99']:.3f}  max {v['max']:.3f}")
    print(load_line(info))
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
