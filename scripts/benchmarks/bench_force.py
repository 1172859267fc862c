#!/usr/bin/env python3
"""What the measured-hand-force analysis adds to the node's cycle.  Prints a table, writes JSON.

The node's cycle as its worker runs it (warm-started engine, MyoArm, the bundled recording's
postures at 100 Hz, the node's constraint mode), then, per cycle, what the worker adds with
``hand_wrench_topic`` on: the match of a received wrench to the joint state
(:class:`~wfs_ros.ros.wrench.WrenchBuffer`, a 1 kHz sensor's last 2 s in the buffer) and the
analysis (:class:`~wfs_ros.core.force_analysis.ForceAnalyzer`: utilization, margin, the
minimum-effort tensions: the previous cycle's active set when it still holds, else warm-started
OSQP; the counts of each are printed).  The hand force follows the recording smoothly:
``frac`` of the capacity along a slowly turning direction, for three regimes measured side by
side in one run: well inside (``frac`` 0.3), near the boundary (0.95) and outside (2.0, decided by
the outer bound without a QP).  Also the HiGHS QP fallback alone on the same problems.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_force.py [--cycles 600] [--json out/bench_force.json]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.bags import bundled_recording
from wfs_ros.bags.bag import read_joint_states
from wfs_ros.conventions import CONSTRAINT_MODES, CONSTRAINTS, TOL
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.force_analysis import ForceAnalyzer
from wfs_ros.core.problem import WFSOptions
from wfs_ros.lp.qp import HighsLeastNorm
from wfs_ros.models import load_model
from wfs_ros.ros.wrench import WrenchBuffer

from common import machine_info, pct, write_json

FRACS = {"inside": 0.3, "boundary": 0.95, "outside": 2.0}
S = 1_000_000_000


def direction(k: int) -> np.ndarray:
    """A direction turning slowly (one turn per 10 s of the 100 Hz recording), mostly forward and up."""
    a = 2.0 * np.pi * k / 1000.0
    u = np.array([1.0, 0.4 * np.sin(a), 0.6 * np.cos(a)])
    return u / np.linalg.norm(u)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=600, help="cycles (recording postures at 100 Hz)")
    ap.add_argument("--constraints", default=CONSTRAINTS, choices=CONSTRAINT_MODES)
    ap.add_argument("--tol", type=float, default=TOL, help="N, ICHM tolerance")
    ap.add_argument("--json", default="out/bench_force.json")
    args = ap.parse_args()
    limit_blas_threads()

    model = load_model("myoarm")
    Q = np.array([r.positions for r in read_joint_states(bundled_recording())])[: args.cycles]
    eng = CapacityEngine(model, WFSOptions(constraints=args.constraints, tol=args.tol))
    analyzers = {name: ForceAnalyzer() for name in FRACS}
    highs = HighsLeastNorm()
    buf = WrenchBuffer("/bench")
    frames = {"wfs_node/thorax": np.eye(3)}
    t_compute: list[float] = []
    t_match: list[float] = []
    t_an: dict[str, list[float]] = {k: [] for k in FRACS}
    t_highs: list[float] = []
    status: dict[str, dict[str, int]] = {k: {} for k in FRACS}
    solver: dict[str, dict[str, int]] = {k: {} for k in FRACS}
    iters: dict[str, list[int]] = {k: [] for k in FRACS}
    residual: list[float] = []
    stamp0 = 1_750_000_000 * S
    for k, q in enumerate(Q):
        stamp = stamp0 + k * 10_000_000
        for j in range(10):  # a 1 kHz sensor between two joint states
            buf.put(stamp - 9_000_000 + j * 1_000_000, "wfs_node/thorax", (1.0, 0.0, 0.0), stamp)
        t0 = time.perf_counter()
        cyc = eng.compute(q)
        t1 = time.perf_counter()
        t_compute.append(t1 - t0)
        res = cyc.result
        if not res.ok:
            continue
        u = direction(k)
        cap = res.capacity(u)
        t2 = time.perf_counter()
        m = buf.match(stamp, 0.02, frames)
        t3 = time.perf_counter()
        assert m.ok, m.reason
        t_match.append(t3 - t2)
        for name, frac in FRACS.items():
            F = frac * cap * u
            a = analyzers[name]
            t4 = time.perf_counter()
            fa = a.analyse(res, F)
            t_an[name].append(time.perf_counter() - t4)
            status[name][fa.status] = status[name].get(fa.status, 0) + 1
            if fa.solver:
                solver[name][fa.solver] = solver[name].get(fa.solver, 0) + 1
                iters[name].append(a.osqp.last_iterations)
            if fa.ok:
                residual.append(fa.residual)
        if k % 5 == 0:  # the fallback alone, on the inside problem
            lp = res.lp
            s = np.maximum(lp.ub, 1e-9)
            A = np.vstack([lp.A_eq, lp.A_F, lp.G]) * s
            rhs = np.concatenate([lp.b_eq, 0.3 * cap * u - lp.b_F])
            lo = np.concatenate([rhs, np.full(len(lp.h), -np.inf)])
            hi = np.concatenate([rhs, lp.h])
            t5 = time.perf_counter()
            sol = highs.solve(A, lo, hi, lp.lb / s, lp.ub / s)
            t_highs.append(time.perf_counter() - t5)
            assert sol.ok, sol.detail

    ms = 1e3
    out = {
        "cycles": len(Q),
        "constraints": args.constraints,
        "tol_N": args.tol,
        "muscles": int(len(model.muscles)),
        "compute_ms": {"p50": ms * pct(t_compute, 50), "p99": ms * pct(t_compute, 99)},
        "match_ms": {"p50": ms * pct(t_match, 50), "p99": ms * pct(t_match, 99)},
        "analysis_ms": {
            name: {
                "p50": ms * pct(v, 50),
                "p90": ms * pct(v, 90),
                "p99": ms * pct(v, 99),
                "max": ms * max(v),
                "status": status[name],
                "solver": solver[name],
                "osqp_iterations_p50": pct(iters[name], 50),
            }
            for name, v in t_an.items()
        },
        "highs_qp_ms": {"p50": ms * pct(t_highs, 50), "p99": ms * pct(t_highs, 99)},
        "force_residual_max_n": float(max(residual)) if residual else float("nan"),
        "target_ms": 0.5,
        "machine": machine_info(),
    }
    print(f"{out['cycles']} cycles, MyoArm ({out['muscles']} muscles), constraints {args.constraints}")
    print(f"  node cycle compute         p50 {out['compute_ms']['p50']:.3f} ms  p99 {out['compute_ms']['p99']:.3f} ms")
    print(f"  wrench match               p50 {out['match_ms']['p50']:.4f} ms  p99 {out['match_ms']['p99']:.4f} ms")
    for name, d in out["analysis_ms"].items():
        print(
            f"  analysis {name:9s} ({FRACS[name]:.2f} cap) p50 {d['p50']:.3f} ms  p90 {d['p90']:.3f}  p99 {d['p99']:.3f}"
            f"  max {d['max']:.3f} ms  {d['status']} {d['solver']} osqp it p50 {d['osqp_iterations_p50']:.0f}"
        )
    print(
        f"  HiGHS QP (fallback) alone  p50 {out['highs_qp_ms']['p50']:.3f} ms  p99 {out['highs_qp_ms']['p99']:.3f} ms"
    )
    print(f"  largest |F(t) - F| of the ok analyses: {out['force_residual_max_n']:.2e} N")
    write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
