#!/usr/bin/env python3
"""The numbers of docs/fatigue.md: the 3CC-r model against published endurance times, its
recovery after rest, and the strength calibration's recovery of a known scale on synthetic subjects.

1. Endurance time of a sustained effort (20-80 % of the fresh maximum) for the shoulder and
   elbow parameters, beside the power model of Frey-Law & Avin 2010 (``ET = b0 f^b1``, s).
2. Recovery: the residual capacity after a 60 s hold at 50 %, then after 1, 2, 5 and 10 min rest.
3. Calibration: synthetic subjects (MyoArm with every muscle scaled by ``scale``), 4 pushes at the
   test postures and directions with relative Gaussian force noise ``sigma``; the error of the
   fitted scale over ``--trials`` seeds (GH cone only, so the capacities scale linearly; and the
   node's default, with the compression limit).

    .venv/bin/python scripts/tools/fatigue_validation.py [--trials 40] [--json out/fatigue_validation.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.unit.test_calibration import DIRECTIONS, POSTURES_DEG  # noqa: E402
from wfs_ros.core.calibration import CalibrationError, PushCapacities, calibrate  # noqa: E402
from wfs_ros.core.fatigue import PARAMETERS, MuscleFatigue, endurance_time  # noqa: E402
from wfs_ros.core.problem import WFSOptions  # noqa: E402
from wfs_ros.models import load_model  # noqa: E402

#: Frey-Law & Avin 2010 (Ergonomics 53:109), power model ET = b0 f^b1 (s, f fraction of MVC),
#: as docs/fatigue.md cites (and says how it was checked)
POWER = {"shoulder": (14.86, -1.83), "elbow": (17.98, -2.21)}
LOADS = np.array([0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])


def endurance() -> dict:
    out = {}
    for g, (b0, b1) in POWER.items():
        et = endurance_time(PARAMETERS[g], LOADS)
        out[g] = {"load": LOADS.tolist(), "model_s": et.tolist(), "published_s": (b0 * LOADS**b1).tolist()}
    return out


def recovery() -> dict:
    out = {}
    for g in POWER:
        f = MuscleFatigue([PARAMETERS[g]])
        f.step(0, None)
        for k in range(1, 601):
            f.step(k * 100_000_000, np.array([0.5]))
        rows = {"after_hold": float(f.residual[0])}
        t = 60.0
        for m in (1, 2, 5, 10):
            while t < 60.0 + 60.0 * m - 1e-9:
                t += 0.1
                f.step(round(t * 1e9), None)
            rows[f"rest_{m}min"] = float(f.residual[0])
        out[g] = rows
    return out


def calibration(trials: int, scale: float, sigma: float) -> dict:
    model = load_model("myoarm")
    states = [model.state(np.radians(q)) for q in POSTURES_DEG]
    m = len(states[0].t_max)
    out = {}
    for constraints in ("disloc", "disloc+comp"):
        opts = WFSOptions(constraints=constraints)
        c = PushCapacities(states, DIRECTIONS, opts).capacities(np.full(m, scale))
        errs, ses, refused = [], [], 0
        for seed in range(trials):
            rng = np.random.default_rng(seed)
            F = (c * (1 + sigma * rng.standard_normal(len(c))))[:, None] * DIRECTIONS
            try:
                cal = calibrate(states, F, opts)
            except CalibrationError:
                refused += 1
                continue
            errs.append(cal.strength_scale / scale - 1)
            ses.append(cal.strength_scale_se)
        e = np.abs(np.array(errs))
        out[constraints] = {
            "scale": scale,
            "sigma": sigma,
            "trials": trials,
            "refused": refused,
            "median_abs_error": float(np.median(e)) if e.size else float("nan"),
            "rms_error": float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
            "within_3pct": float(np.mean(e < 0.03)) if e.size else float("nan"),
            "median_reported_se": float(np.median(ses)) if ses else float("nan"),
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--json", default="out/fatigue_validation.json")
    args = ap.parse_args()
    res = {"endurance": endurance(), "recovery": recovery()}
    res["calibration"] = {f"scale {s:g}": calibration(args.trials, s, 0.05) for s in (0.8, 1.3)}
    print("| %MVC | " + " | ".join(f"{g} model (s) | {g} Frey-Law & Avin (s)" for g in POWER) + " |")
    print("|---" * (1 + 2 * len(POWER)) + "|")
    for i, x in enumerate(LOADS):
        cells = []
        for g in POWER:
            cells += [f"{res['endurance'][g]['model_s'][i]:.0f}", f"{res['endurance'][g]['published_s'][i]:.0f}"]
        print(f"| {100 * x:.0f} | " + " | ".join(cells) + " |")
    print(json.dumps(res["recovery"], indent=1))
    print(json.dumps(res["calibration"], indent=1))
    path = Path(args.json)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
