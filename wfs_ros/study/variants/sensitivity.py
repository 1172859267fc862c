"""One-at-a-time sensitivity of the paper's headline numbers around a base variant: glenoid
normal tilts, ellipse ratios, f_max and the hand point along the hand's long axis."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from . import POSTURES, Frame, Reading, Variant, VariantRunner, paper_tables

#: parameter -> (label, values).  Tilts in degrees (version: + = normal towards anterior, a rotation
#: about y_GF; inclination: + = towards superior, about z_GF); ratios and f_max as factors of the
#: base value; hand shift in mm along the hand's long axis (+ = distal, towards the fingers).
PARAMETERS = {
    "version_deg": ("normal tilt about y_GF (deg, + anterior)", (-10.0, -5.0, 5.0, 10.0)),
    "inclination_deg": ("normal tilt about z_GF (deg, + superior)", (-10.0, -5.0, 5.0, 10.0)),
    "ratio_cc": ("ratio_cc (factor)", (0.8, 0.9, 1.1, 1.2)),
    "ratio_ap": ("ratio_ap (factor)", (0.8, 0.9, 1.1, 1.2)),
    "f_max": ("f_max (factor)", (0.8, 0.9, 1.1, 1.2)),
    "hand_shift_mm": ("hand point along the hand (mm, + distal)", (-20.0, -10.0, 10.0, 20.0)),
}

_P = {"posture1": "P1", "posture2": "P2", "posture3": "P3"}
#: headline numbers: (name, kind, posture, mode, column) for Table 2 entries; shares and the
#: maximal-force reductions of the text are derived from the same tables
FORCE_HEADLINES = [
    ("P1 front", "posture1", "disloc+comp", "front"),
    ("P1 up", "posture1", "disloc+comp", "up"),
    ("P1 left", "posture1", "disloc+comp", "left"),
    ("P2 front", "posture2", "disloc+comp", "front"),
    ("P2 left", "posture2", "disloc+comp", "left"),
    ("P2 down", "posture2", "disloc+comp", "down"),
    ("P3 front", "posture3", "disloc+comp", "front"),
    ("P3 down", "posture3", "disloc+comp", "down"),
    ("P1 max", "posture1", "disloc+comp", "max"),
    ("P2 max", "posture2", "disloc+comp", "max"),
    ("P3 max", "posture3", "disloc+comp", "max"),
    ("P2 front (disloc)", "posture2", "disloc", "front"),
    ("P2 left (disloc)", "posture2", "disloc", "left"),
    ("P3 front (disloc)", "posture3", "disloc", "front"),
]
SHARE_HEADLINES = [(f"{_P[p]} {k}", k, p) for k in ("without", "with") for p in POSTURES]


def perturb(v: Variant, param: str, value: float) -> Variant:
    """``v`` with one parameter moved (tilts and the hand shift add; ratios and f_max scale)."""
    if param == "version_deg":
        return dataclasses.replace(v, frame=Frame(v.frame.rule, v.frame.version_deg + value, v.frame.inclination_deg))
    if param == "inclination_deg":
        return dataclasses.replace(v, frame=Frame(v.frame.rule, v.frame.version_deg, v.frame.inclination_deg + value))
    if param in ("ratio_cc", "ratio_ap", "f_max"):
        return dataclasses.replace(v, **{param: getattr(v, param) * value})
    if param == "hand_shift_mm":
        return dataclasses.replace(v, hand_shift_mm=v.hand_shift_mm + value)
    raise ValueError(f"unknown sensitivity parameter {param!r}")


def headlines(tables: dict) -> dict:
    from ..analysis import TABLE2_COLUMNS

    out = {}
    for name, p, m, c in FORCE_HEADLINES:
        out[name] = float(tables["table2"][p][m][TABLE2_COLUMNS.index(c)])
    for name, k, p in SHARE_HEADLINES:
        out[f"share {name}"] = float(tables["shares"][k][p])
    return out


def text_maxima(paper: dict) -> dict:
    """The text's maximal-force reductions (66/45/71 N) under the names of Table 2's max headlines."""
    vals = paper_tables(paper)["max_reduction"]
    return {f"{_P[p]} max": float(vals[p]) for p in POSTURES}


def run_sensitivity(runner: VariantRunner, base: Variant, reading: Reading, paper: dict) -> dict:
    base_h = headlines(runner.tables(base, [reading])[reading])
    out = {
        "base": {**base.labels(), **reading.labels()},
        "base_values": base_h,
        "paper": headlines(paper_tables(paper)),
        "paper_text": text_maxima(paper),
        "parameters": {},
    }
    for param, (label, values) in PARAMETERS.items():
        vals = {}
        for x in values:
            v = perturb(base, param, x)
            vals[f"{x:g}"] = headlines(runner.tables(v, [reading])[reading])
        rng = {}
        for h, b in base_h.items():  # over the parameter's values and the base
            xs = [b, *(x[h] for x in vals.values())]
            rng[h] = [float(np.nanmin(xs)), float(np.nanmax(xs))]
        out["parameters"][param] = {"label": label, "values": vals, "range": rng}
    return out


#: parameters given as factors of the base value (neutral 1); the others add to it (neutral 0)
FACTOR_PARAMETERS = ("ratio_cc", "ratio_ap", "f_max")


def inner_values(param: str, values) -> list[str]:
    """Keys of the parameter's values closest to no change (e.g. -5/+5 deg of -10/-5/+5/+10)."""
    neutral = 1.0 if param in FACTOR_PARAMETERS else 0.0
    d = {k: abs(float(k) - neutral) for k in values}
    near = min(d.values())
    return [k for k, v in d.items() if v <= near + 1e-9]


