#!/usr/bin/env python3
"""Chaos soak of ``wfs_node``: real motion at 100 Hz through the node process while faults hit it.

    .venv/bin/python scripts/chaos.py --minutes 30          # the full soak
    .venv/bin/python scripts/chaos.py --minutes 0.75        # what tests/ros/test_chaos.py runs

The parties of scripts/benchmarks/soak.py (the node process with config/wfs.yaml and
``input_timeout`` 0.5 s, the looped, restamped player of the bundled recording, and this process,
a healthy reliable subscriber counting every input and answer); every ``--fault-every`` s (random
jitter, ``--seed``) one fault, in turn:

* ``player_restart``: the player stops (SIGINT) and a new one starts (new stamps);
* ``input_pause``: the player freezes (SIGSTOP) for 2 s, then goes on (the node answers
  STATUS_INPUT_STALE meanwhile);
* ``subscriber_freeze_die``: a reliable subscriber of ``~/capacity`` and ``~/wfs`` joins, freezes
  (SIGSTOP) for 3 s and is killed (SIGKILL);
* ``cpu_hog``: a busy process for 3 s (on a 2-core machine: the other core);
* ``params``: runtime parameter changes, valid (``tol`` 1.5 and back) and invalid (``tol`` -1,
  ``constraints`` bogus: each must be refused).

Counts (exit code 1 if one is off): node crashes (it must run throughout and exit 0 on SIGINT),
inputs seen here not answered exactly once (STATUS_INPUT_STALE messages are not answers), answers
without an input, invalid parameter changes accepted, RSS growth after the warm-up
(``--rss-limit-mb``), and, reported: the worst latency (input seen here -> its computed answer
seen here) in the second after each fault ends, and the STATUS_INPUT_STALE messages seen.
Not covered yet: bursts at 1 kHz / 500 Hz, the pose and wrench streams, clock jumps, a corrupted
surrogate cache.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "scripts" / "benchmarks"))

from soak import Collector, stop_node  # noqa: E402

from wfs_ros.apps.demo import INPUT_TOPIC, default_params_file  # noqa: E402
from wfs_ros.bags import BUNDLED_RECORDING  # noqa: E402
from wfs_ros.ros.spinning import wait_until  # noqa: E402

from common import machine_info, pct, write_json  # noqa: E402

FAULTS = ("player_restart", "input_pause", "subscriber_freeze_die", "cpu_hog", "params")
RECOVERY_S = 1.0  # the window after a fault whose worst latency is reported
SUBSCRIBER = """
import rclpy, sys
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet
rclpy.init()
n = rclpy.create_node("wfs_chaos_subscriber")
q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
n.create_subscription(WrenchCapacity, "/wfs_node/capacity", lambda m: None, q)
n.create_subscription(WrenchFeasibleSet, "/wfs_node/wfs", lambda m: None, q)
print("ready", flush=True)
rclpy.spin(n)
"""


class ChaosCollector(Collector):
    """The soak's counts, the STATUS_INPUT_STALE messages apart, and when each latency was seen."""

    def __init__(self, domain: int):
        from wfs_msgs.msg import WrenchCapacity

        self.stale_code = WrenchCapacity.STATUS_INPUT_STALE
        self.stale = 0
        self.seen_latency: list[tuple[float, float]] = []  # (monotonic s, latency s)
        super().__init__(domain)

    def _on_out(self, m):
        if m.status == self.stale_code:
            with self.lock:
                self.stale += 1
            return
        n = len(self.latency)
        super()._on_out(m)
        with self.lock:
            if len(self.latency) > n:
                self.seen_latency.append((time.monotonic(), self.latency[-1]))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=30.0)
    p.add_argument("--fault-every", type=float, default=20.0, help="mean s between faults (default 20)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--warmup-s", type=float, default=10.0, help="s of playback before the first fault and RSS baseline")
    p.add_argument("--rss-limit-mb", type=float, default=20.0)
    p.add_argument("--domain-id", type=int, default=int(os.environ.get("WFS_CHAOS_DOMAIN_ID", "58")))
    p.add_argument("--json", default=None, metavar="PATH")
    p.add_argument("--log", default=None, metavar="PATH", help="node log file (default: a temp file)")
    return p


