"""Every program turns on the crash tracebacks (``faulthandler``) first in its ``main``: each
``main`` is run with arguments that end it at once (``--help``, an unreadable parameter file)
and :func:`faulthandler.is_enabled` is checked afterwards."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.helpers import domain_ids
from tests.helpers.processes import process_env

REPO = Path(__file__).resolve().parents[2]
(DOMAIN,) = domain_ids(1, 87, "WFS_TEST_CRASH_DOMAIN_ID")

pytest.importorskip("rclpy")
pytestmark = pytest.mark.dds

PROBE = textwrap.dedent(
    """
    import contextlib, faulthandler, importlib, io, sys
    module, args = sys.argv[1], sys.argv[2:]
    main = importlib.import_module(module).main
    assert not faulthandler.is_enabled()
    with contextlib.redirect_stdout(io.StringIO()):
        try:
            main(args)
        except SystemExit:
            pass
        except Exception:  # an unreadable parameter file may end a program with an exception
            pass
    print("enabled" if faulthandler.is_enabled() else "disabled")
    """
)
BAD_PARAMS = ["--ros-args", "--params-file", "/nonexistent/params.yaml"]


@pytest.mark.parametrize(
    "module, args",
    [
        ("wfs_ros.ros.node", ["wfs_node", *BAD_PARAMS]),
        ("wfs_ros.ros.managed", ["wfs_managed_node", *BAD_PARAMS]),
        ("wfs_ros.apps.assist", ["wfs_assist", *BAD_PARAMS]),
        ("wfs_ros.ros.arm_pose", ["wfs_arm_pose", *BAD_PARAMS]),
        ("wfs_ros.apps.cli", ["--help"]),
        ("wfs_ros.apps.demo", ["--help"]),
        ("wfs_ros.apps.playback.recorder", ["wfs_record", "--help"]),
        ("wfs_ros.apps.playback.player", ["wfs_play", "--help"]),
    ],
)
def test_main_enables_crash_tracebacks(module, args):
    env = {k: v for k, v in process_env(DOMAIN).items() if k != "PYTHONFAULTHANDLER"}
    p = subprocess.run(
        [sys.executable, "-c", PROBE, module, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        cwd=str(REPO),
    )
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().splitlines()[-1] == "enabled", (p.stdout[-2000:], p.stderr[-2000:])
