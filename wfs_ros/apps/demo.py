"""``wfs_demo``: the README's main job, end to end over real DDS.

1. starts the node process (``python -m wfs_ros.ros.node --ros-args --params-file config/wfs.yaml
   -p rerun:=file:OUT/wfs_demo.rrd``) on the embedded MyoArm model;
2. plays the bundled recording (``wfs_ros/data/recordings/paper_postures``, 100 Hz, ~30 s)
   through it with the player process (``--restamp``: current stamps, recorded intervals);
3. collects, in this process, every input message, every WrenchCapacity answer (``~/capacity``)
   and every WrenchFeasibleSet answer (``~/wfs``, the full polytope);
4. stops the node (SIGINT: the .rrd is finalised) and prints a summary.

All three processes use the demo's own ``ROS_DOMAIN_ID`` (``--domain-id``, default 42) and
the loopback DDS profile of :mod:`wfs_ros.ros.dds` (``OUT/wfs_fastdds_loopback.xml``: discovery
and UDP on 127.0.0.1 only): none of them listens on a non-loopback address (:func:`child_environment`).  Exit code 0 when every input stamp got
exactly one answer, at least one cycle was computed, the node exited cleanly and the .rrd was
written; 1 otherwise.

The newest-only policy: when a cycle (~0.1-0.2 s cold) is slower than the input (100 Hz), the
messages that arrive meanwhile are answered ``superseded``; the summary reports how many.

"GH constraint active" in the summary: a computed cycle where at least one polytope vertex's
GH joint reaction force lies on a GH limit, i.e. on the non-dislocation polygon
(``max_j C_j . F_GF >= -1e-5 |F_GF|``, C = the polygon rows of wfs_ros.core.constraints.GHCone)
or at the compression limit (``-F_GF,x >= f_max (1 - 1e-6)``).  Such a vertex is a maximal
force that the GH constraint (not only the muscles) limits.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .. import enable_crash_tracebacks, limit_blas_threads
from ..conventions import NAMED_DIRECTIONS, Status
from ..ros.spinning import SpinningNode, wait_until

PKG = Path(__file__).resolve().parents[1]
DEFAULT_BAG = PKG / "data" / "recordings" / "paper_postures"
INPUT_TOPIC = "/joint_states"  # the node's relative input topic in the root namespace
OUTPUT_TOPIC = "/wfs_node/wfs"
CAPACITY_TOPIC = "/wfs_node/capacity"


def default_params_file() -> Path:
    repo = PKG.parent / "config" / "wfs.yaml"
    if repo.is_file():
        return repo
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("wfs_ros")) / "config" / "wfs.yaml"
    except Exception:  # noqa: BLE001 - no installed share directory: the repository's config
        return repo


def child_environment(domain: int, directory) -> dict:
    """Environment of the demo's processes: the demo's ``ROS_DOMAIN_ID`` and the loopback DDS
    profile of :mod:`wfs_ros.ros.dds` (written into ``directory``; it restricts discovery to this
    host), so that no process of the demo listens on a non-loopback address."""
    from ..ros.dds import loopback_env

    env = loopback_env(os.environ, directory)
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = str(PKG.parent) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="wfs_demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out", help="output directory for wfs_demo.rrd and summary.json (default out/)")
    p.add_argument("--bag", default=str(DEFAULT_BAG), help="JointState bag to play (default: the bundled recording)")
    p.add_argument("--params-file", default=None, help="node parameters (default config/wfs.yaml)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument(
        "--domain-id",
        type=int,
        default=int(os.environ.get("WFS_DEMO_DOMAIN_ID", "42")),
        help="ROS_DOMAIN_ID of the demo's processes (default 42, env WFS_DEMO_DOMAIN_ID)",
    )
    p.add_argument("--no-rerun", action="store_true", help="do not write the .rrd")
    p.add_argument("--timeout", type=float, default=90.0, help="startup / drain timeout, s (default 90)")
    return p


class _Collector(SpinningNode):
    """Checking subscriber: every input and every answer, with this process's receive times."""

    def __init__(self, domain: int):
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from wfs_msgs.msg import WrenchCapacity, WrenchFeasibleSet

        super().__init__("wfs_demo_checker", domain)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE)
        self.inputs: dict[int, float] = {}
        self.answers: list[tuple[float, object]] = []
        self.capacities: list[tuple[float, object]] = []
        self.sub_in = self.node.create_subscription(JointState, INPUT_TOPIC, self._on_in, qos)
        self.sub_out = self.node.create_subscription(WrenchFeasibleSet, OUTPUT_TOPIC, self._on_out, qos)
        self.sub_cap = self.node.create_subscription(WrenchCapacity, CAPACITY_TOPIC, self._on_cap, qos)
        self.start()

    def _on_in(self, m):
        with self.lock:
            self.inputs.setdefault(self.stamp_ns(m), time.monotonic())

    def _on_out(self, m):
        with self.lock:
            self.answers.append((time.monotonic(), m))

    def _on_cap(self, m):
        with self.lock:
            self.capacities.append((time.monotonic(), m))