class Chaos:
    """The processes of one run and the faults on them."""

    def __init__(self, args, env: dict, tmp: Path):
        self.args, self.env, self.tmp = args, env, tmp
        self.rng = random.Random(args.seed)
        self.player: subprocess.Popen | None = None
        self.refused_invalid = self.accepted_invalid = 0

    def start_player(self) -> None:
        cmd = [sys.executable, "-m", "wfs_ros.apps.playback.player", str(BUNDLED_RECORDING), "--topic", INPUT_TOPIC]
        cmd += ["--loop", "--restamp", "--wait-subscribers", "3", "--wait-timeout", "60"]
        self.player = subprocess.Popen(cmd, env=self.env, cwd=str(REPO), stdout=subprocess.DEVNULL)

    def stop_player(self) -> None:
        if self.player is not None and self.player.poll() is None:
            self.player.send_signal(signal.SIGCONT)
            self.player.send_signal(signal.SIGINT)
            try:
                self.player.wait(20)
            except subprocess.TimeoutExpired:
                self.player.kill()
                self.player.wait(5)

    def fault(self, name: str) -> None:
        getattr(self, name)()

    def player_restart(self) -> None:
        self.stop_player()
        self.start_player()

    def input_pause(self) -> None:
        assert self.player is not None
        self.player.send_signal(signal.SIGSTOP)
        time.sleep(2.0)
        self.player.send_signal(signal.SIGCONT)

    def subscriber_freeze_die(self) -> None:
        sub = subprocess.Popen(
            [sys.executable, "-c", SUBSCRIBER], env=self.env, cwd=str(REPO), stdout=subprocess.PIPE, text=True
        )
        try:
            assert sub.stdout is not None
            sub.stdout.readline()  # "ready"
            time.sleep(1.0)
            sub.send_signal(signal.SIGSTOP)
            time.sleep(3.0)
        finally:
            sub.kill()
            sub.wait(10)

    def cpu_hog(self) -> None:
        hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
        time.sleep(3.0)
        hog.kill()
        hog.wait(5)

    def params(self) -> None:
        from wfs_ros.apps.params_client import ParamClient

        client = ParamClient("/wfs_node", timeout_s=10.0, domain=self.args.domain_id)
        try:
            for name, value, valid in (("tol", "1.5", True), ("tol", "-1.0", False), ("constraints", "bogus", False)):
                ok, _reason = client.set(name, value)
                if not valid:
                    self.refused_invalid += int(not ok)
                    self.accepted_invalid += int(ok)
            client.set("tol", "1.0")
        finally:
            client.close()


