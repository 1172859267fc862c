#!/usr/bin/env python3
"""Per-cycle cost of the node's output frame: a pose lookup and the conversion of a cycle into it.

Usage: python scripts/benchmarks/bench_output_frame.py [-n 5000]
On the MyoArm polytopes of the bundled recording's paper postures (disloc+comp, tol 1 N, cold), times
``wfs_ros.ros.frames.express`` (a thorax pose turned 90 deg about z), ``OutputFrame.to_model`` of the
three configured directions, a :class:`~wfs_ros.ros.frames.PoseBuffer` lookup among 1000 poses, and
the same calls without a base frame (the default: ``express`` returns the cycle itself).  Prints
microseconds (median of 5 repeats) and one JSON line.  One BLAS thread, as in the node.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.conventions import PAPER_POSTURES_DEG
from wfs_ros.core.engine import CapacityEngine
from wfs_ros.core.frames import RigidTransform
from wfs_ros.core.problem import WFSOptions
from wfs_ros.models import load_model
from wfs_ros.ros.frames import OutputFrame, PoseBuffer, express

from common import machine_info


def _us(f, n: int) -> float:
    runs = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            f()
        runs.append((time.perf_counter() - t) / n * 1e6)
    return float(np.median(runs))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=5000, help="calls per repeat")
    args = ap.parse_args()
    limit_blas_threads()
    s = math.sqrt(0.5)
    pose = [1.0, 2.0, 0.5, 0.0, 0.0, s, s]
    base = OutputFrame("base_link", RigidTransform.from_pose7(pose))
    thorax = OutputFrame("wfs_node/thorax")
    D = np.eye(3)
    buf = PoseBuffer("base_link")
    for k in range(1000):
        buf.add(1_000_000_000 + k * 1_000_000, pose[:3], pose[3:], "base_link")
    eng = CapacityEngine(load_model("myoarm"), WFSOptions(), directions=D, warm=False)
    out: dict = {"n": args.n, "postures": {}}
    for name, deg in PAPER_POSTURES_DEG.items():
        cyc = eng.compute(np.radians(deg))
        row = {
            "vertices": len(cyc.result.vertices),
            "faces": len(cyc.result.faces),
            "express_us": _us(lambda c=cyc: express(c, base), args.n),
            "express_thorax_us": _us(lambda c=cyc: express(c, thorax), args.n),
        }
        out["postures"][name] = row
        print(
            f"{name}: {row['vertices']} vertices, {row['faces']} faces: express {row['express_us']:.1f} us "
            f"(no base frame: {row['express_thorax_us']:.2f} us)"
        )
    out["to_model_us"] = _us(lambda: base.to_model(D), args.n)
    out["lookup_us"] = _us(lambda: buf.lookup(1_500_000_000, 0.1), args.n)
    print(f"to_model (3 directions) {out['to_model_us']:.2f} us; pose lookup among 1000 {out['lookup_us']:.2f} us")
    out["machine"] = machine_info()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
