#!/usr/bin/env python3
"""Real-time benchmark of the per-cycle WFS update.  Prints a table, writes JSON.

Replays the bundled recording (and the same motion at 4x speed) and part of the real-motion
recording (``--real-samples``, in blocks spread over it) as fast as possible on one core through
the warm-started engine, each without and with the per-cycle time budget (``--budget``), and
measures side by side in the same run: the cold ICHM, pycapacity's ICHM on identical matrices,
and the OSQP backend.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_realtime.py [--model myoarm|PATH.osim|both] [--json out/bench.json]
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse
import resource
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from wfs_ros.bags import bundled_recording
from wfs_ros.bags.bag import read_joint_states
from wfs_ros.conventions import CONSTRAINT_MODES, CONSTRAINTS, TOL
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.ichm import PHASES
from wfs_ros.core.problem import WFSOptions, build_lp
from wfs_ros.core.solve import compute_wfs
from wfs_ros.models import default_osim_path, load_model

from common import load_line, machine_info, pct, write_json

TARGETS = {
    "warm_p50_ms": 1.0,  # bundled recording
    "warm_p99_ms": 5.0,
    "real_p50_ms": 3.0,  # real motion
    "real_p99_ms": 8.0,
    "cold_ms": 15.0,
    "matrices_ms": 1.0,
    "speedup_vs_pycapacity": 300.0,
}


def replay(model, Q, opts):
    eng = CapacityEngine(model, opts)
    rows = []
    for q in Q:
        c = eng.compute(q)
        rows.append(
            (
                c.timings["matrices"],
                c.timings["constraints"],
                c.timings["ichm"],
                c.timings["total"],
                c.result.lp_count,
                c.result.warm,
                c.result.status,
                "previous triangulation kept" in c.result.detail,
                dict(c.result.phases),
                c.timings["capacities"],
                c.result.budget_cut,
                c.result.tol_reached,
            )
        )
    return rows


def summarize(rows):
    a = np.array([r[:5] for r in rows], float)
    warm = np.array([r[5] for r in rows], bool)
    w = a[warm] if warm.any() else a
    ms = 1e3
    return {
        "cycles": len(rows),
        "warm_cycles": int(warm.sum()),
        "statuses": {s: sum(r[6] == s for r in rows) for s in {r[6] for r in rows}},
        "total_p50_ms": pct(w[:, 3], 50) * ms,
        "total_p99_ms": pct(w[:, 3], 99) * ms,
        "total_max_ms": float(w[:, 3].max() * ms),
        "matrices_p50_ms": pct(a[:, 0], 50) * ms,
        "matrices_p99_ms": pct(a[:, 0], 99) * ms,
        "constraints_p50_ms": pct(a[:, 1], 50) * ms,
        "ichm_p50_ms": pct(w[:, 2], 50) * ms,
        "ichm_p99_ms": pct(w[:, 2], 99) * ms,
        "lp_p50": pct(w[:, 4], 50),
        "lp_p99": pct(w[:, 4], 99),
        "kept_triangulation_share": float(np.mean([r[7] for r in rows if r[5]])) if warm.any() else 0.0,
        "ichm_p50_ms_kept": pct(a[np.array([r[7] for r in rows])][:, 2], 50) * ms,
        "ichm_p50_ms_rebuilt": pct(a[warm & ~np.array([r[7] for r in rows])][:, 2], 50) * ms,
        "capacities_p50_ms": pct([r[9] for r in rows], 50) * ms,
        "budget_cut_share": float(np.mean([r[10] for r in rows if r[5]])) if warm.any() else 0.0,
        "cold_cut": int(sum(r[10] for r in rows if not r[5])),
        "tol_reached_when_cut_p50": pct([r[11] for r in rows if r[10]], 50),
        "tol_reached_when_cut_p99": pct([r[11] for r in rows if r[10]], 99),
        "tol_reached_when_cut_max": max([r[11] for r in rows if r[10]], default=float("nan")),
        "profile_p50_ms": {
            kind: {ph: pct([r[8].get(ph, 0.0) for r in rows if r[5] and r[7] == keep], 50) * ms for ph in PHASES}
            for kind, keep in (("kept", True), ("rebuilt", False))
        },
    }


def cold_times(model, Q, opts, n):
    idx = np.linspace(0, len(Q) - 1, n).astype(int)
    out = []
    for i in idx:
        st = model.state(Q[i])
        t = time.perf_counter()
        r = compute_wfs(st, opts)
        out.append((time.perf_counter() - t, r.lp_count, len(r.faces)))
    return np.array(out)


def pycapacity_times(model, Q, opts, n):
    try:
        from pycapacity.algorithms import iterative_convex_hull_method
    except ImportError:
        return None
    idx = np.linspace(0, len(Q) - 1, n).astype(int)
    out = []
    for i in idx:
        st = model.state(Q[i])
        lp = build_lp(st, opts)
        kw = dict(G_in=lp.G, h_in=lp.h) if lp.G.size else {}
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            iterative_convex_hull_method(st.J.T, -st.L.T, st.t_min, st.t_max, opts.tol, max_iter=20000, **kw)
        out.append(time.perf_counter() - t)
    return np.array(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--model", default="myoarm", help="myoarm, PATH.osim, surrogate:PATH.osim (its fitted surrogate) or both"
    )
    ap.add_argument("--cycles", type=int, default=0, help="limit the number of samples (0 = all)")
    ap.add_argument("--constraints", default=CONSTRAINTS, choices=CONSTRAINT_MODES)
    ap.add_argument("--tol", type=float, default=TOL, help="N, ICHM tolerance")
    ap.add_argument("--cold-samples", type=int, default=10)
    ap.add_argument("--pycapacity-samples", type=int, default=5, help="0 skips pycapacity")
    ap.add_argument("--osqp-samples", type=int, default=2, help="0 skips the OSQP backend")
    ap.add_argument("--budget", type=float, default=0.008, help="s, the time budget of the budgeted replays")
    ap.add_argument("--real-samples", type=int, default=1500, help="real-motion samples (0 skips that recording)")
    ap.add_argument("--json", default="out/bench_realtime.json")
    args = ap.parse_args(argv)
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # single core
    except (AttributeError, OSError):
        pass
    recs = read_joint_states(bundled_recording())
    Q = np.array([r.positions for r in recs])
    if args.cycles:
        Q = Q[: args.cycles]
    specs = ["myoarm"]
    if args.model == "both":
        osim = str(default_osim_path())
        specs = ["myoarm"] + ([osim] if Path(osim).is_file() else [])
        if len(specs) == 1:
            print(f"(OpenSim model not found at {osim}: benchmarking myoarm only)")
    elif args.model != "myoarm":
        specs = [args.model]
    opts = WFSOptions(constraints=args.constraints, tol=args.tol)
    budgeted = opts.with_(time_budget=args.budget)
    real = read_joint_states(bundled_recording().parent / "real_motion")
    Qr = np.array([r.positions for r in real])
    if args.real_samples and args.real_samples < len(Qr):
        starts = np.linspace(0, len(Qr) - 250, max(1, args.real_samples // 250)).astype(int)
        Qr = Qr[np.unique(np.concatenate([np.arange(a, a + 250) for a in starts]))]
    report = {
        "constraints": args.constraints,
        "tol_N": args.tol,
        "time_budget_s": args.budget,
        "targets": TARGETS,
        "machine": machine_info(),
        "models": {},
    }
    for spec in specs:
        model = load_model(spec)
        name = getattr(model, "name", spec)
        entry = {}
        for speed in (1, 4):
            Qs = Q[::speed]
            if spec.endswith(".osim") and not spec.startswith("surrogate:"):
                Qs = Qs[:100]  # the exact OpenSim backend's matrices take ~0.1 s each
            entry[f"speed_{speed}x"] = summarize(replay(model, Qs, opts))
            entry[f"speed_{speed}x_budget"] = summarize(replay(model, Qs, budgeted))
        if args.real_samples and "osim" not in spec:
            entry["real_motion"] = summarize(replay(model, Qr, opts))
            entry["real_motion_budget"] = summarize(replay(model, Qr, budgeted))
        cold = cold_times(model, Q, opts, args.cold_samples)
        entry["cold_p50_ms"] = float(np.median(cold[:, 0]) * 1e3)
        entry["cold_max_ms"] = float(cold[:, 0].max() * 1e3)
        entry["cold_lp_p50"] = float(np.median(cold[:, 1]))
        entry["cold_faces_p50"] = float(np.median(cold[:, 2]))
        pc = pycapacity_times(model, Q, opts, args.pycapacity_samples) if args.pycapacity_samples > 0 else None
        if pc is not None:
            entry["pycapacity_p50_ms"] = float(np.median(pc) * 1e3)
            entry["speedup_warm_vs_pycapacity"] = entry["pycapacity_p50_ms"] / entry["speed_1x"]["total_p50_ms"]
            # pycapacity gets the matrices: its like-for-like counterpart is our ICHM step alone
            entry["speedup_warm_ichm_vs_pycapacity"] = entry["pycapacity_p50_ms"] / entry["speed_1x"]["ichm_p50_ms"]
            entry["speedup_cold_vs_pycapacity"] = entry["pycapacity_p50_ms"] / entry["cold_p50_ms"]
        if args.osqp_samples > 0:
            osq = cold_times(model, Q, opts.with_(lp="osqp"), args.osqp_samples)
            entry["osqp_cold_p50_ms"] = float(np.median(osq[:, 0]) * 1e3)
            entry["osqp_cold_lp_p50"] = float(np.median(osq[:, 1]))
        report["models"][name] = entry
    report["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    print(f"constraints {args.constraints}, tol {args.tol} N, one core")
    hdr = f"{'model':10s} {'speed':>5s} {'warm p50':>9s} {'p99':>8s} {'max':>8s} {'ichm p50':>9s} {'matr p50':>9s} {'LPs p50':>8s} {'cycles':>7s}"
    print(hdr)
    for name, e in report["models"].items():
        for sp in ("speed_1x", "speed_1x_budget", "speed_4x", "speed_4x_budget", "real_motion", "real_motion_budget"):
            if sp not in e:
                continue
            s = e[sp]
            label = sp.replace("speed_", "").replace("real_motion", "real").replace("_budget", "+B")
            print(
                f"{name:10s} {label:>5s} {s['total_p50_ms']:8.2f}ms {s['total_p99_ms']:6.2f}ms {s['total_max_ms']:6.2f}ms "
                f"{s['ichm_p50_ms']:7.2f}ms {s['matrices_p50_ms']:7.3f}ms {s['lp_p50']:8.0f} {s['cycles']:7d}"
            )
            print(
                f"{'':10s} {'':5s} warm cycles keeping the previous triangulation {100 * s['kept_triangulation_share']:.0f} %: "
                f"ICHM p50 {s['ichm_p50_ms_kept']:.2f} ms; rebuilt hull: {s['ichm_p50_ms_rebuilt']:.2f} ms"
            )
            if sp.endswith("_budget"):
                print(
                    f"{'':10s} {'':5s} cut by the {1e3 * args.budget:g} ms budget: {100 * s['budget_cut_share']:.1f} % of warm "
                    f"cycles ({s['cold_cut']} cold), tolerance reached then p50 {s['tol_reached_when_cut_p50']:.2f} / "
                    f"p99 {s['tol_reached_when_cut_p99']:.2f} / max {s['tol_reached_when_cut_max']:.2f} N"
                )
    for name, e in report["models"].items():
        s = e["speed_1x"]
        print(
            f"{name}, 1x, warm cycles: p50 per step (ms): matrices {s['matrices_p50_ms']:.2f}, "
            f"constraints {s['constraints_p50_ms']:.2f}, capacities {s['capacities_p50_ms']:.2f}; ICHM phases:"
        )
        for kind, prof in s["profile_p50_ms"].items():
            print(f"    {kind:8s} " + "  ".join(f"{ph} {v:.2f}" for ph, v in prof.items()))
    for name, e in report["models"].items():
        osqp = (
            f", OSQP cold p50 {e['osqp_cold_p50_ms']:.0f} ms ({e['osqp_cold_lp_p50']:.0f} LPs)"
            if "osqp_cold_p50_ms" in e
            else ""
        )
        print(
            f"{name}: cold p50 {e['cold_p50_ms']:.1f} ms ({e['cold_lp_p50']:.0f} LPs, {e['cold_faces_p50']:.0f} faces){osqp}"
        )
        if "pycapacity_p50_ms" in e:
            print(
                f"{name}: pycapacity p50 {e['pycapacity_p50_ms']:.0f} ms -> warm cycle is {e['speedup_warm_vs_pycapacity']:.0f}x "
                f"faster (warm ICHM step alone {e['speedup_warm_ichm_vs_pycapacity']:.0f}x), cold {e['speedup_cold_vs_pycapacity']:.1f}x"
            )
        s = e["speed_1x"]
        checks = [
            ("warm p50 <= 1 ms", s["total_p50_ms"], TARGETS["warm_p50_ms"]),
            ("warm p99 <= 5 ms", s["total_p99_ms"], TARGETS["warm_p99_ms"]),
            ("cold <= 15 ms", e["cold_p50_ms"], TARGETS["cold_ms"]),
            ("matrices <= 1 ms", s["matrices_p50_ms"], TARGETS["matrices_ms"]),
        ]
        if "speed_1x_budget" in e:
            b = e["speed_1x_budget"]
            checks += [("warm+B p50 <= 1 ms", b["total_p50_ms"], 1.0), ("warm+B p99 <= 5 ms", b["total_p99_ms"], 5.0)]
        for key, lab in (("real_motion", "real"), ("real_motion_budget", "real+B")):
            if key in e:
                checks += [
                    (f"{lab} p50 <= 3 ms", e[key]["total_p50_ms"], TARGETS["real_p50_ms"]),
                    (f"{lab} p99 <= 8 ms", e[key]["total_p99_ms"], TARGETS["real_p99_ms"]),
                ]
        for label, val, target in checks:
            print(f"  target {label:18s}: {val:8.2f} ({'met' if val <= target else f'missed by {val / target:.1f}x'})")
        if "speedup_warm_vs_pycapacity" in e:
            sp = e["speedup_warm_vs_pycapacity"]
            verdict = (
                "met"
                if sp >= TARGETS["speedup_vs_pycapacity"]
                else f"missed by {TARGETS['speedup_vs_pycapacity'] / sp:.1f}x"
            )
            print(f"  target >= 300x pycapacity: {sp:.0f}x ({verdict})")
    print(f"peak RSS {report['peak_rss_MB']:.0f} MB")
    report["machine"] = machine_info(report["machine"]["loadavg"])
    print(load_line(report["machine"]))
    write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