def run(args) -> dict:
    import psutil

    from wfs_ros.ros.dds import loopback_env

    tmp = Path(tempfile.mkdtemp(prefix="wfs_chaos_"))
    env = loopback_env(dict(os.environ, ROS_DOMAIN_ID=str(args.domain_id), PYTHONUNBUFFERED="1"), tmp)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    os.environ.update({k: env[k] for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "AMENT_PREFIX_PATH")})
    os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTRTPS_DEFAULT_PROFILES_FILE"]
    log_path = Path(args.log) if args.log else tmp / "wfs_node.log"
    cmd = [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(default_params_file())]
    cmd += ["-p", "input_timeout:=0.5"]
    failures: list[str] = []
    chaos = Chaos(args, env, tmp)
    faults: list[dict] = []
    rss: list[tuple[float, float]] = []
    with open(log_path, "w") as log:
        node = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO))
    col = ChaosCollector(args.domain_id)
    node_rc = None
    try:
        wait_until(lambda: col.sub_out.get_publisher_count() >= 1, 180.0, "the node's output", node, RuntimeError)
        pnode = psutil.Process(node.pid)
        chaos.start_player()
        wait_until(lambda: len(col.inputs) > 0, 90.0, "the first input", node, RuntimeError)
        t0 = time.monotonic()
        next_fault = t0 + args.warmup_s
        k = 0
        while time.monotonic() - t0 < 60.0 * args.minutes:
            if node.poll() is not None:
                failures.append(f"node exited with code {node.returncode} (see {log_path})")
                break
            rss.append((time.monotonic() - t0, pnode.memory_info().rss / 1e6))
            if time.monotonic() >= next_fault:
                name = FAULTS[k % len(FAULTS)]
                k += 1
                t_start = time.monotonic()
                chaos.fault(name)
                faults.append({"fault": name, "t_s": t_start - t0, "end": time.monotonic()})
                next_fault = time.monotonic() + args.fault_every * chaos.rng.uniform(0.5, 1.5)
            time.sleep(0.2)
        chaos.stop_player()
        try:
            wait_until(lambda: all(s in col.answers for s in col.inputs), 30.0, "an answer to every input")
        except AssertionError as exc:
            failures.append(str(exc))
    finally:
        chaos.stop_player()
        node_rc = stop_node(node)
        col.close()
    if node_rc != 0:
        failures.append(f"node exit code {node_rc} (see {log_path})")
    with col.lock:
        inputs, answers = dict(col.inputs), dict(col.answers)
        seen = list(col.seen_latency)
        stale = col.stale
    missing = [s for s in inputs if s not in answers]
    multi = [s for s, n in answers.items() if n > 1]
    extra = [s for s in answers if s not in inputs]
    if missing or multi or extra:
        failures.append(
            f"{len(missing)} inputs without an answer, {len(multi)} answered more than once, "
            f"{len(extra)} answers without an input"
        )
    if chaos.accepted_invalid:
        failures.append(f"{chaos.accepted_invalid} invalid parameter changes accepted")
    t = np.array([a for a, _ in rss])
    mb = np.array([b for _, b in rss])
    after = mb[t >= args.warmup_s]
    growth = float(np.median(after[-10:]) - np.median(after[:10])) if len(after) >= 20 else math.nan
    if not growth < args.rss_limit_mb:
        failures.append(f"node RSS growth {growth:.1f} MB after the warm-up (limit {args.rss_limit_mb:g} MB)")
    lat = np.array([x for _, x in seen])
    for f in faults:
        window = [x for ts, x in seen if f["end"] <= ts < f["end"] + RECOVERY_S]
        f["worst_latency_after_ms"] = 1e3 * max(window) if window else math.nan
        del f["end"]
    return {
        "minutes": args.minutes,
        "seed": args.seed,
        "node_exit_code": node_rc,
        "inputs_seen": len(inputs),
        "answers": sum(answers.values()),
        "not_answered_once": len(missing) + len(multi),
        "answers_without_input": len(extra),
        "input_stale_messages": stale,
        "invalid_params_refused": chaos.refused_invalid,
        "invalid_params_accepted": chaos.accepted_invalid,
        "rss_growth_mb": growth,
        "latency_p50_ms": 1e3 * pct(lat, 50),
        "latency_p99_ms": 1e3 * pct(lat, 99),
        "faults": faults,
        "failures": failures,
        "node_log": str(log_path),
        "machine": machine_info(),
    }


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        s = run(args)
    except Exception as exc:  # noqa: BLE001 - reported, exit 1
        print(f"chaos: FAILED: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    print(
        f"chaos: {s['minutes']:g} min, {len(s['faults'])} faults; inputs {s['inputs_seen']}, not answered once "
        f"{s['not_answered_once']}, answers without input {s['answers_without_input']}, input_stale messages "
        f"{s['input_stale_messages']}; RSS growth {s['rss_growth_mb']:.1f} MB; latency p50 {s['latency_p50_ms']:.1f} ms "
        f"p99 {s['latency_p99_ms']:.1f} ms; load {s['machine']['loadavg']}",
        flush=True,
    )
    for f in s["faults"]:
        print(
            f"  {f['t_s']:7.1f} s  {f['fault']:<22s} worst latency in the next second {f['worst_latency_after_ms']:.1f} ms"
        )
    if args.json:
        write_json(args.json, s, indent=2)
    for f in s["failures"]:
        print(f"chaos: FAILED: {f}", file=sys.stderr, flush=True)
    print("chaos: ok" if not s["failures"] else "chaos: FAILED", flush=True)
    return 1 if s["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
