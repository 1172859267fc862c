#!/usr/bin/env python3
"""Atlas throughput: a serial loop, Ray with 1 and 2 workers, warm-ordered vs shuffled chunks.

Every measurement runs the same chunks (MyoArm, disloc+comp, tol 1 N, 26 sphere directions plus
the six named ones, GH-constrained and unconstrained WFS per posture) and writes each finished
chunk as a parquet part, as ``wfs atlas`` does; the clock runs from the first chunk submitted to
the last part written (Ray start-up and worker warm-up are reported separately).

* serial: the chunks one after another in this process (no Ray);
* ray1 / ray2: a local Ray instance, a pool of 1 and a pool of 2 actors (3 logical CPUs so both
  pools exist side by side; only one computes at a time, on this machine's 2 cores);
* shuffled: the same postures in a random order before chunking (serial), against the
  time-ordered recording and the serpentine grid (shoulder_elv fastest, and with ``order``
  flipped: elv_angle fastest);
* random_cold: 128 random postures (serial), the cost when no posture is near the last one;
* part_write: the driver's CPU and the bytes per row of writing a part of 64 and of 512 real rows.

Workloads: the bundled recording (first ``--postures`` samples, time order) and a 2-degree grid
over elv_angle x shoulder_elv (serpentine).  The modes alternate ``--repeat`` times and the best
run of each counts (the one least disturbed by other load); the worker CPU time per posture is
reported too, and the LPs per posture (the GH-constrained ICHM's; independent of the load, so the
orderings compare by it on a busy machine too) and, for Ray, the share of worker time idle at the
end of a run (the tail: a worker done while another computes its last chunk).  Prints a table and
writes JSON.  The machine is shared: run it under
``flock -x /tmp/wfs_bench.lock`` and compare the ratios of one run.

    flock -x /tmp/wfs_bench.lock .venv/bin/python scripts/benchmarks/bench_atlas.py [--postures 1024] [--json out/bench_atlas.json]

``--grid-sweep 0.5,1,2`` measures only the grid (serial, serpentine against shuffled) at each step.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from wfs_ros import limit_blas_threads
from wfs_ros.atlas import build_spec, payloads
from wfs_ros.atlas.pool import RayPool, SerialPool, init_ray
from wfs_ros.atlas.store import PartStore
from wfs_ros.bags import bundled_recording

from common import load_average, load_line, machine_info, write_json

TARGETS = {"ray1_overhead_max": 0.10, "ray2_speedup_min": 1.8, "warm_vs_shuffled_min": 3.0}
DIRECTIONS = "sphere:26"


def grid_spec(step_deg: float, chunk: int, order=None):
    g = {
        "grid": {
            "elv_angle": [0, 60 - step_deg, step_deg],
            "shoulder_elv": [30, 30 + 16 * step_deg - step_deg, step_deg],
        },
        "fixed": {"elbow_flexion": 90},
    }
    if order:
        g["order"] = order
    return build_spec(["myoarm"], grid=g, directions=DIRECTIONS, chunk_size=chunk)


def recording_spec(n: int, chunk: int):
    """The first ``n`` samples of the bundled recording."""
    spec = build_spec(["myoarm"], bag=bundled_recording(), directions=DIRECTIONS, chunk_size=chunk)
    src = spec.source
    src.q, src.reason = src.q[:n], src.reason[:n]
    src.extra = {k: v[:n] for k, v in src.extra.items()}
    return spec


def shuffled(spec, seed: int = 1):
    """A copy of ``spec`` with the postures permuted before chunking."""
    import copy

    s = copy.copy(spec)
    s.source = copy.copy(spec.source)
    order = np.random.default_rng(seed).permutation(len(spec.source))
    s.source.q = spec.source.q[order]
    s.source.reason = [spec.source.reason[i] for i in order]
    s.source.extra = {k: v[order] for k, v in spec.source.extra.items()}
    return s


def _tree_cpu() -> dict[int, float]:
    """CPU seconds (user + system) of this process and every live descendant, by PID."""
    import psutil

    out = {}
    me = psutil.Process()
    for p in [me, *me.children(recursive=True)]:
        try:
            t = p.cpu_times()
            out[p.pid] = t.user + t.system
        except psutil.Error:
            continue
    return out


def measure(pool, spec, scratch: Path, keep: list | None = None) -> dict:
    """Run every chunk of ``spec`` through ``pool`` with parts written to a fresh directory
    (the chunks' columns are appended to ``keep`` when given)."""
    d = Path(tempfile.mkdtemp(dir=scratch))
    store = PartStore(d, spec)
    write_s = []
    compute_s = [0.0, 0.0]
    pids = set()

    def on_result(key, cols, meta):
        t = time.perf_counter()
        store.write(key, cols)
        write_s.append(time.perf_counter() - t)
        compute_s[0] += meta["seconds"]
        compute_s[1] += meta["cpu_seconds"]
        pids.add(meta["pid"])
        last[meta["pid"]] = time.perf_counter()
        status.extend(cols["status"])
        lps.extend(cols["lp_count"])
        if keep is not None:
            keep.append(cols)

    status: list = []
    lps: list = []
    last: dict = {}  # worker pid -> when its last result arrived
    cpu0 = _tree_cpu()
    t0 = time.perf_counter()
    pool.run(payloads(spec, spec.chunks()), on_result)
    wall = time.perf_counter() - t0
    t_end = t0 + wall
    workers = max(1, getattr(pool, "workers", 1))
    tail_idle = sum(t_end - t for t in last.values()) / (workers * wall)
    cpu1 = _tree_cpu()
    driver_cpu = cpu1.pop(os.getpid(), 0.0) - cpu0.pop(os.getpid(), 0.0)
    others_cpu = sum(v - cpu0.get(pid, 0.0) for pid, v in cpu1.items())
    n = len(status)
    part_bytes = sum(f.stat().st_size for f in (d / "parts").glob("*.parquet"))
    shutil.rmtree(d, ignore_errors=True)
    return {
        "postures": n,
        "chunks": len(write_s),
        "wall_s": wall,
        "postures_per_s": n / wall,
        "worker_s_per_posture": compute_s[0] / max(n, 1),
        "worker_cpu_s_per_posture": compute_s[1] / max(n, 1),
        "driver_write_ms_per_chunk": 1e3 * float(np.mean(write_s)) if write_s else float("nan"),
        "part_bytes_per_posture": part_bytes / max(n, 1),
        "ok_share": float(np.mean([s == "ok" for s in status])) if status else float("nan"),
        "lp_per_posture": float(np.mean(lps)) if lps else float("nan"),
        "tail_idle_share": tail_idle,
        "failed_chunks": len(pool.failed),
        # CPU seconds per posture: this process (driver + serial computation) and its child
        # processes (Ray's gcs, raylet, agents and workers; minus the workers' own computation)
        "driver_cpu_ms_per_posture": 1e3 * driver_cpu / max(n, 1),
        "ray_processes_cpu_ms_per_posture": 1e3
        * (others_cpu - (compute_s[1] if pids - {os.getpid()} else 0.0))
        / max(n, 1),
        "worker_pids": len(pids),
    }


def part_cost(cols_list: list, rows: int, scratch: Path, repeat: int = 10) -> dict:
    """Driver CPU and bytes of writing a part of ``rows`` real rows (computed chunks joined)."""
    cols = {k: np.concatenate([c[k] for c in cols_list])[:rows] for k in cols_list[0]}
    cols["posture"] = np.arange(rows)
    spec = build_spec(["myoarm"], random=rows * repeat, seed=0, directions=DIRECTIONS, chunk_size=rows)
    d = Path(tempfile.mkdtemp(dir=scratch))
    store = PartStore(d, spec)
    t = time.process_time()
    for c in range(repeat):
        store.write((0, c), cols)
    cpu = (time.process_time() - t) / repeat
    size = sum(f.stat().st_size for f in (d / "parts").glob("*.parquet")) / (repeat * rows)
    shutil.rmtree(d, ignore_errors=True)
    return {"rows": rows, "driver_cpu_ms": 1e3 * cpu, "bytes_per_row": size}


def grid_sweep(steps: list[float], chunk: int, repeat: int, json_path: str) -> int:
    """Serpentine against shuffled on the bench grid at each step (serial): worker CPU and LPs."""
    scratch = Path(tempfile.mkdtemp(prefix="wfs_bench_atlas_"))
    load0 = load_average()
    t_all = time.time()
    specs = {st: grid_spec(st, chunk) for st in steps}
    first = specs[steps[0]]
    serial = SerialPool(first.models, first.options, first.directions, first.direction_columns)
    res: dict = {f"{st:g}": {"serpentine": [], "shuffled": []} for st in steps}
    for _ in range(max(1, repeat)):
        for st, spec in specs.items():
            res[f"{st:g}"]["serpentine"].append(measure(serial, spec, scratch))
            res[f"{st:g}"]["shuffled"].append(measure(serial, shuffled(spec), scratch))
    shutil.rmtree(scratch, ignore_errors=True)
    machine = machine_info(load0)
    print(load_line(machine))
    print(f"{'step deg':>9}{'serpentine ms':>15}{'shuffled ms':>13}{'ratio CPU':>11}{'LPs':>8}{'LPs shuffled':>14}")
    summary = {}
    for st, r in res.items():
        cpu = {k: 1e3 * min(x["worker_cpu_s_per_posture"] for x in v) for k, v in r.items()}
        lp = {k: float(np.median([x["lp_per_posture"] for x in v])) for k, v in r.items()}
        summary[st] = {"cpu_ms": cpu, "lp": lp, "ratio_cpu": cpu["shuffled"] / cpu["serpentine"]}
        print(
            f"{st:>9}{cpu['serpentine']:>15.2f}{cpu['shuffled']:>13.2f}{summary[st]['ratio_cpu']:>11.2f}"
            f"{lp['serpentine']:>8.1f}{lp['shuffled']:>14.1f}"
        )
    report = {
        "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t_all)),
        "machine": machine,
        "settings": {"chunk_size": chunk, "repeat": repeat, "directions": DIRECTIONS, "grid": "30 x 16 steps"},
        "results": res,
        "summary": summary,
        "total_s": time.time() - t_all,
    }
    write_json(json_path, report, indent=2)
    return 0


def main() -> int:
    limit_blas_threads()
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--postures", type=int, default=1024, help="samples of the bundled recording")
    ap.add_argument("--chunk-size", type=int, default=64)
    ap.add_argument("--grid-step-deg", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=2, help="alternations of all modes (the best run of each counts)")
    ap.add_argument("--json", default="out/bench_atlas.json")
    ap.add_argument("--grid-sweep", metavar="STEPS", help="only the grid, serpentine vs shuffled at these steps (deg)")
    args = ap.parse_args()
    if args.grid_sweep:
        steps = [float(x) for x in args.grid_sweep.split(",") if x.strip()]
        return grid_sweep(steps, args.chunk_size, args.repeat, args.json)

    scratch = Path(tempfile.mkdtemp(prefix="wfs_bench_atlas_"))
    ray_tmp = tempfile.mkdtemp(prefix="wfs_ray_b_", dir="/tmp")
    load0 = load_average()
    t_all = time.time()
    rec = recording_spec(args.postures, args.chunk_size)
    grid = grid_spec(args.grid_step_deg, args.chunk_size)
    grid_flipped = grid_spec(args.grid_step_deg, args.chunk_size, order=["shoulder_elv", "elv_angle"])
    keys = ("serial", "ray1", "ray2", "recording_shuffled", "grid_serpentine", "grid_flipped", "grid_shuffled")
    res: dict = {k: [] for k in keys}

    serial = SerialPool(rec.models, rec.options, rec.directions, rec.direction_columns)
    import ray

    t = time.perf_counter()
    init_ray(None, 3, temp_dir=ray_tmp)  # 3 logical CPUs: both pools live side by side, one computes at a time
    ray_init_s = time.perf_counter() - t
    try:
        ray1 = RayPool(rec.models, rec.options, rec.directions, rec.direction_columns, workers=1)
        ray2 = RayPool(rec.models, rec.options, rec.directions, rec.direction_columns, workers=2)
        # alternate the modes so that a change in the machine's load hits all of them alike
        kept: list = []
        for i in range(max(1, args.repeat)):
            res["serial"].append(measure(serial, rec, scratch, kept if i == 0 else None))
            res["ray1"].append(measure(ray1, rec, scratch))
            res["ray2"].append(measure(ray2, rec, scratch))
            res["recording_shuffled"].append(measure(serial, shuffled(rec), scratch))
            res["grid_serpentine"].append(measure(serial, grid, scratch))
            res["grid_flipped"].append(measure(serial, grid_flipped, scratch))
            res["grid_shuffled"].append(measure(serial, shuffled(grid), scratch))
        ray1_warm, ray2_warm = ray1.warmup_s, ray2.warmup_s
        ray1.close()
        ray2.close()
    finally:
        ray.shutdown()
        shutil.rmtree(ray_tmp, ignore_errors=True)
    random_cold = measure(serial, build_spec(["myoarm"], random=128, seed=0, directions=DIRECTIONS), scratch)
    parts = [part_cost(kept, n, scratch) for n in (64, 512) if n <= rec.n_postures]
    shutil.rmtree(scratch, ignore_errors=True)

    def best(k):  # the run least disturbed by the other users of the machine
        return float(max(r["postures_per_s"] for r in res[k]))

    def median(k):
        return float(np.median([r["postures_per_s"] for r in res[k]]))

    rates = {k: best(k) for k in keys}
    ratios = {
        "ray1_overhead": 1.0 - rates["ray1"] / rates["serial"],
        "ray2_speedup_over_ray1": rates["ray2"] / rates["ray1"],
        "recording_ordered_vs_shuffled": rates["serial"] / rates["recording_shuffled"],
        "grid_serpentine_vs_shuffled": rates["grid_serpentine"] / rates["grid_shuffled"],
    }
    cpu_ms = {k: 1e3 * float(np.median([r["worker_cpu_s_per_posture"] for r in res[k]])) for k in keys}
    lp = {k: float(np.median([r["lp_per_posture"] for r in res[k]])) for k in keys}
    # the orderings by worker CPU (best run) and by LPs: less disturbed by the other users
    cpu_best = {k: 1e3 * float(min(r["worker_cpu_s_per_posture"] for r in res[k])) for k in keys}
    ratios["recording_ordered_vs_shuffled_cpu"] = cpu_best["recording_shuffled"] / cpu_best["serial"]
    ratios["grid_serpentine_vs_shuffled_cpu"] = cpu_best["grid_shuffled"] / cpu_best["grid_serpentine"]
    ratios["grid_flipped_vs_shuffled_cpu"] = cpu_best["grid_shuffled"] / cpu_best["grid_flipped"]
    ratios["recording_ordered_vs_shuffled_lp"] = lp["recording_shuffled"] / lp["serial"]
    ratios["grid_serpentine_vs_shuffled_lp"] = lp["grid_shuffled"] / lp["grid_serpentine"]
    ratios["grid_flipped_vs_shuffled_lp"] = lp["grid_shuffled"] / lp["grid_flipped"]
    tail = {k: float(np.median([r["tail_idle_share"] for r in res[k]])) for k in ("ray1", "ray2")}
    met = {
        "ray1_overhead": ratios["ray1_overhead"] <= TARGETS["ray1_overhead_max"],
        "ray2_speedup": ratios["ray2_speedup_over_ray1"] >= TARGETS["ray2_speedup_min"],
        "warm_vs_shuffled_recording": ratios["recording_ordered_vs_shuffled"] >= TARGETS["warm_vs_shuffled_min"],
        "warm_vs_shuffled_grid": ratios["grid_serpentine_vs_shuffled"] >= TARGETS["warm_vs_shuffled_min"],
    }
    report = {
        "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t_all)),
        "machine": machine_info(load0),
        "settings": {
            "model": "myoarm",
            "constraints": rec.options["constraints"],
            "tol": rec.options["tol"],
            "directions": DIRECTIONS,
            "chunk_size": args.chunk_size,
            "recording_postures": rec.n_postures,
            "grid_postures": grid.n_postures,
            "grid_step_deg": args.grid_step_deg,
            "repeat": args.repeat,
        },
        "startup_s": {
            "serial_warmup": serial.warmup_s,
            "ray_init": ray_init_s,
            "ray1_pool": ray1_warm,
            "ray2_pool": ray2_warm,
        },
        "results": res,
        "postures_per_s_best": rates,
        "postures_per_s_median": {k: median(k) for k in keys},
        "worker_cpu_ms_per_posture_median": cpu_ms,
        "worker_cpu_ms_per_posture_best": cpu_best,
        "lp_per_posture_median": lp,
        "tail_idle_share_median": tail,
        "random_cold": random_cold,
        "part_write": parts,
        "ratios": ratios,
        "targets": TARGETS,
        "met": met,
        "total_s": time.time() - t_all,
    }
    out = write_json(args.json, report, indent=2)

    print(load_line(report["machine"]))
    print(
        f"{'run':<24}{'postures':>9}{'postures/s':>12}{'worker ms/posture':>19}{'CPU ms/posture':>16}"
        f"{'write ms/chunk':>16}{'LPs/posture':>13}"
    )
    for k in keys:
        for i, r in enumerate(res[k]):
            print(
                f"{k + ' #' + str(i):<24}{r['postures']:>9}{r['postures_per_s']:>12.1f}"
                f"{1e3 * r['worker_s_per_posture']:>19.2f}{1e3 * r['worker_cpu_s_per_posture']:>16.2f}"
                f"{r['driver_write_ms_per_chunk']:>16.2f}{r['lp_per_posture']:>13.1f}"
            )
    for k in ("serial", "ray1", "ray2"):
        r = res[k][-1]
        print(
            f"CPU ms per posture, {k}: driver {r['driver_cpu_ms_per_posture']:.2f}, Ray processes besides the "
            f"computation {r['ray_processes_cpu_ms_per_posture']:.2f}, worker computation {1e3 * r['worker_cpu_s_per_posture']:.2f}"
        )
    print(f"random postures (cold): worker CPU {1e3 * random_cold['worker_cpu_s_per_posture']:.1f} ms/posture")
    for pc in parts:
        print(
            f"a part of {pc['rows']} rows: driver CPU {pc['driver_cpu_ms']:.2f} ms, {pc['bytes_per_row']:.0f} B per row"
        )
    print("best postures/s: " + ", ".join(f"{k} {v:.1f}" for k, v in rates.items()))
    print(
        f"start-up: ray.init {ray_init_s:.1f} s, pool of 1 {ray1_warm:.1f} s, pool of 2 {ray2_warm:.1f} s, "
        f"serial warm-up {serial.warmup_s:.1f} s"
    )
    print(
        f"Ray overhead at 1 worker {100 * ratios['ray1_overhead']:.1f} % (target <= 10 %: {met['ray1_overhead']}); "
        f"2 workers / 1 = {ratios['ray2_speedup_over_ray1']:.2f} (>= 1.8: {met['ray2_speedup']})"
    )
    print(
        f"warm order / shuffled: recording {ratios['recording_ordered_vs_shuffled']:.2f}, "
        f"grid {args.grid_step_deg:g} deg {ratios['grid_serpentine_vs_shuffled']:.2f} (>= 3); by worker CPU: "
        f"recording {ratios['recording_ordered_vs_shuffled_cpu']:.2f}, grid {ratios['grid_serpentine_vs_shuffled_cpu']:.2f}"
        f" (flipped order {ratios['grid_flipped_vs_shuffled_cpu']:.2f}); by LPs: recording "
        f"{ratios['recording_ordered_vs_shuffled_lp']:.2f}, grid {ratios['grid_serpentine_vs_shuffled_lp']:.2f} "
        f"(flipped {ratios['grid_flipped_vs_shuffled_lp']:.2f})"
    )
    print(f"worker time idle at the end of a run (median): 1 worker {tail['ray1']:.1%}, 2 workers {tail['ray2']:.1%}")
    print(f"-> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
