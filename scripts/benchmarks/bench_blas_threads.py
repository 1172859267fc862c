#!/usr/bin/env python3
"""The node's cycle time under three BLAS thread settings, side by side:

* ``limit``   - ``wfs_ros.limit_blas_threads()`` at the start (what the node, CLI and demo do);
* ``env``     - ``OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1`` set before the process
  starts (what importing wfs_ros used to do as a side effect);
* ``default`` - the BLAS libraries' own thread count (one per core).

    .venv/bin/python scripts/benchmarks/bench_blas_threads.py [--cycles 300] [--rounds 3] [--json out/blas.json]

Each round runs one fresh process per setting, in turn (so machine load hits all three alike):
the bundled recording's postures through a warm CapacityEngine (MyoArm, the node's defaults),
after one untimed pass.  Prints per-cycle p50 / p99 of the engine's total time per setting and
the ratios to ``env``.  Run it on a quiet machine (``flock -x /tmp/wfs_bench.lock ...``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

from wfs_ros import BLAS_THREAD_VARIABLES

from common import machine_info, pct, write_json

SETTINGS = ("limit", "env", "default")


def child(mode: str, cycles: int) -> None:
    """One process: time ``cycles`` warm cycles, print their times (s) as JSON."""
    from wfs_ros import limit_blas_threads

    if mode == "limit":
        limit_blas_threads()
    import scipy.linalg  # noqa: F401 - every BLAS library loaded before reading the thread counts
    from threadpoolctl import threadpool_info

    from wfs_ros.bags import bundled_recording
    from wfs_ros.bags.bag import read_joint_states
    from wfs_ros.core.engine import CapacityEngine
    from wfs_ros.models import load_model
    from wfs_ros.ros.param_table import OPTIONS

    qs = [np.asarray(r.positions, float) for r in read_joint_states(bundled_recording())]
    qs = qs[:: max(1, len(qs) // cycles)][:cycles]
    engine = CapacityEngine(load_model("myoarm"), OPTIONS, warm=True)
    for q in qs:  # untimed: compilation, caches
        engine.compute(q)
    engine.reset()
    times = [engine.compute(q).timings["total"] for q in qs]
    threads = sorted({d["num_threads"] for d in threadpool_info()})
    print(json.dumps({"mode": mode, "threads": threads, "times": times}))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=300, help="timed cycles per process")
    ap.add_argument("--rounds", type=int, default=3, help="processes per setting")
    ap.add_argument("--json", default=None, metavar="PATH")
    ap.add_argument("--child", choices=SETTINGS, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        child(a.child, a.cycles)
        return 0
    base = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    times: dict[str, list[float]] = {m: [] for m in SETTINGS}
    threads: dict[str, list[int]] = {}
    for _ in range(a.rounds):
        for mode in SETTINGS:
            env = dict(base, **dict.fromkeys(BLAS_THREAD_VARIABLES, "1")) if mode == "env" else base
            p = subprocess.run(
                [sys.executable, __file__, "--child", mode, "--cycles", str(a.cycles)],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            r = json.loads(p.stdout.strip().splitlines()[-1])
            times[mode] += r["times"]
            threads[mode] = r["threads"]
    out: dict = {"cycles_per_setting": len(times["env"])}
    for mode in SETTINGS:
        arr = 1e3 * np.asarray(times[mode])
        out[mode] = {
            "blas_threads": threads[mode],
            "p50_ms": pct(arr, 50),
            "p99_ms": pct(arr, 99),
        }
    for mode in SETTINGS:
        o = out[mode]
        o["p50_vs_env"] = o["p50_ms"] / out["env"]["p50_ms"]
        o["p99_vs_env"] = o["p99_ms"] / out["env"]["p99_ms"]
        print(
            f"{mode:>8s} (BLAS threads {o['blas_threads']}): p50 {o['p50_ms']:.2f} ms  p99 {o['p99_ms']:.2f} ms  "
            f"(x{o['p50_vs_env']:.3f} / x{o['p99_vs_env']:.3f} of env)"
        )
    if a.json:
        out["machine"] = machine_info()
        write_json(a.json, out, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
