#!/usr/bin/env python3
"""Core cost per cycle on the real-motion recording beside the bundled recording, with and
without the per-cycle time budget, one process.

Replays ``wfs_ros/data/recordings/real_motion`` and ``.../paper_postures`` sample by sample, in
order, each through warm-started engines
(``CapacityEngine(load_model('myoarm'), WFSOptions(time_budget=B), warm=True)``), one without a
budget and one with ``--budget`` seconds.  The four replays are interleaved in blocks so that load
from other processes hits them alike; the ratios are the figures to compare across machines.
With ``--samples N`` only N samples of each recording are replayed, in blocks spread evenly over
it (the first cycle of each block then follows a jump).  Prints the table and writes JSON.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/bench_motion_core.py [--samples 2000] [--json out/bench_motion_core.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.apps.playback import BUNDLED_RECORDING
from wfs_ros.apps.playback.bag import read_joint_states
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.problem import WFSOptions
from wfs_ros.models import load_model

REPO = Path(__file__).resolve().parents[1]
RECORDINGS = BUNDLED_RECORDING.parent
PERIOD_S = 0.010  # 100 Hz
# ms, per recording: the core targets
TARGETS = {
    "real_motion": {"p50_ms": 3.0, "p99_ms": 8.0},
    "paper_postures": {"p50_ms": 1.0, "p99_ms": 5.0},
}


def pct(a, p) -> float:
    return float(np.percentile(a, p)) if len(a) else float("nan")


def summary(rows: dict, sel: np.ndarray | None = None) -> dict:
    """Figures of the warm cycles (cold ones separately) of a replay's per-cycle arrays."""
    n = len(rows["total"])
    sel = np.ones(n, bool) if sel is None else sel
    warm = rows["warm"] & sel
    cold = ~rows["warm"] & sel
    ms = rows["total"][warm] * 1e3
    lps = rows["lps"][warm]
    cut = rows["cut"][warm]
    tol = rows["tol"][warm]
    out = {
        "cycles": int(sel.sum()),
        "warm_cycles": int(warm.sum()),
        "total_ms": {"p50": pct(ms, 50), "p99": pct(ms, 99), "max": float(ms.max()) if len(ms) else float("nan")},
        "lp_count": {"p50": pct(lps, 50), "p99": pct(lps, 99), "max": int(lps.max()) if len(lps) else 0},
        "share_over_10ms": float(np.mean(ms > PERIOD_S * 1e3)) if len(ms) else float("nan"),
        "budget_cut_share": float(np.mean(cut)) if len(cut) else 0.0,
        # the tolerance reached (N) in the cycles the budget cut short
        "tol_reached_when_cut": {"p50": pct(tol[cut], 50), "p99": pct(tol[cut], 99), "max": float(tol[cut].max())}
        if cut.any()
        else None,
        "cold_cycles": int(cold.sum()),
        "cold_ms": {"p50": pct(rows["total"][cold] * 1e3, 50), "max": float(rows["total"][cold].max() * 1e3)}
        if cold.any()
        else None,
        "cold_cut": int(np.sum(rows["cut"] & cold)),
    }
    return out


def segments(bag: Path) -> list[dict]:
    """The segment table a recording's metadata carries (``custom_data``, ``wfs_ros.segments``)."""
    import yaml

    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return json.loads(meta["custom_data"]["wfs_ros.segments"])


