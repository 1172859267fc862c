"""``DIR/summary.md`` and the PNG figures of an atlas (matplotlib Agg).

Figures (per model when there are several; ``<i>`` is the model index):

* ``capacity_workspace[_<i>].png``: hand positions seen from the side (x anterior, z up) and from
  above (x anterior, y left), coloured by the capacity along each named direction;
* ``gh_reduction_workspace[_<i>].png``: the same views coloured by ``gh_loss``;
* recordings only, ``capacity_time[_<i>].png``: the named capacities and ``gh_loss`` over time.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..conventions import NAMED_DIRECTIONS
from .worker import NAMED_COLUMNS

DPI = 90
MAX_MODEL_FIGURES = 10
MAX_POINTS = 200_000  # per scatter panel (a seeded subsample beyond that)


def _col(table, name) -> np.ndarray:
    return table.column(name).to_numpy(zero_copy_only=False)


def _subsample(n: int) -> np.ndarray:
    if n <= MAX_POINTS:
        return np.arange(n)
    return np.sort(np.random.default_rng(0).choice(n, MAX_POINTS, replace=False))


def _size(n: int) -> float:
    return float(np.clip(6000.0 / max(n, 1), 2.0, 40.0))


def _views(fig, gs_row, cols, x, y, z, values, label, cmap, vmin=None, vmax=None):
    """Side (x-z) and top (x-y) scatter panels coloured by ``values``."""
    good = np.isfinite(values) & np.isfinite(x)
    order = np.argsort(values[good])  # strongest drawn last (on top)
    axes = []
    for j, (h, v, hl, vl) in enumerate(((x, z, "x anterior (m)", "z up (m)"), (x, y, "x anterior (m)", "y left (m)"))):
        ax = fig.add_subplot(gs_row[j] if cols is None else cols[j])
        sc = ax.scatter(
            h[good][order],
            v[good][order],
            c=values[good][order],
            s=_size(int(np.sum(good))),
            cmap=cmap,
            vmin=vmin,
            vmax=vmax,
            linewidths=0,
        )
        ax.set_xlabel(hl)
        ax.set_ylabel(vl)
        ax.set_aspect("equal", adjustable="datalim")
        axes.append(ax)
        fig.colorbar(sc, ax=ax, label=label, shrink=0.85)
    return axes


def capacity_workspace(table, path: Path, title: str) -> Path | None:
    x, y, z = (_col(table, c) for c in ("hand_x", "hand_y", "hand_z"))
    if not np.any(np.isfinite(x)):
        return None
    idx = _subsample(len(x))
    x, y, z = x[idx], y[idx], z[idx]
    fig = plt.figure(figsize=(13, 3.0 * len(NAMED_COLUMNS)))
    gs = fig.add_gridspec(len(NAMED_COLUMNS), 2)
    for r, (name, col) in enumerate(zip(NAMED_DIRECTIONS, NAMED_COLUMNS)):
        vals = _col(table, col)[idx]
        hi = np.nanpercentile(vals, 99) if np.any(np.isfinite(vals)) else None
        axes = _views(fig, None, [gs[r, 0], gs[r, 1]], x, y, z, vals, f"capacity {name} (N)", "viridis", 0.0, hi)
        axes[0].set_title(f"{name}: side view")
        axes[1].set_title(f"{name}: top view")
    fig.suptitle(f"{title}: capacity over the hand workspace")
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def gh_reduction_workspace(table, path: Path, title: str) -> Path | None:
    x, y, z = (_col(table, c) for c in ("hand_x", "hand_y", "hand_z"))
    loss = _col(table, "gh_loss")
    if not np.any(np.isfinite(loss) & np.isfinite(x)):
        return None
    idx = _subsample(len(x))
    fig = plt.figure(figsize=(13, 4.2))
    gs = fig.add_gridspec(1, 2)
    axes = _views(fig, None, [gs[0, 0], gs[0, 1]], x[idx], y[idx], z[idx], loss[idx], "gh_loss", "magma_r", 0.0, 1.0)
    axes[0].set_title("side view")
    axes[1].set_title("top view")
    fig.suptitle(f"{title}: share of the unconstrained capacity lost to the GH constraints")
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def capacity_time(table, path: Path, title: str) -> Path | None:
    t = _col(table, "t_s")
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for name, col in zip(NAMED_DIRECTIONS, NAMED_COLUMNS):
        ax.plot(t, _col(table, col), lw=1.0, label=name)
    ax.set_ylabel("capacity (N)")
    ax.legend(ncol=6, fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
    ax2.plot(t, _col(table, "gh_loss"), color="k", lw=1.0)
    ax2.set_ylabel("gh_loss")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax.set_title(f"{title}: capacity over the recording")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _fmt(v, digits=1) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _stats(v: np.ndarray) -> tuple:
    v = v[np.isfinite(v)]
    if not len(v):
        return (float("nan"),) * 4
    return float(np.min(v)), float(np.median(v)), float(np.mean(v)), float(np.max(v))


def write_report(store, table) -> Path:
    """``summary.md`` and the figures of ``table`` (the assembled atlas) in ``store.out``."""
    import pyarrow.compute as pc

    spec = store.spec
    out = store.out
    figs: list[Path] = []
    models = spec.models
    lines = [
        "# Capacity atlas",
        "",
        f"Spec hash `{store.digest[:16]}`; {spec.side} arm"
        f"{' (the models mirrored through the sagittal plane)' if spec.side == 'left' else ''}; "
        f"source **{spec.source.kind}**, {spec.n_postures} postures x "
        f"{len(models)} model(s) = {spec.n_postures * len(models)} rows expected, {table.num_rows} in `atlas.parquet`.",
        f"Options: constraints `{spec.options['constraints']}`, tol {spec.options['tol']} N, polygon "
        f"`{spec.options['polygon']}` ({spec.options['sides']} sides), f_max {spec.options['f_max']} N; "
        f"directions `{spec.directions_text}`; chunks of {spec.chunk_size} postures.",
        "",
    ]
    if spec.source.kind == "grid":
        lines.append("Grid (degrees, serpentine order; the last swept coordinate varies fastest):")
        grid = spec.source.description["grid"]
        for c in spec.source.grid_axes:
            v = grid[c]
            lines.append(f"- {c}: {v[0]:g} .. {v[-1]:g}, {len(v)} values")
        for c, v in spec.source.description["fixed"].items():
            lines.append(f"- {c}: fixed at {v:g}")
        lines.append("")
    runs = store.runs()
    if runs:
        lines += [
            "## Runs",
            "",
            "| started | engine | workers | chunks computed / resumed | rows/s | wall s |",
            "|---|---|---|---|---|---|",
        ]
        for r in runs[-10:]:
            rate = r["rows_computed"] / r["run_s"] if r.get("run_s") else float("nan")
            lines.append(
                f"| {r.get('started', '')} | {r.get('engine', '')} | {r.get('workers', '—')} | "
                f"{r.get('chunks_computed', 0)} / {r.get('chunks_resumed', 0)} | {_fmt(rate)} | {_fmt(r.get('wall_s'))} |"
            )
        lines.append("")
    status = _col(table, "status") if table.num_rows else np.array([])
    model_col = _col(table, "model") if table.num_rows else np.array([])
    lines += ["## Statuses", "", "| model | " + " | ".join(sorted(set(status)) or ["—"]) + " |"]
    lines.append("|---|" + "---|" * max(1, len(set(status))))
    for m in models:
        sel = model_col == m
        lines.append(f"| {m} | " + " | ".join(str(int(np.sum(status[sel] == s))) for s in sorted(set(status))) + " |")
    lines.append("")
    lines += [
        "## Capacities (N) and GH figures",
        "",
        "| model | column | min | median | mean | max |",
        "|---|---|---|---|---|---|",
    ]
    for m in models:
        sub = table.filter(pc.equal(table.column("model"), m)) if table.num_rows else table
        if not sub.num_rows:
            continue
        for c in [*NAMED_COLUMNS, "gh_compression_max", "gh_loss", "time_s", "time_free_s"]:
            mn, md, me, mx = _stats(_col(sub, c))
            d = 3 if c in ("gh_loss",) else (4 if c.startswith("time") else 1)
            lines.append(f"| {m} | `{c}` | {_fmt(mn, d)} | {_fmt(md, d)} | {_fmt(me, d)} | {_fmt(mx, d)} |")
    lines.append("")
    for i, m in enumerate(models[:MAX_MODEL_FIGURES]):
        sub = table.filter(pc.equal(table.column("model"), m)) if table.num_rows else table
        if not sub.num_rows:
            continue
        sfx = "" if len(models) == 1 else f"_{i}"
        title = Path(m).stem if m != "myoarm" else "myoarm"
        for fn, name in (
            (capacity_workspace, "capacity_workspace"),
            (gh_reduction_workspace, "gh_reduction_workspace"),
        ):
            p = fn(sub, out / f"{name}{sfx}.png", title)
            if p:
                figs.append(p)
        if "t_s" in sub.column_names:
            p = capacity_time(sub, out / f"capacity_time{sfx}.png", title)
            if p:
                figs.append(p)
        best = _best(sub)
        if best:
            lines += [f"Strongest postures of {m} (by the smallest named capacity):", "", *best, ""]
    if len(models) > MAX_MODEL_FIGURES:
        lines.append(f"Figures for the first {MAX_MODEL_FIGURES} models only.\n")
    if figs:
        lines += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figs] + [""]
    lines += [
        "## Columns",
        "",
        "`q_<coordinate>` rad; `hand_x/y/z` m (thorax frame, x anterior, y left, z up); `cap_<direction>` N: "
        "the capacity along the direction (ray from zero hand force through the GH-constrained polytope; NaN "
        "without a polytope); `gh_compression_max` N: the largest GH compression over the tension solutions of "
        "the polytope's vertices; `gh_loss`: 1 - sum_D c_GH / sum_D c_none over the requested directions D "
        "(0: nothing lost, 1: an empty constrained set); `time_s`, `time_free_s`: seconds of the constrained "
        "and the unconstrained cycle. See docs/atlas.md.",
        "",
    ]
    path = out / "summary.md"
    path.write_text("\n".join(lines))
    return path


def _best(sub, k: int = 5) -> list[str]:
    if not sub.num_rows:
        return []
    caps = np.column_stack([_col(sub, c) for c in NAMED_COLUMNS])
    mins = np.where(np.all(np.isfinite(caps), axis=1), np.min(np.where(np.isfinite(caps), caps, 0.0), axis=1), np.nan)
    if not np.any(np.isfinite(mins)):
        return []
    order = np.argsort(np.where(np.isfinite(mins), -mins, np.inf))[:k]
    from ..conventions import COORDINATES

    q = np.column_stack([_col(sub, f"q_{c}") for c in COORDINATES])
    post = _col(sub, "posture")
    out = ["| posture | q (deg) | smallest named capacity (N) |", "|---|---|---|"]
    for i in order:
        out.append(f"| {int(post[i])} | {' '.join(f'{v:.0f}' for v in np.degrees(q[i]))} | {mins[i]:.1f} |")
    return out
