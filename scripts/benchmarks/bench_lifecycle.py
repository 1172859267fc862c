#!/usr/bin/env python3
"""Lifecycle transition times of ``wfs_managed_node``: the client's round trip of each transition.

    .venv/bin/python scripts/benchmarks/bench_lifecycle.py --cycles 5 --json out/bench_lifecycle.json

One node process (config/wfs.yaml, its own ``--domain-id``, the loopback DDS profile); ``--cycles``
times configure -> activate -> deactivate -> cleanup, then shutdown, each through
:class:`wfs_ros.apps.lifecycle_client.LifecycleClient`.  Prints p50 and max per transition (the
first configure apart: it loads the kernels' cache), the machine and its load.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from wfs_ros.apps.demo import default_params_file
from wfs_ros.ros.dds import loopback_env

from common import machine_info, percentiles, write_json

REPO = Path(__file__).resolve().parents[2]
CYCLE = ("configure", "activate", "deactivate", "cleanup")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--cycles", type=int, default=5)
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("WFS_BENCH_DOMAIN_ID", "59")))
    p.add_argument("--json", default=None, metavar="PATH")
    args = p.parse_args(argv)
    load0 = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="wfs_bench_lifecycle_"))
    env = loopback_env(dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id)), tmp)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "FASTRTPS_DEFAULT_PROFILES_FILE")})
    cmd = [sys.executable, "-m", "wfs_ros.ros.managed", "--ros-args", "--params-file", str(default_params_file())]
    with open(tmp / "node.log", "w") as log:
        node = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
    from wfs_ros.apps.lifecycle_client import LifecycleClient

    times: dict[str, list[float]] = {"first_configure": []}
    client = LifecycleClient("/wfs_node", timeout_s=300.0, domain=args.domain_id)
    try:
        for k in range(args.cycles):
            for t in CYCLE:
                ok, state, dt = client.set(t)
                if not ok:
                    print(f"bench_lifecycle: {t} failed (now {state}); log {tmp / 'node.log'}", file=sys.stderr)
                    return 1
                times.setdefault("first_configure" if (k, t) == (0, "configure") else t, []).append(dt)
        ok, state, dt = client.set("shutdown")
        times["shutdown"] = [dt]
        rc = node.wait(60)
    finally:
        client.close()
        if node.poll() is None:
            node.kill()
    summary = {
        "cycles": args.cycles,
        "node_exit_code": rc,
        "transitions_ms": {k: percentiles(v, (50,), scale=1e3) | {"n": len(v)} for k, v in times.items()},
        "machine": machine_info(load0),
    }
    for k, v in summary["transitions_ms"].items():
        print(f"  {k:<16s} p50 {v['p50']:8.1f} ms  max {v['max']:8.1f} ms  (n {v['n']})")
    print(f"  load {summary['machine']['loadavg_at_start']} -> {summary['machine']['loadavg']}; node exit {rc}")
    if args.json:
        write_json(args.json, summary, indent=2)
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
