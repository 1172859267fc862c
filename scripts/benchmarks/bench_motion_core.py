#!/usr/bin/env python3
"""The capacity core per cycle, stage by stage, on real and smooth motion, with 1 and 2 LP threads.

Replays, sample by sample and in order, the bundled real-motion recording, the bundled paper
postures, a slow smooth reach P1 -> P2 -> P3 (``--reach-step`` degrees per sample) and any
``--recording PATH`` (e.g. a held-out set), each through a warm engine per LP thread count
(``--threads``), as the node does: stage 1 (``CapacityEngine.capacities``: matrices and the
exact capacities along the six named directions) then stage 2 (``refine``: the polytope, no time
budget and no preemption, so its cost is the whole refinement).  The replays are interleaved in
blocks so that load from other processes hits them alike; compare ratios of one run.  Every
``--check-every``-th cycle the capacities are compared with a cold LP at the same posture.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_motion_core.py \\
        [--samples 2000] [--threads 1 2] [--recording PATH ...] [--json out/bench_motion_core.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.conventions import NAMED_DIRECTIONS, TOL
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.exact import ray_lp
from wfs_ros.core.problem import WFSOptions
from wfs_ros.core.threads import set_lp_threads
from wfs_ros.models import load_model

from common import load_average, load_line, machine_info, motion_sets, pct, write_json

REPO = Path(__file__).resolve().parents[2]
PERIOD_S = 0.010  # 100 Hz
#: ms: the targets (stage 1 on every set; the polytope on real and on smooth motion)
TARGETS = {"stage1_p50": 0.8, "real_polytope_p50": 4.0, "real_polytope_p99": 8.0, "reach_polytope_p50": 1.5}


def sample_index(n: int, samples: int, block: int) -> np.ndarray:
    """All of ``range(n)``, or ``samples`` of them in blocks of ``block`` spread evenly."""
    if not samples or samples >= n:
        return np.arange(n)
    k = max(1, samples // block)
    starts = np.linspace(0, n - block, k).astype(int)
    return np.unique(np.concatenate([np.arange(s, s + block) for s in starts]))


def summary(r: dict) -> dict:
    warm = r["warm"]
    ms = {k: r[k][warm] * 1e3 for k in ("stage1", "stage2", "total", "matrices", "lines")}
    phases = {k: 1e3 * pct(v[warm], 50) for k, v in r["phases"].items()}
    return {
        "cycles": int(len(warm)),
        "warm_cycles": int(warm.sum()),
        **{f"{k}_ms": {"p50": pct(v, 50), "p99": pct(v, 99), "max": float(v.max()) if len(v) else float("nan")} for k, v in ms.items()},
        "stage2_phases_p50_ms": phases,
        "polytope_lps": {"p50": pct(r["lps"][warm], 50), "p99": pct(r["lps"][warm], 99)},
        "polytope_tol_n": {"p50": pct(r["tol_used"][warm], 50), "max": float(np.max(r["tol_used"][warm], initial=0.0))},
        "polytope_tol_reached_n": {"p50": pct(r["tol_reached"][warm], 50), "p99": pct(r["tol_reached"][warm], 99)},
        "share_total_over_10ms": float(np.mean(ms["total"] > PERIOD_S * 1e3)) if warm.any() else float("nan"),
        "stage1_backend_lps": int(r["backend"].sum()),
        "stage1_pivots_p50": pct(r["pivots"], 50),
        "exact_checked": int(r["checked"]),
        "exact_err_max_n": float(r["err_max"]),
        "exact_within_tol": int(r["within"]),
    }  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=REPO / "out" / "bench_motion_core.json")
    ap.add_argument("--block", type=int, default=250, help="samples per block before switching replay")
    ap.add_argument("--samples", type=int, default=0, help="samples per recording (0 = all)")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="LP thread counts to compare")
    ap.add_argument("--recording", nargs="*", default=[], help="more JointState recordings (paths)")
    ap.add_argument("--reach-step", type=float, default=0.05, help="deg per sample of the smooth reach")
    ap.add_argument("--tol", type=float, default=TOL)
    ap.add_argument(
        "--tol-relative", type=float, default=0.0, help="polytope tolerance = max(tol, this x largest named capacity)"
    )
    ap.add_argument("--check-every", type=int, default=50, help="compare stage 1 with cold LPs every N cycles")
    args = ap.parse_args()
    limit_blas_threads()
    load0 = load_average()
    model = load_model("myoarm")
    opts = WFSOptions(tol=args.tol, tol_relative=args.tol_relative)
    named = np.array(list(NAMED_DIRECTIONS.values()))
    runs = {}
    for name, Q in motion_sets(args.recording, args.reach_step).items():
        idx = sample_index(len(Q), args.samples, args.block)
        Qc = np.clip(Q[idx], model.ranges[:, 0], model.ranges[:, 1])  # the node clamps (out_of_range: clamp)
        for nt in args.threads:
            n = len(Qc)
            runs[(name, nt)] = {
                "Q": Qc,
                "eng": CapacityEngine(model, opts, warm=True),
                "i": 0,
                **{k: np.zeros(n) for k in ("stage1", "stage2", "total", "matrices", "lines")},
                "lps": np.zeros(n, int),
                "tol_used": np.zeros(n),
                "tol_reached": np.zeros(n),
                "backend": np.zeros(n, int),
                "pivots": np.zeros(n, int),
                "warm": np.zeros(n, bool),
                "phases": {},
                "checked": 0,
                "within": 0,
                "err_max": 0.0,
            }
    t_start = time.perf_counter()
    while any(r["i"] < len(r["Q"]) for r in runs.values()):
        for (_name, nt), r in runs.items():
            set_lp_threads(nt)
            stop = min(r["i"] + args.block, len(r["Q"]))
            for i in range(r["i"], stop):
                cyc = r["eng"].capacities(r["Q"][i])
                res = r["eng"].refine(cyc)
                t = cyc.timings
                r["stage1"][i], r["stage2"][i], r["total"][i] = t["stage1"], t["ichm"], t["total"]
                r["matrices"][i], r["lines"][i] = t["matrices"], t["capacities"]
                r["lps"][i], r["warm"][i] = res.lp_count, res.warm
                r["tol_used"][i], r["tol_reached"][i] = res.tol, res.tol_reached
                r["backend"][i], r["pivots"][i] = cyc.exact.backend_lps, cyc.exact.pivots
                for k, v in res.phases.items():
                    r["phases"].setdefault(k, np.zeros(len(r["Q"])))[i] = v
                if args.check_every and i % args.check_every == 0:
                    cold = np.array([ray_lp(cyc.lp, u)[0] for u in named])
                    err = float(np.max(np.abs(cold - np.array(list(cyc.named.values())))))
                    r["checked"] += 1
                    r["within"] += int(err <= args.tol)
                    r["err_max"] = max(r["err_max"], err)
            r["i"] = stop
    wall = time.perf_counter() - t_start
    out: dict = {
        "machine": machine_info(load0),
        "wall_s": wall,
        "tol_n": args.tol,
        "tol_relative": args.tol_relative,
        "targets_ms": TARGETS,
        "runs": {f"{name}/threads{nt}": summary(r) for (name, nt), r in runs.items()},
    }
    print(
        f"{'replay':28s} {'warm':>5s} {'stage1 p50/p99':>15s} {'polytope p50/p99/max':>21s} {'total p50/p99':>14s} "
        f"{'LPs p50':>7s} {'>10ms':>6s} {'exact':>9s}"
    )
    for key, s in out["runs"].items():
        a, b, c = s["stage1_ms"], s["stage2_ms"], s["total_ms"]
        print(
            f"{key:28s} {s['warm_cycles']:5d} {a['p50']:7.2f}/{a['p99']:<7.2f} {b['p50']:6.2f}/{b['p99']:6.2f}/{b['max']:<7.1f} "
            f"{c['p50']:6.2f}/{c['p99']:<7.2f} {s['polytope_lps']['p50']:7.0f} {100 * s['share_total_over_10ms']:5.1f}% "
            f"{s['exact_within_tol']:4d}/{s['exact_checked']:<4d}"
        )
        ph = s["stage2_phases_p50_ms"]
        print("      stage 2 phases p50 ms: " + ", ".join(f"{k} {v:.2f}" for k, v in ph.items()))
    nts = sorted(args.threads)
    if len(nts) > 1:
        out["scaling"] = {}
        for name in {k.split("/")[0] for k in out["runs"]}:
            one, many = out["runs"][f"{name}/threads{nts[0]}"], out["runs"][f"{name}/threads{nts[-1]}"]
            out["scaling"][name] = {q: one["stage2_ms"][q] / many["stage2_ms"][q] for q in ("p50", "p99")}
        print(f"polytope speed-up {nts[0]} -> {nts[-1]} threads (p50, p99): " + ", ".join(
            f"{n} {v['p50']:.2f}x/{v['p99']:.2f}x" for n, v in sorted(out["scaling"].items())))  # fmt: skip
    best = {
        k: min(out["runs"][f"{k}/threads{nt}"]["stage2_ms"]["p50"] for nt in nts)
        for k in ("real_motion", "smooth_reach")
    }
    best99 = min(out["runs"][f"real_motion/threads{nt}"]["stage2_ms"]["p99"] for nt in nts)
    s1 = max(s["stage1_ms"]["p50"] for s in out["runs"].values())
    for label, v, t in (
        ("stage 1 p50 (worst replay)", s1, TARGETS["stage1_p50"]),
        ("real motion polytope p50", best["real_motion"], TARGETS["real_polytope_p50"]),
        ("real motion polytope p99", best99, TARGETS["real_polytope_p99"]),
        ("smooth reach polytope p50", best["smooth_reach"], TARGETS["reach_polytope_p50"]),
    ):
        print(f"  target {label:28s} <= {t:g} ms: {v:6.2f} ({'met' if v <= t else f'missed by {v / t:.1f}x'})")
    out["machine"] = machine_info(load0)
    write_json(args.json, out)
    print(f"wall {wall:.1f} s; " + load_line(out["machine"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
