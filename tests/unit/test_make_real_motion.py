"""scripts/tools/make_real_motion.py: its trial sets and the command line that selects them.

The conversion of a held-out trial runs only where its BVH files are at hand: set
``WFS_HOLDOUT_BVH`` to a checkout (or a copy of the files, same paths) of the iClone source
repository; without it that test is skipped.
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import wfs_ros

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "tools" / "make_real_motion.py"
BUNDLED_BAG = Path(wfs_ros.__file__).resolve().parent / "data" / "recordings" / "real_motion"

_spec = importlib.util.spec_from_file_location("make_real_motion", SCRIPT)
assert _spec is not None and _spec.loader is not None
mrm = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = mrm  # dataclasses look their module up
_spec.loader.exec_module(mrm)


def _bundled_segments() -> list[dict]:
    meta = yaml.safe_load((BUNDLED_BAG / "metadata.yaml").read_text())
    return json.loads(meta["rosbag2_bagfile_information"]["custom_data"]["wfs_ros.segments"])


def test_holdout_shares_no_trial_with_the_bundled_set():
    held = {tr.cmu_trial for tr in mrm.HOLDOUT}
    assert len(held) == len(mrm.HOLDOUT) >= 3
    assert held.isdisjoint(tr.cmu_trial for tr in mrm.TRIALS)
    bundled = {s["cmu_trial"] for s in _bundled_segments() if s["kind"] == "trial"}
    assert bundled == {tr.cmu_trial for tr in mrm.TRIALS}
    assert held.isdisjoint(bundled)
    assert mrm.TRIAL_SETS["real_motion"] is mrm.TRIALS
    assert mrm.TRIAL_SETS["holdout"] is mrm.HOLDOUT


def test_default_is_the_bundled_set_and_needs_every_source(capsys):
    args, trials = mrm.parse_args(["--iclone", "a", "--atk", "b", "--gz", "c"])
    assert trials is mrm.TRIALS
    assert args.output == mrm.DEFAULT_OUTPUT
    with pytest.raises(SystemExit):
        mrm.parse_args(["--iclone", "a", "--atk", "b"])
    assert "--gz" in capsys.readouterr().err


def test_holdout_needs_an_output_and_only_its_sources(capsys, tmp_path):
    with pytest.raises(SystemExit):
        mrm.parse_args(["--set", "holdout", "--iclone", "a"])
    assert "--output" in capsys.readouterr().err
    args, trials = mrm.parse_args(["--set", "holdout", "--iclone", "a", "--output", str(tmp_path / "h")])
    assert trials is mrm.HOLDOUT
    assert args.output == tmp_path / "h"
    assert args.output != mrm.DEFAULT_OUTPUT
    with pytest.raises(SystemExit):
        mrm.parse_args(["--set", "holdout", "--atk", "b", "--output", str(tmp_path / "h")])
    assert "--iclone" in capsys.readouterr().err


@pytest.mark.slow  # loads MyoArm three times
def test_holdout_trials_convert():
    root = os.environ.get("WFS_HOLDOUT_BVH")
    if not root:
        pytest.skip("WFS_HOLDOUT_BVH (the held-out trials' BVH files) not set")
    model = mrm.ModelDirections()
    for tr in mrm.HOLDOUT:
        path = Path(root) / tr.path
        if not path.is_file():
            pytest.skip(f"{path} absent")
        bvh = mrm.read_bvh(path)
        assert bvh.frame_time == pytest.approx(1 / 60, rel=1e-3)
        bvh.frames = bvh.frames[tr.first : tr.first + 20]
        src = mrm.source_directions(bvh, mrm.SOURCES[tr.source].skeleton, model.neutral)
        for d in mrm.DIRS:
            np.testing.assert_allclose(np.linalg.norm(src[d], axis=1), 1.0, atol=1e-9)
        fit = mrm.fit_trial(model, src, None)
        assert np.all(fit.q >= model.lo - 1e-12) and np.all(fit.q <= model.hi + 1e-12)
        # the upper arm is matched closely (the elbow and wrist may sit at a range limit)
        assert np.median(fit.residual_deg[:, 0]) < 5.0, tr.cmu_trial
