"""scripts/benchmarks/common.py, and the benchmarks beside it using it instead of their own copies."""

from __future__ import annotations

import ast
import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "scripts" / "benchmarks"
SCRIPTS = sorted(p for p in BENCH.glob("*.py") if p.name != "common.py")

_spec = importlib.util.spec_from_file_location("bench_common", BENCH / "common.py")
assert _spec is not None and _spec.loader is not None
common = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(common)


def test_percentiles():
    assert math.isnan(common.pct([], 50))
    assert common.pct([3.0, 1.0, 2.0], 50) == 2.0
    s = common.percentiles(np.array([0.001, 0.002, 0.003]), (50, 90), scale=1e3)
    assert s == pytest.approx({"p50": 2.0, "p90": 2.8, "max": 3.0})
    assert all(math.isnan(v) for v in common.percentiles([]).values())


def test_machine_info_keeps_the_start_load():
    start = [9.0, 8.0, 7.0]
    m = common.machine_info(start)
    assert m["loadavg_at_start"] == start and len(m["loadavg"]) == 3
    assert m["cpus"] >= 1 and 1 <= m["cpus_usable"] <= m["cpus"]
    assert common.load_line(m).startswith("load average 9.0 -> ")
    assert "loadavg_at_start" not in common.machine_info()


def test_write_json_numpy_and_directories(tmp_path):
    out = common.write_json(tmp_path / "a" / "b.json", {"x": np.float64(1.5), "v": np.arange(3), "p": tmp_path})
    assert json.loads(out.read_text()) == {"x": 1.5, "v": [0, 1, 2], "p": str(tmp_path)}


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.name)
def test_benchmarks_share_common_and_the_conventions_defaults(path):
    tree = ast.parse(path.read_text())
    own = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)} & {"pct", "_pct", "percentiles"}
    assert not own, f"{path.name} defines {own}: use common"
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and getattr(call.func, "attr", "") == "add_argument"):
            continue
        flags = [a.value for a in call.args if isinstance(a, ast.Constant)]
        if "--tol" in flags or "--constraints" in flags:
            default = next(k.value for k in call.keywords if k.arg == "default")
            assert not isinstance(default, ast.Constant), f"{path.name} {flags}: default from wfs_ros.conventions"
