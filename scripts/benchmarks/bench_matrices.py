#!/usr/bin/env python3
"""Time ArmModel.state(q) over random postures for each force model (and backend).

Usage: python scripts/benchmarks/bench_matrices.py [-n 3000] [--seed 0] [--no-opensim] [--n-exact 200] [--json PATH]
Prints p50 / p99 / max in milliseconds.  The OpenSim backend is timed only if it is importable
and the .osim model is found (wfs_ros.models.default_osim_path: env WFS_OSIM, else
<repo>/../shared/models/MOBL_ARMS_fixed_41.osim); then its fitted surrogate (forces 'constant',
built first if it is not cached) is timed too, side by side with the exact backend on the same
postures (``--n-exact`` of them: the exact backend takes ~0.1 s each), with the ratio.  One BLAS
thread, as in the node.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.conventions import FORCE_MODELS
from wfs_ros.models import ModelError, default_osim_path, load_model

from common import machine_info, pct, write_json


def bench(model, n, rng, warmup=50):
    lo, hi = model.ranges.T
    qs = rng.uniform(lo, hi, size=(n + warmup, lo.size))
    times, failed = [], 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i, q in enumerate(qs):
            t0 = time.perf_counter()
            try:
                model.state(q)
            except ModelError:  # e.g. OpenSim's muscle equilibrium not converging at extreme postures
                failed += 1
                continue
            dt = time.perf_counter() - t0
            if i >= warmup:
                times.append(dt)
    if failed:
        print(f"  ({failed} of {len(qs)} postures raised ModelError and are not timed)")
    return np.asarray(times) * 1e3


def report(label, t):
    print(f"{label:<36s} n={t.size:5d}  p50={pct(t, 50):7.3f} ms  p99={pct(t, 99):7.3f} ms  max={t.max():7.3f} ms")
    return {"n": int(t.size), "p50_ms": pct(t, 50), "p99_ms": pct(t, 99)}


def side_by_side(exact, surrogate, n, rng):
    """Exact and surrogate state(q) timed alternately on the same postures (same machine load)."""
    lo, hi = exact.ranges.T
    qs = rng.uniform(lo, hi, size=(n + 5, lo.size))
    te, ts = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for i, q in enumerate(qs):
            t0 = time.perf_counter()
            exact.state(q)
            t1 = time.perf_counter()
            for _ in range(5):  # the surrogate is timed 5x per posture: its times are short
                t2 = time.perf_counter()
                surrogate.state(q)
                if i >= 5:
                    ts.append(time.perf_counter() - t2)
            if i >= 5:
                te.append(t1 - t0)
    return np.asarray(te) * 1e3, np.asarray(ts) * 1e3


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-n", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-opensim", action="store_true")
    ap.add_argument("--n-exact", type=int, default=200, help="postures of the exact vs surrogate comparison")
    ap.add_argument("--json", help="write the figures to this file")
    a = ap.parse_args(argv)
    limit_blas_threads()
    specs = [("myoarm", "myoarm")]
    if not a.no_opensim:
        osim = default_osim_path()
        try:
            from wfs_ros.models.opensim_import import import_opensim

            import_opensim()
        except ImportError as exc:
            print(f"(skipping OpenSim backend: {exc})")
        else:
            if osim.is_file():
                specs.append(("opensim", str(osim)))
            else:
                print(f"(skipping OpenSim backend: {osim} not found)")
    out = {}
    for label, spec in specs:
        for forces in FORCE_MODELS:
            t_build = time.perf_counter()
            model = load_model(spec, forces=forces)
            t_build = time.perf_counter() - t_build
            n = a.n if label == "myoarm" else min(a.n, a.n_exact)
            times = bench(model, n, np.random.default_rng(a.seed))
            out[f"{label}[{forces}]"] = report(f"{label} [{forces}] (build {t_build:.1f}s)", times)
    if len(specs) > 1:
        exact = load_model(specs[1][1])
        t_build = time.perf_counter()
        sur = load_model(specs[1][1], surrogate=True)
        t_build = time.perf_counter() - t_build
        out["surrogate[constant]"] = report(
            f"surrogate [constant] (load {t_build:.1f}s)", bench(sur, a.n, np.random.default_rng(a.seed))
        )
        te, ts = side_by_side(exact, sur, a.n_exact, np.random.default_rng(a.seed + 1))
        print("side by side, same postures:")
        e, s_ = report("  exact opensim [constant]", te), report("  surrogate [constant]", ts)
        print(f"  ratio exact/surrogate p50: {e['p50_ms'] / s_['p50_ms']:.0f}x")
        out["side_by_side"] = {"exact": e, "surrogate": s_, "ratio_p50": e["p50_ms"] / s_["p50_ms"]}
    if a.json:
        out["machine"] = machine_info()
        write_json(a.json, out)


if __name__ == "__main__":
    main()