def amplitudes(sens: dict, inner: bool) -> str:
    """'±5°, ±10 %, ±10 mm': the distinct amplitudes of the parameters' (inner) values."""
    out: list[str] = []
    for prm, pr in sens["parameters"].items():
        keys = inner_values(prm, pr["values"]) if inner else list(pr["values"])
        if prm in FACTOR_PARAMETERS:
            a = f"±{max(abs(float(k) - 1.0) for k in keys) * 100:.0f} %"
        else:
            a = f"±{max(abs(float(k)) for k in keys):g}" + ("°" if prm.endswith("_deg") else " mm")
        if a not in out:
            out.append(a)
    return ", ".join(out)


def sensitivity_figure(sens: dict, title: str, path: Path) -> Path:
    """Per headline number and parameter: a thin bar over the range of all the parameter's values
    (e.g. +-10 deg) and a thick bar over the inner ones (+-5 deg), both with the base value; the
    base value as a black tick, the paper's Table 2 value as a red star and, for the max columns,
    the text's maximal-force reduction as an open star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    params = list(sens["parameters"])
    colours = plt.cm.tab10(np.arange(len(params)))
    force_names = [h[0] for h in FORCE_HEADLINES]
    share_names = [f"share {h[0]}" for h in SHARE_HEADLINES]
    text = sens.get("paper_text", {})
    fig, axes = plt.subplots(2, 1, figsize=(13, 8.5), gridspec_kw={"height_ratios": [1.6, 1]})
    for ax, names, unit in ((axes[0], force_names, "N"), (axes[1], share_names, "%")):
        width = 0.8
        for i, h in enumerate(names):
            b = sens["base_values"][h]
            for j, prm in enumerate(params):
                pr = sens["parameters"][prm]
                x = i - width / 2 + (j + 0.5) * width / len(params)
                for keys, lw in ((list(pr["values"]), 1.5), (inner_values(prm, pr["values"]), 5)):
                    vals = [pr["values"][k][h] for k in keys] + [b]
                    lo, hi = float(np.nanmin(vals)), float(np.nanmax(vals))
                    ax.plot(
                        [x, x],
                        [lo, hi],
                        color=colours[j],
                        lw=lw,
                        solid_capstyle="butt",
                        label=pr["label"] if (i == 0 and lw == 5) else None,
                    )
            ax.plot([i - width / 2, i + width / 2], [b, b], color="black", lw=1.5, label="base" if i == 0 else None)
            ax.plot(
                i,
                sens["paper"][h],
                marker="*",
                color="red",
                ms=12,
                ls="none",
                label="paper (Table 2; shares of the text)" if i == 0 else None,
            )
            if h in text:
                ax.plot(
                    i,
                    text[h],
                    marker="*",
                    mfc="none",
                    mec="red",
                    ms=16,
                    ls="none",
                    label="paper text: maximal forces reduced by" if h == "P1 max" else None,
                )
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels([n.replace("share ", "") for n in names], rotation=30, ha="right")
        ax.set_ylabel("force difference (N)" if unit == "N" else "dislocating vertices (%)")
        ax.grid(axis="y", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, ncol=5, loc="upper center", bbox_to_anchor=(0.5, 0.955))
    fig.suptitle(
        f"{title}\nthick bar: the values closest to the base ({amplitudes(sens, True)}), "
        f"thin bar: all ({amplitudes(sens, False)})",
        fontsize=10,
        y=0.995,
    )
    axes[0].set_title("Table 2 entries with both constraints, and with the non-dislocation one alone", fontsize=9)
    axes[1].set_title("dislocating share of the WFS vertices, without / with GH constraints", fontsize=9)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.09, top=0.86, hspace=0.42)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return Path(path)