def gh_limit_vertices(msg, rows, f_max, cone: bool, comp: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex of an answer: (on the non-dislocation polygon, at the compression limit)."""
    if not len(msg.jrf_gf):
        return np.zeros(0, bool), np.zeros(0, bool)
    F = np.asarray(msg.jrf_gf, dtype=float).reshape(-1, 3)
    on_cone = np.zeros(len(F), bool)
    on_comp = np.zeros(len(F), bool)
    if cone and rows is not None:
        on_cone = (F @ rows.T).max(axis=1) >= -1e-5 * np.linalg.norm(F, axis=1)
    if comp:
        on_comp = -F[:, 0] >= f_max * (1 - 1e-6)
    return on_cone, on_comp


def _pct(a, p):
    return float(np.percentile(a, p)) if len(a) else float("nan")


def _status_name(code: int) -> str:
    try:
        return Status.from_code(code).value
    except KeyError:
        return str(code)


def read_options(params: Path):
    """The node's capacity options for a parameter file (defaults and checks of the node's
    parameter table); raises ValueError with the reason."""
    import yaml

    from ..ros.param_table import PARAMETERS, build_runtime_config

    values = {p.name: p.default for p in PARAMETERS}
    try:
        doc = yaml.safe_load(params.read_text()) or {}
        for v in doc.values():
            values.update((v or {}).get("ros__parameters", {}))
    except (OSError, yaml.YAMLError, AttributeError, TypeError) as exc:
        raise ValueError(f"cannot parse {params}: {exc}") from exc
    try:
        return build_runtime_config(values).options
    except (ValueError, TypeError) as exc:
        raise ValueError(f"bad parameters in {params}: {exc}") from exc


def start_node(params: Path, rrd: Path | None, env: dict, log_path: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "wfs_ros.ros.node", "--ros-args", "--params-file", str(params)]
    if rrd is not None:
        cmd += ["-p", f"rerun:=file:{rrd}"]
    print("wfs_demo: starting the node: " + " ".join(cmd[1:]), flush=True)
    with open(log_path, "w") as log:
        return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def wait_for_node(col: _Collector, node: subprocess.Popen, timeout: float, log_path: Path) -> None:
    try:
        wait_until(
            lambda: col.sub_out.get_publisher_count() >= 1 and col.sub_cap.get_publisher_count() >= 1,
            timeout,
            "the node",
            node,
            RuntimeError,
            0.02,
        )
    except RuntimeError as exc:
        raise RuntimeError(f"{exc} (see {log_path}):\n" + log_path.read_text()[-2000:]) from None


def play(bag: Path, args, env: dict, duration_s: float) -> dict:
    """Runs the player process; returns its JSON summary (``sent``, ``duration_s``, ...)."""
    cmd = [
        sys.executable,
        "-m",
        "wfs_ros.apps.playback.player",
        str(bag),
        "--topic",
        INPUT_TOPIC,
        "--rate",
        str(args.rate),
        "--restamp",
        "--wait-subscribers",
        "3",  # the node's reliable and best-effort input subscriptions, and the checker
        "--wait-timeout",
        str(args.timeout),
        "--json",
    ]
    t0 = time.monotonic()
    timeout = duration_s / max(args.rate, 1e-3) + args.timeout
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError(f"player failed with code {p.returncode}: {p.stderr.strip()}")
    stats = {"duration_s": time.monotonic() - t0}
    for line in p.stdout.splitlines():
        if line.startswith("{"):
            stats.update(json.loads(line))
    return stats


def wait_for_answers(col: _Collector, sent: int, timeout: float, node: subprocess.Popen) -> list[str]:
    """Waits until every input seen has an answer; returns the failure, if any."""

    def done():
        with col.lock:
            inputs, answers, caps = set(col.inputs), list(col.answers), list(col.capacities)
        stamps = SpinningNode.stamp_ns
        return len(inputs) >= sent and all({stamps(a) for _, a in x} >= inputs for x in (answers, caps))

    try:
        wait_until(done, timeout, "an answer to every input", node, RuntimeError, 0.05)
        return []
    except RuntimeError as exc:
        with col.lock:
            n_in, n_ans = len(col.inputs), len(col.answers)
        return [f"not every input answered: {n_in} inputs seen, {n_ans} answers ({exc})"]


def stop_node(node: subprocess.Popen) -> tuple[int, list[str]]:
    """SIGINT (the node finalises the .rrd); exit code and failures."""
    if node.poll() is not None:
        return node.returncode, []
    node.send_signal(signal.SIGINT)
    try:
        return node.wait(30), []
    except subprocess.TimeoutExpired:
        node.kill()
        return node.wait(5), ["node did not stop on SIGINT"]


def _stamp_failures(inputs: dict, answers: list, topic: str) -> list[str]:
    """Every input stamp answered exactly once on ``topic``, and nothing else."""
    stamp = SpinningNode.stamp_ns
    per_stamp: dict[int, int] = {}
    for _, m in answers:
        per_stamp[stamp(m)] = per_stamp.get(stamp(m), 0) + 1
    missing = [s for s in inputs if s not in per_stamp]
    multi = [s for s, n in per_stamp.items() if n > 1]
    extra = [s for s in per_stamp if s not in inputs]
    if not (missing or multi or extra):
        return []
    order = sorted(inputs)
    where = [order.index(s_) for s_ in missing[:5]]
    return [
        f"{topic} stamps: {len(missing)} unanswered (input index {where} of {len(order)}), "
        f"{len(multi)} answered more than once, {len(extra)} answers without an input"
    ]


def summarise(
    inputs: dict, answers: list, sent: int, play_s: float, opts, capacities: list | None = None
) -> tuple[dict, list[str]]:
    """The summary's figures and the failures they show (every input answered exactly once on
    ``~/wfs`` and on ``~/capacity``, at least one computed cycle)."""
    from ..core.constraints import GHCone

    failures = []
    stamp = SpinningNode.stamp_ns
    if sent and len(inputs) != sent:
        failures.append(f"the checker saw {len(inputs)} of {sent} inputs")
    wfs_fail = _stamp_failures(inputs, answers, OUTPUT_TOPIC)
    cap_fail = [] if capacities is None else _stamp_failures(inputs, capacities, CAPACITY_TOPIC)
    failures += wfs_fail + cap_fail
    missing = bool(wfs_fail or cap_fail)
    counts: dict[str, int] = {}
    for _, m in answers:
        k = _status_name(m.status)
        counts[k] = counts.get(k, 0) + 1
    comp = [(t, m) for t, m in answers if Status.from_code(m.status).has_geometry]
    if not comp:
        failures.append("no cycle was computed")
    names = list(NAMED_DIRECTIONS)
    caps = np.array([list(m.named_capacities) for _, m in comp]) if comp else np.zeros((0, len(names)))
    rows = GHCone(opts.ratio_cc, opts.ratio_ap, int(opts.sides), opts.polygon).rows_gf()
    use_cone, use_comp = opts.constraints != "none", opts.constraints == "disloc+comp"
    per_v = [gh_limit_vertices(m, rows, opts.f_max, use_cone, use_comp) for _, m in comp]
    rate = (lambda n: n / play_s) if play_s and math.isfinite(play_s) and play_s > 0 else (lambda n: float("nan"))
    lat = np.array([t - inputs[stamp(m)] for t, m in comp if stamp(m) in inputs])
    ctime = np.array([m.compute_time for _, m in comp])
    summary = {
        "inputs": len(inputs),
        "sent": sent,
        "answers": len(answers),
        "capacity_answers": None if capacities is None else len(capacities),
        "one_answer_per_stamp": not missing,
        "computed": len(comp),
        "warm": sum(m.warm_start for _, m in comp),
        "superseded": counts.get(Status.SUPERSEDED, 0),
        "statuses": counts,
        "duration_s": play_s,
        "input_rate_hz": rate(len(inputs)),
        "rate_hz": rate(len(comp)),
        "latency_p50_s": _pct(lat, 50),
        "latency_p99_s": _pct(lat, 99),
        "compute_p50_s": _pct(ctime, 50),
        "compute_p99_s": _pct(ctime, 99),
        "capacity_min": {k: float(np.nanmin(caps[:, j])) if len(caps) else None for j, k in enumerate(names)},
        "capacity_max": {k: float(np.nanmax(caps[:, j])) if len(caps) else None for j, k in enumerate(names)},
        "constraints": opts.constraints,
        "f_max": opts.f_max,
        "gh_cone_share": sum(bool(a.any()) for a, _ in per_v) / len(comp) if comp else None,
        "gh_compression_share": sum(bool(b.any()) for _, b in per_v) / len(comp) if comp else None,
        "gh_active_share": sum(bool((a | b).any()) for a, b in per_v) / len(comp) if comp else None,
        "gh_limit_vertex_share": float(np.mean([np.mean(a | b) for a, b in per_v if len(a)])) if per_v else math.nan,
    }
    return summary, failures


def summary_lines(s: dict, rrd: Path | None, node_log: Path) -> list[str]:
    def pct(x):
        return 100.0 * x if x is not None else float("nan")

    lines = [
        "",
        "wfs_demo summary",
        f"  inputs           {s['inputs']} JointState messages at {s['input_rate_hz']:.1f} Hz over "
        f"{s['duration_s']:.1f} s (player sent {s['sent']})",
        f"  answers          {s['answers']} on ~/wfs, {s['capacity_answers']} on ~/capacity (one per input stamp "
        f"on each: {'yes' if s['one_answer_per_stamp'] else 'NO'})",
        f"  computed cycles  {s['computed']} ({s['rate_hz']:.1f} Hz); superseded {s['superseded']} "
        f"({100.0 * s['superseded'] / max(s['answers'], 1):.1f} % of inputs: newest-only, a cycle is slower "
        "than the input)",
        "  statuses         " + ", ".join(f"{k} {v}" for k, v in sorted(s["statuses"].items())),
        f"  latency          input received -> answer received (this process): p50 "
        f"{1e3 * s['latency_p50_s']:.1f} ms, p99 {1e3 * s['latency_p99_s']:.1f} ms",
        f"  compute time     p50 {1e3 * s['compute_p50_s']:.1f} ms, p99 {1e3 * s['compute_p99_s']:.1f} ms "
        f"(warm cycles {s['warm']})",
        "  capacity (N)     min / max over computed cycles, along the thorax frame's named directions:",
    ]
    for k in NAMED_DIRECTIONS:
        lo, hi = s["capacity_min"][k], s["capacity_max"][k]
        lines.append(f"    {k:>6s}  {math.nan if lo is None else lo:8.1f} / {math.nan if hi is None else hi:8.1f}")
    lines += [
        f"  GH constraint active in {pct(s['gh_active_share']):.1f} % of computed cycles (non-dislocation "
        f"polygon {pct(s['gh_cone_share']):.1f} %, compression limit {s['f_max']:g} N "
        f"{pct(s['gh_compression_share']):.1f} %)",
        "    = cycles where at least one polytope vertex's GH JRF lies on a GH limit (constraints "
        f"'{s['constraints']}'); on average {100.0 * s['gh_limit_vertex_share']:.1f} % of a polytope's vertices do",
        f"  rerun            {rrd if rrd is not None else 'off'}"
        + (f" ({rrd.stat().st_size / 1e6:.1f} MB)" if rrd is not None and rrd.is_file() else ""),
        f"  node log         {node_log}",
    ]
    return lines


def main(argv=None) -> int:
    enable_crash_tracebacks()
    args = _parser().parse_args(argv)
    limit_blas_threads()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    params = Path(args.params_file) if args.params_file else default_params_file()
    if not params.is_file():
        print(f"wfs_demo: error: parameter file {params} not found", file=sys.stderr)
        return 1
    bag = Path(args.bag)
    env = child_environment(args.domain_id, out)
    # this process (the checking subscriber) uses the same DDS settings as its children
    for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_DOMAIN_ID", "AMENT_PREFIX_PATH", "FASTRTPS_DEFAULT_PROFILES_FILE"):
        os.environ[k] = env[k]
    for k in ("ROS_STATIC_PEERS", "FASTDDS_DEFAULT_PROFILES_FILE"):
        os.environ.pop(k, None)
    from ..bags.bag import bag_info

    try:
        info = bag_info(bag)
    except Exception as exc:  # noqa: BLE001 - any unreadable bag: one line on stderr
        print(f"wfs_demo: error: cannot read bag {bag}: {exc}", file=sys.stderr)
        return 1
    try:
        opts = read_options(params)
    except ValueError as exc:
        print(f"wfs_demo: error: {exc}", file=sys.stderr)
        return 1
    rrd = None if args.no_rerun else (out / "wfs_demo.rrd").resolve()
    if rrd is not None and rrd.exists():
        rrd.unlink()
    node_log = out / "wfs_node.log"
    print(
        f"wfs_demo: ROS_DOMAIN_ID={args.domain_id}, localhost discovery; bag {bag} "
        f"({info.message_count} messages, {info.duration_s:.1f} s)",
        flush=True,
    )
    failures: list[str] = []
    t_start = time.monotonic()
    node = start_node(params, rrd, env, node_log)
    col = _Collector(args.domain_id)
    sent, play_s = 0, float("nan")
    try:
        wait_for_node(col, node, args.timeout, node_log)
        print(f"wfs_demo: node up after {time.monotonic() - t_start:.1f} s; playing at rate {args.rate:g}", flush=True)
        player = play(bag, args, env, info.duration_s)
        sent = int(player.get("sent", info.message_count))
        play_s = float(player["duration_s"])  # the playback itself, without startup
        failures += wait_for_answers(col, sent, min(args.timeout, 20.0), node)
    except Exception as exc:  # noqa: BLE001 - reported in the summary as a failure
        failures.append(str(exc))
    finally:
        node_rc, stop_failures = stop_node(node)
        failures += stop_failures
        col.close()
    if node_rc != 0:
        failures.append(f"node exit code {node_rc} (see {node_log})")
    with col.lock:
        inputs, answers, caps = dict(col.inputs), list(col.answers), list(col.capacities)
    summary, problems = summarise(inputs, answers, sent, play_s, opts, caps)
    failures += problems
    if rrd is not None and not (rrd.is_file() and rrd.stat().st_size > 0):
        failures.append(f"{rrd} was not written")
    print("\n".join(summary_lines(summary, rrd, node_log)), flush=True)
    summary.update(rrd=str(rrd) if rrd is not None else None, failures=failures)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    if failures:
        for f in failures:
            print(f"wfs_demo: FAILED: {f}", file=sys.stderr)
        return 1
    print("wfs_demo: ok", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