def sample_index(n: int, samples: int, block: int) -> np.ndarray:
    """All of ``range(n)``, or ``samples`` of them in blocks of ``block`` spread evenly."""
    if not samples or samples >= n:
        return np.arange(n)
    k = max(1, samples // block)
    starts = np.linspace(0, n - block, k).astype(int)
    return np.unique(np.concatenate([np.arange(s, s + block) for s in starts]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, default=REPO / "out" / "bench_motion_core.json")
    ap.add_argument("--block", type=int, default=250, help="samples per block before switching replay")
    ap.add_argument("--samples", type=int, default=0, help="samples per recording (0 = all)")
    ap.add_argument("--budget", type=float, default=0.008, help="s, the time budget of the budgeted replays")
    ap.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    args = ap.parse_args()
    limit_blas_threads()
    if not args.all_cores and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})

    model = load_model("myoarm")
    runs = {}
    for name in ("real_motion", "paper_postures"):
        recs = read_joint_states(RECORDINGS / name)
        idx = sample_index(len(recs), args.samples, args.block)
        Q = np.array([recs[i].positions for i in idx])
        for budget in (0.0, args.budget):
            n = len(Q)
            runs[(name, budget)] = {
                "Q": Q,
                "index": idx,
                "eng": CapacityEngine(model, WFSOptions(time_budget=budget), warm=True),
                "i": 0,
                "total": np.zeros(n),
                "lps": np.zeros(n, dtype=int),
                "warm": np.zeros(n, bool),
                "cut": np.zeros(n, bool),
                "tol": np.zeros(n),
                "status": {},
            }
    t_start = time.perf_counter()
    while any(r["i"] < len(r["Q"]) for r in runs.values()):
        for r in runs.values():
            stop = min(r["i"] + args.block, len(r["Q"]))
            for i in range(r["i"], stop):
                cyc = r["eng"].compute(r["Q"][i])
                res = cyc.result
                r["total"][i] = cyc.timings["total"]
                r["lps"][i] = res.lp_count
                r["warm"][i] = res.warm
                r["cut"][i] = res.budget_cut
                r["tol"][i] = res.tol_reached
                st = str(res.status)
                r["status"][st] = r["status"].get(st, 0) + 1
            r["i"] = stop
    wall = time.perf_counter() - t_start

    out: dict = {
        "machine": {
            "node": platform.node(),
            "cpus": os.cpu_count(),
            "shared": True,
            "pinned_one_core": not args.all_cores,
            "loadavg_1min_at_end": os.getloadavg()[0],
        },
        "wall_s": wall,
        "budget_s": args.budget,
        "samples": {name: int(len(runs[(name, 0.0)]["Q"])) for name in ("real_motion", "paper_postures")},
        "targets_ms": TARGETS,
        "runs": {},
    }
    for (name, budget), r in runs.items():
        key = f"{name}{'_budget' if budget else ''}"
        out["runs"][key] = summary(r) | {"status": r["status"], "time_budget_s": budget}
    # per trial of the real-motion recording (its segment table), transitions left out
    r = runs[("real_motion", 0.0)]
    out["real_motion_trials"] = []
    for seg in segments(RECORDINGS / "real_motion"):
        if seg["kind"] != "trial":
            continue
        sel = (r["index"] >= seg["start"]) & (r["index"] < seg["start"] + seg["samples"])
        if sel.sum() > 1:
            out["real_motion_trials"].append({"cmu_trial": seg["cmu_trial"], "start": seg["start"]} | summary(r, sel))
    a, b = out["runs"]["real_motion"], out["runs"]["paper_postures"]
    out["ratio_real_over_bundled"] = {
        "total_ms_p50": a["total_ms"]["p50"] / b["total_ms"]["p50"],
        "total_ms_p99": a["total_ms"]["p99"] / b["total_ms"]["p99"],
        "lp_count_p50": a["lp_count"]["p50"] / max(b["lp_count"]["p50"], 1.0),
    }
    print(
        f"{'replay':23s} {'warm':>6s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'LP p50':>6s} {'LP p99':>6s} "
        f"{'>10 ms':>6s} {'cut':>6s} {'tol@cut p50/p99/max N':>22s} {'cold':>5s} {'cold ms':>8s}"
    )

    def line(label, s):
        tc = s["tol_reached_when_cut"]
        tcs = f"{tc['p50']:.2f}/{tc['p99']:.2f}/{tc['max']:.1f}" if tc else "-"
        cold = f"{s['cold_ms']['p50']:.1f}" if s["cold_ms"] else "-"
        print(
            f"{label:23s} {s['warm_cycles']:6d} {s['total_ms']['p50']:7.2f} {s['total_ms']['p99']:7.2f} "
            f"{s['total_ms']['max']:7.2f} {s['lp_count']['p50']:6.0f} {s['lp_count']['p99']:6.0f} "
            f"{100 * s['share_over_10ms']:5.1f}% {100 * s['budget_cut_share']:5.1f}% {tcs:>22s} "
            f"{s['cold_cycles']:5d} {cold:>8s}"
        )

    for key, s in out["runs"].items():
        line(key, s)
    for t in out["real_motion_trials"]:
        line(f"  {t['cmu_trial']} @{t['start']}", t)
    rr = out["ratio_real_over_bundled"]
    print(
        f"ratio real/bundled (no budget): p50 {rr['total_ms_p50']:.2f}x, p99 {rr['total_ms_p99']:.2f}x, "
        f"LPs p50 {rr['lp_count_p50']:.1f}x   (wall {wall:.1f} s, shared machine, load "
        f"{out['machine']['loadavg_1min_at_end']:.1f})"
    )
    for key, s in out["runs"].items():
        tg = TARGETS[key.replace("_budget", "")]
        for q in ("p50", "p99"):
            v, t = s["total_ms"][q], tg[f"{q}_ms"]
            verdict = "met" if v <= t else f"missed by {v / t:.1f}x"
            print(f"  target {key:22s} {q} <= {t:g} ms: {v:6.2f} ({verdict})")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
