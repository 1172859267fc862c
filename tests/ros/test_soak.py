"""Shortened soak (what CI runs): scripts/benchmarks/soak.py for ~36 s of looped 100 Hz playback through the
node process.  The full 10-minute soak is ``.venv/bin/python scripts/benchmarks/soak.py``.

Asserts the script's own verdict (exit code 0) and, from its JSON summary, the figures it is
based on: the node ran and exited cleanly, its RSS grew by less than 10 MB after the warm-up,
and every input was accounted for (sent = seen = received by the node; one answer each; the
node's diagnostics balance).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import domain_ids
from wfs_ros.conventions import Status

pytestmark = pytest.mark.dds

REPO = Path(__file__).resolve().parents[2]
(DOMAIN,) = domain_ids(1, 82, "WFS_TEST_SOAK_DOMAIN_ID")
MINUTES = float(os.environ.get("WFS_TEST_SOAK_MINUTES", "0.6"))

pytest.importorskip("rclpy")
pytest.importorskip("psutil")
try:
    import wfs_msgs.msg  # noqa: F401 - only checks that the messages are built
except ModuleNotFoundError:
    pytest.skip(f"wfs_msgs not built: run scripts/build_msgs.sh {sys.prefix}", allow_module_level=True)


def test_soak_short(tmp_path):
    out = tmp_path / "soak.json"
    env = dict(os.environ, AMENT_PREFIX_PATH=os.environ.get("AMENT_PREFIX_PATH", sys.prefix))
    p = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "benchmarks" / "soak.py"),
            "--minutes",
            str(MINUTES),
            "--warmup-s",
            "12",
            "--domain-id",
            str(DOMAIN),
            "--json",
            str(out),
            "--log",
            str(tmp_path / "node.log"),
        ],
        env=env,
        cwd=str(REPO),
        capture_output=True,
        text=True,
        timeout=60 * MINUTES + 240,
    )
    print(p.stdout[-3000:])
    assert out.is_file(), p.stdout[-3000:] + p.stderr[-3000:]
    s = json.loads(out.read_text())
    assert p.returncode == 0, (s["failures"], p.stderr[-3000:])
    assert not s["failures"]
    assert s["sent"] and s["sent"] == s["inputs_seen"] == s["node_received"] == s["answers"]
    assert s["node_answered"] + s["node_not_answered"] == s["node_received"] and s["node_in_flight"] == 0
    assert s["sent"] >= 0.9 * 100 * 60 * MINUTES  # ~100 Hz for the whole run
    assert s["rss_growth_mb"] < 10.0
    assert s["computed"] > 0 and Status.INTERNAL_ERROR not in s["statuses"]
