"""``wfs study --variants``: run the variant grid and the sensitivity on each model, write
``variants.md``, the per-model JSON tables and the sensitivity figures."""

from __future__ import annotations

import datetime
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..analysis import TABLE2_COLUMNS
from ..report import fmt
from . import (
    DEFAULT_READING,
    DEFAULT_VARIANT,
    MINMAX_READINGS,
    MODES,
    POSTURES,
    READING_DIMS,
    SCORE_KEYS,
    VARIANT_DIMS,
    Grid,
    marginals,
    number_summary,
    paper_tables,
    run_grid,
)
from .sensitivity import (
    FORCE_HEADLINES,
    PARAMETERS,
    SHARE_HEADLINES,
    amplitudes,
    inner_values,
    run_sensitivity,
    sensitivity_figure,
)

TOP_SCORES = 200  # rows of the ranking saved with their scores
TOP_TABLES = 50  # ... and with their tables
SHOWN = 12  # rows of the ranking in variants.md
TOP_VARIANTS = 50  # variants (each under its best reading) saved, with their tables, in their own ranking
SIDE_BY_SIDE = 3  # best variants whose tables are shown beside the paper's
MODE_LABEL = {"disloc": "ON / OFF", "disloc+comp": "ON / ON"}


def reproduced(paper_value: float, error: float, is_share: bool) -> bool:
    """A number counts as reproduced within 5 pp (shares) or max(5 N, 20 % of the paper's value)."""
    return error <= (5.0 if is_share else max(5.0, 0.2 * abs(paper_value)))


def _jsonable(o):
    from .. import _jsonable as j

    return j(o)


def _public(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in ("variant", "reading")}


def model_document(res, paper, sens: dict, grid: Grid) -> dict:
    order = res.order()
    i_def = res.index_of(DEFAULT_VARIANT, DEFAULT_READING)
    default = None
    if i_def is not None:
        default = _public(res.row(i_def, rank=int(np.flatnonzero(order == i_def)[0]) + 1))
    ranking = [_public(res.row(i, rank=k + 1, with_tables=k < TOP_TABLES)) for k, i in enumerate(order[:TOP_SCORES])]
    mm = res.labels("min/max").ravel()
    best_per_minmax = {}
    for m in MINMAX_READINGS:
        hit = [k for k, i in enumerate(order) if mm[i] == m]
        if hit:
            best_per_minmax[m] = _public(res.row(order[hit[0]], rank=hit[0] + 1, with_tables=False))
    ordered = {dim: res.labels(dim).ravel()[order] for dim in VARIANT_DIMS + READING_DIMS}
    best_per_option: dict = {}
    for dim, lab in ordered.items():
        opts = list(dict.fromkeys(lab.tolist()))
        if len(opts) > 1:
            best_per_option[dim] = {
                o: _public(res.row(order[k], rank=k + 1)) for o in opts for k in [int(np.argmax(lab == o))]
            }
    return {
        "model": res.key,
        "spec": res.spec,
        "grid": grid.describe(),
        "score": {
            "keys": list(SCORE_KEYS),
            "definition": (
                "t2_rms_N: RMS over Table 2's 48 entries; shares_rms_pp: RMS over the 6 dislocating shares; "
                "max_rms_N: RMS over the 3 maximal-force reductions of the text; *_nrmse: each divided by the RMS "
                "of the paper's numbers of its group; combined: mean of the three nrmse (lower is better)"
            ),
        },
        "paper": paper_tables(paper),
        "timings": res.timings,
        "counts": res.counts,
        "failures": res.failures,
        "force_bounds": res.force_bounds,
        "magnitude_limit": res.magnitude,
        "default": default,
        "ranking": ranking,
        "marginals": marginals(res),
        "numbers": number_summary(res, paper),
        "variant_ranking": [
            _public(res.row(i, rank=int(np.flatnonzero(order == i)[0]) + 1))
            for k, i in enumerate(res.variant_order()[1][:TOP_VARIANTS])
        ],
        "best_per_minmax": best_per_minmax,
        "best_per_option": best_per_option,
        "sensitivity": sens,
    }


# ------------------------------------------------------------------------------------------------
def _labels_cells(lab, dims=VARIANT_DIMS + READING_DIMS) -> list[str]:
    return [str(lab[d]) for d in dims]


def _score_cells(s) -> list[str]:
    return [fmt(s["combined"], 3), fmt(s["t2_rms_N"]), fmt(s["shares_rms_pp"]), fmt(s["max_rms_N"])]


def _table(w, header, rows):
    w("| " + " | ".join(header) + " |")
    w("|" + "---|" * len(header))
    for r in rows:
        w("| " + " | ".join(r) + " |")
    w("")


def render_model(doc: dict, w, fig_rel: dict) -> None:
    key = doc["model"]
    rk = doc["ranking"]
    pap = doc["paper"]
    n_rows = doc["counts"]["rows"]
    w(f"## {key}\n")
    t = doc["timings"]
    w(
        f"{doc['counts']['variants']} variants × {doc['counts']['readings']} readings = {n_rows} scored rows; "
        f"{doc['counts']['polytopes']} polytopes from {doc['counts']['states']} model states "
        f"({doc['counts']['printed_checks']} 'printed' limits checked by one LP each, binding in "
        f"{doc['counts']['printed_binding']}). Time (wall clock; CPU time of this process in brackets): grid "
        f"{t['grid_total_s']:.0f} s [{t['grid_cpu_s']:.0f} s] (model states {t['states_s']:.0f} s, "
        f"WFS {t['wfs_s']:.0f} s, readings {t['readings_s']:.0f} s), sensitivity {t.get('sensitivity_s', 0):.0f} s "
        f"[{t.get('sensitivity_cpu_s', 0):.0f} s] "
        f"({doc['counts'].get('sensitivity_polytopes', 0)} more polytopes)."
    )
    if doc["failures"]:
        w(
            f"\nPolytopes not computed ({len(doc['failures'])}): "
            + "; ".join(f"{k}: {v}" for k, v in list(doc["failures"].items())[:5])
        )
    w("")
    d = doc["default"]
    vr = doc["variant_ranking"]
    where = f"the study's default is row {d['rank']}" if d else "the study's default is not in this grid"
    w(
        f"### Ranking of the variants, each under its best reading (best {min(SHOWN, len(vr))} of "
        f"{doc['counts']['variants']}; rank = row rank among all {n_rows} rows; {where})\n"
    )
    hdr = ["rank", "combined", "T2 RMS (N)", "shares RMS (pp)", "max RMS (N)", *VARIANT_DIMS, *READING_DIMS]
    rows = [[str(r["rank"]), *_score_cells(r["scores"]), *_labels_cells(r["labels"])] for r in vr[:SHOWN]]
    if d:
        rows.append([f"{d['rank']} (default)", *_score_cells(d["scores"]), *_labels_cells(d["labels"])])
    _table(w, hdr, rows)
    w(
        f"The row ranking itself (`variants.json`: `ranking`) repeats each variant under readings that give nearly the "
        f"same numbers (e.g. the 'with' polytope and the share test do not matter for an inscribed polygon); its best "
        f"{SHOWN} rows are {len({tuple(sorted((k, r['labels'][k]) for k in VARIANT_DIMS)) for r in rk[:SHOWN]})} distinct variants.\n"
    )
    w("Best row per min/max reading:\n")
    _table(
        w,
        [
            "min/max",
            "rank",
            "combined",
            "T2 RMS (N)",
            "shares RMS (pp)",
            "max RMS (N)",
            *VARIANT_DIMS,
            "origin",
            "with",
            "share test",
        ],
        [
            [
                m,
                str(r["rank"]),
                *_score_cells(r["scores"]),
                *_labels_cells(r["labels"], VARIANT_DIMS + ("origin", "with", "share test")),
            ]
            for m, r in doc["best_per_minmax"].items()
        ],
    )
    # ---- side by side
    best = [r for r in vr[:SIDE_BY_SIDE] if "tables" in r]
    cols = [("paper", pap)] + [(f"#{r['rank']}", r["tables"]) for r in best] + ([("default", d["tables"])] if d else [])
    w(
        f"### Table 2 (N): the paper beside the best {len(best)} variants (rows "
        + ", ".join(f"#{r['rank']}" for r in best)
        + ") and the default\n"
    )
    trs = []
    for p in POSTURES:
        for m in MODES:
            for name, tab in cols:
                trs.append([p, MODE_LABEL[m], name, *[fmt(v) for v in tab["table2"][p][m]]])
    _table(w, ["posture", "disloc / comp", "source", *TABLE2_COLUMNS], trs)
    w(
        "Dislocating shares (%, LP tensions, each row's share test; the default's is strict) and maximal-force reductions (N):\n"
    )
    srs = []
    for name, tab in cols:
        srs.append(
            [
                name,
                *[fmt(tab["shares"]["without"][p]) for p in POSTURES],
                *[fmt(tab["shares"]["with"][p]) for p in POSTURES],
                *[fmt(tab["max_reduction"][p]) for p in POSTURES],
            ]
        )
    _table(
        w,
        [
            "source",
            *[f"without {p[-1]}" for p in POSTURES],
            *[f"with {p[-1]}" for p in POSTURES],
            *[f"max red. {p[-1]}" for p in POSTURES],
        ],
        srs,
    )
    # ---- marginals
    w("### Which choices matter: best and median combined score per option (over every other choice)\n")
    mrs = []
    for dim, opts in doc["marginals"].items():
        for o, s in sorted(opts.items(), key=lambda kv: (kv[1]["best_combined"] is None, kv[1]["best_combined"] or 0)):
            mrs.append(
                [
                    dim,
                    o,
                    fmt(s["best_combined"], 3),
                    str(s["best_rank"]),
                    fmt(s["median_combined"], 3),
                    fmt(s["best_t2_rms_N"]),
                    f"{s['finite']}/{s['rows']}",
                ]
            )
    _table(
        w, ["choice", "option", "best combined", "best rank", "median combined", "best T2 RMS (N)", "rows scored"], mrs
    )
    w(
        "A row is not scored when one of its numbers is undefined: a ray that starts outside a polytope (zero force "
        "outside the constrained WFS, which passive tensions, hill t_min > 0, can cause under the GH limits).\n"
    )
    bpo = doc.get("best_per_option")
    if bpo:
        w(
            "Best row of each option (the row of 'best rank' above): its dislocating shares (%, under its own share "
            "test), maximal-force reductions (N) and Table 2 RMS:\n"
        )
        brs = []
        for dim, opts in bpo.items():
            for o, r in opts.items():
                tab = r["tables"]
                brs.append(
                    [
                        dim,
                        o,
                        str(r["rank"]),
                        fmt(r["scores"]["combined"], 3),
                        " / ".join(fmt(tab["shares"]["without"][p]) for p in POSTURES),
                        " / ".join(fmt(tab["shares"]["with"][p]) for p in POSTURES),
                        r["labels"]["share test"],
                        " / ".join(fmt(tab["max_reduction"][p]) for p in POSTURES),
                        fmt(r["scores"]["t2_rms_N"]),
                    ]
                )
        _table(
            w,
            [
                "choice",
                "option",
                "rank",
                "combined",
                "share without 1/2/3",
                "share with 1/2/3",
                "share test",
                "max red. 1/2/3",
                "T2 RMS (N)",
            ],
            brs,
        )
    # ---- numbers
    ns = doc["numbers"]
    w(
        "### Each paper number: the best row, and the plausible rows\n\n"
        f"Plausible rows = the best {ns['top_variants']} distinct variants, each under its best reading (those that "
        "fit the paper's numbers as a whole nearly as well as the best).  Reproduced = within max(5 N, "
        "20 % of the paper's value) for forces, 5 pp for shares.  Over *all* rows every number is matched by some "
        "row (column 'any row'), which says little: different rows for different numbers.\n"
    )
    crs = []
    n_best = n_top = 0
    for c in ns["numbers"]:
        is_share = c["number"].startswith("share")
        b_ok = reproduced(c["paper"], abs(c["best_row"] - c["paper"]), is_share)
        t_ok = reproduced(c["paper"], c["top_closest_abs_error"], is_share)
        a_ok = reproduced(c["paper"], c["all_closest_abs_error"], is_share)
        n_best += b_ok
        n_top += t_ok
        crs.append(
            [
                c["number"],
                fmt(c["paper"], 0),
                fmt(c["best_row"]),
                "yes" if b_ok else "**no**",
                f"{fmt(c['top_range'][0])} … {fmt(c['top_range'][1])}",
                fmt(c["top_closest"]),
                "yes" if t_ok else "**no**",
                "yes" if a_ok else "no",
            ]
        )
    _table(
        w,
        ["number", "paper", "best row", "reproduced", "plausible rows: range", "closest", "reproduced", "any row"],
        crs,
    )
    w(
        f"The best row reproduces {n_best} of {len(crs)} numbers; {n_top} are reproduced by at least one plausible row.\n"
    )
    # ---- force bounds, magnitude limit
    w("### Muscle force bounds of the two force models (t_min, t_max)\n")
    fb = doc["force_bounds"]
    _table(
        w,
        [
            "posture",
            "constant: Σt_min / Σt_max (N)",
            "hill: Σt_min (N)",
            "hill: max t_min (N)",
            "hill: muscles with t_min > 0",
            "hill: Σt_max (N, % of constant)",
            "hill: muscles with t_max = 0",
        ],
        [
            [
                p,
                f"{fb[p]['constant']['t_min_sum_N']:.0f} / {fb[p]['constant']['t_max_sum_N']:.0f}",
                f"{fb[p]['hill']['t_min_sum_N']:.0f}",
                f"{fb[p]['hill']['t_min_max_N']:.0f}",
                str(fb[p]["hill"]["n_t_min_positive"]),
                f"{fb[p]['hill']['t_max_sum_N']:.0f} ({fb[p]['hill']['t_max_vs_constant_pct']:.0f} %)",
                str(fb[p]["hill"]["n_t_max_zero"]),
            ]
            for p in POSTURES
        ],
    )
    # ---- sensitivity
    w("### Sensitivity\n")
    for which, sens in doc["sensitivity"].items():
        b = sens["base"]
        w(
            f"**Around the {which} row** ({', '.join(f'{k} {v}' for k, v in b.items())}): ![sensitivity]({fig_rel[which]})\n"
        )
        names = [h[0] for h in FORCE_HEADLINES] + [f"share {h[0]}" for h in SHARE_HEADLINES]
        srows = []
        for h in names:
            cells = [h, fmt(sens["paper"][h], 0), fmt(sens["base_values"][h])]
            for prm, pr in sens["parameters"].items():
                lo, hi = pr["range"][h]
                near = [pr["values"][k][h] for k in inner_values(prm, pr["values"])] + [sens["base_values"][h]]
                cells.append(f"{fmt(lo)} … {fmt(hi)} ({fmt(float(np.nanmin(near)))} … {fmt(float(np.nanmax(near)))})")
            srows.append(cells)
        w(
            "Each cell: smallest … largest value over the parameter's values ("
            + "; ".join(
                f"{PARAMETERS[p][0]}: {', '.join(f'{x:g}' for x in PARAMETERS[p][1])}" for p in sens["parameters"]
            )
            + f") and the base value; in brackets over the values closest to the base only ({amplitudes(sens, True)}: "
            "the figure's thick bars).\n"
        )
        _table(w, ["number", "paper", "base", *[PARAMETERS[p][0] for p in sens["parameters"]]], srows)


def render(docs: list, skipped: dict, meta: dict, grid: dict) -> str:
    """variants.md from the per-model documents (``grid``: :meth:`Grid.describe`)."""
    L: list[str] = []
    w = L.append
    w("# Reproduction forensics: which modelling choices reproduce the paper's numbers\n")
    w(
        f"Generated by `{meta['command']}`, {meta['date']}; total run time {meta['total_s']:.0f} s wall clock, {meta['total_cpu_s']:.0f} s CPU (one process, niceness {meta['niceness']}, on a {os.cpu_count()}-core machine shared with other jobs).  Conclusion: [variants_conclusion.md](variants_conclusion.md).  Back to the study: [report.md](report.md).\n"
    )
    for k, why in skipped.items():
        w(f"**Skipped: {k}** — {why}\n")
    w("## What is varied\n")
    w(
        "Each scored row is one *variant* (choices that change the polytopes) read with one *reading* (choices that "
        "only change how a number is read off the polytopes).  The grid is the full product of:\n"
    )
    desc = grid
    expl = {
        "hand": "point where F acts, hand frame (MoBL-ARMS `hand` = MyoArm `capitate_r`): wrist = frame origin, com = hand mass centre, mcp3 = 3rd MCP joint centre (default), handle = the .osim's `Handle` marker",
        "frame": "glenoid-fossa frame: mesh = the shipped landmarks (docs/frames.md), rim = normal of the least-squares plane of the fossa rim; antN/postN = normal tilted N° anteriorly/posteriorly (about y_GF), supN/infN = superiorly/inferiorly (about z_GF)",
        "compression": "normal: −F_n ≤ f_max (the study's); magnitude: ‖F_H/S‖ ≤ f_max (polyhedral, conservative, see below); printed: F_n ≤ f_max, the paper's inequality as printed",
        "ratios cc/ap": "shear/compression ratio along y_GF (cranial-caudal) / z_GF (anterior-posterior); 0.3/0.5 swaps the paper's",
        "polygon": "polygon of the cone: inscribed in / circumscribed about the ellipse, sides",
        "forces": "constant = (0, F0); hill = (passive, active + passive) at the posture; hill_tmin0 = (0, hill's max)",
        "origin": "start of the named rays front…left (and of dir_origin / sphere): centre of the constrained WFS (vertex or volume centroid) or zero force",
        "min/max": "; ".join(f"{k}: {v}" for k, v in MINMAX_READINGS.items()),
        "with": "polytope whose vertices give the 'with constraints' share: disloc (compression off) or disloc+comp",
        "share test": "a vertex is dislocating when its ellipse measure sqrt((F_y/(a|F_n|))² + (F_z/(b|F_n|))²) exceeds 1 (strict: 1 + 1e-6), 1.01 or 1.02",
    }
    _table(w, ["choice", "options", "meaning"], [[k, ", ".join(map(str, v)), expl.get(k, "")] for k, v in desc.items()])
    w(
        "f_max = 1500 N, ICHM tolerance "
        + f"{meta['tol']:g} N, sphere reading at {meta['sphere_deg']:g}° resolution.  "
        "Default (the study's report.md): "
        + ", ".join(f"{k} {v}" for k, v in {**DEFAULT_VARIANT.labels(), **DEFAULT_READING.labels()}.items())
        + ".\n"
    )
    mag = docs[0]["magnitude_limit"] if docs else None
    if mag:
        w(
            f"**JRF-magnitude limit.**  ‖F‖ ≤ f_max is replaced by d_k·F ≤ f_max·cos δ over {mag['directions']} Fibonacci directions "
            f"d_k whose covering radius is δ = {mag['covering_radius_deg']:.2f}° (from the facets of their convex hull): every force "
            f"meeting the rows has ‖F‖ ≤ f_max (conservative), every force with ‖F‖ ≤ {mag['inner_radius_fraction']:.4f}·f_max meets them.  "
            f"Inside the GH cone only directions within (cone half-angle + δ) of −x_GF can bind; the others are dropped "
            f"({', '.join(f'{k}: {v} rows' for k, v in mag['rows_kept'].items())}).\n"
        )
    w(
        "**Shares** use the tensions the vertex LPs returned, the variant's own ratios and frame, and the reading's share "
        "test; the study's minimum-effort tensions change the status of < 0.5 % of the vertices (report.md).\n"
    )
    w("## Score\n")
    w(
        "For one row: **T2 RMS** = RMS over Table 2's 48 entries (N); **shares RMS** = RMS over the six dislocating shares "
        "(61/55/76 % without, 5/2/3 % with the GH constraints; percentage points); **max RMS** = RMS over the three "
        "maximal-force reductions of the text (66/45/71 N; the row's max column with both constraints).  Each is divided by "
        "the RMS of the paper's own numbers of its group (predicting zero everywhere scores 1.0): **combined = mean of the "
        "three normalised RMS**, lower is better; rows are ranked by it (ties by T2 RMS).  The paper's numbers come from "
        "`wfs_ros/data/paper_values.yaml` only.  Best-of-many caveat: the best row is picked among thousands, so its score "
        "is optimistic; the median and the marginals show how much each choice really moves it.\n"
    )
    for doc in docs:
        fig_rel = {k: f"variants/{doc['model']}/sensitivity_{k}.png" for k in doc["sensitivity"]}
        render_model(doc, w, fig_rel)
    w("## Files\n")
    w(
        "Per model `variants/<model>/variants.json`: grid, score definition, the paper's numbers, the best "
        f"{TOP_SCORES} rows with their scores ({TOP_TABLES} with their full tables), the default row, the marginals, "
        "the per-number summary, force bounds, the sensitivity values; `variants/<model>/sensitivity_*.png`.\n"
    )
    return "\n".join(L) + "\n"


def _figure_title(key: str, which: str) -> str:
    return f"{key}: headline numbers, one parameter at a time around the {which} row"


def run_variants(
    out_dir,
    model: str = "both",
    grid: Grid | None = None,
    tol: float = 1.0,
    sphere_deg: float = 4.0,
    sensitivity: bool = True,
    progress: bool = True,
) -> int:
    from tqdm import tqdm

    from .. import load_paper_values, resolve_models

    t_start, c_start = time.perf_counter(), time.process_time()
    grid = grid or Grid()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paper = load_paper_values()
    todo, skipped = resolve_models(model)
    for k, why in skipped.items():
        print(f"wfs study --variants: skipping {k}: {why}", file=sys.stderr)
    docs, code = [], 0
    for key, spec in todo:
        bar = tqdm(disable=not progress, file=sys.stderr, desc=f"variants {key}", unit="polytope", dynamic_ncols=True)
        try:
            res, runner = run_grid(
                key, spec, grid, paper, tol=tol, sphere_deg=sphere_deg, tick=lambda b=bar: b.update(1)
            )
            t0, c0 = time.perf_counter(), time.process_time()
            sens = {}
            if sensitivity:
                best = res.row(res.order()[0], with_tables=False)
                bases = {"default": (DEFAULT_VARIANT, DEFAULT_READING)}
                if np.isfinite(best["scores"]["combined"]) and (best["variant"], best["reading"]) != bases["default"]:
                    bases["best"] = (best["variant"], best["reading"])
                for which, (v, rd) in bases.items():
                    sens[which] = run_sensitivity(runner, v, rd, paper)
            res.timings["sensitivity_s"] = time.perf_counter() - t0
            res.timings["sensitivity_cpu_s"] = time.process_time() - c0
            res.counts["sensitivity_polytopes"] = runner.counts["polytopes"] - res.counts["polytopes"]
            res.counts["states_total"] = runner.counts["states"]
        except (ImportError, RuntimeError, OSError) as exc:
            msg = f"{type(exc).__name__}: {str(exc).strip().splitlines()[0] if str(exc).strip() else ''}"
            skipped[key] = f"model could not be run ({msg})"
            print(f"wfs study --variants: {key} failed: {msg}", file=sys.stderr)
            code = 1
            continue
        finally:
            bar.close()
        mdir = out / "variants" / key
        mdir.mkdir(parents=True, exist_ok=True)
        for which, s in sens.items():
            sensitivity_figure(
                s,
                _figure_title(key, which),
                mdir / f"sensitivity_{which}.png",
            )
        doc = model_document(res, paper, sens, grid)
        doc["timings"]["total_s"] = time.perf_counter() - t_start
        (mdir / "variants.json").write_text(json.dumps(_jsonable(doc), indent=1))
        docs.append(doc)
        print(
            f"wfs study --variants: {key}: {res.timings['grid_total_s']:.0f} s grid, {res.timings['sensitivity_s']:.0f} s sensitivity -> {mdir}",
            file=sys.stderr,
        )
    meta = {
        "command": f"wfs study --variants --out {out_dir} --model {model}"
        + ("" if grid == Grid() else " --grid small"),
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "tol": tol,
        "sphere_deg": sphere_deg,
        "total_s": time.perf_counter() - t_start,
        "total_cpu_s": time.process_time() - c_start,
        "niceness": os.nice(0),
    }
    meta["skipped"] = skipped
    meta["grid"] = grid.describe()
    meta["models"] = [d["model"] for d in docs]
    (out / "variants" / "meta.json").write_text(json.dumps(_jsonable(meta), indent=1))
    (out / "variants.md").write_text(render(docs, skipped, meta, meta["grid"]))
    print(f"wfs study --variants: report {out / 'variants.md'} ({meta['total_s']:.0f} s)", file=sys.stderr)
    return code if docs else 1


def render_saved(out_dir, figures: bool = True) -> Path:
    """Re-render ``out_dir/variants.md`` (and, with ``figures``, the sensitivity figures) from the
    saved ``variants/meta.json`` and per-model JSON, without recomputing."""
    out = Path(out_dir)
    meta = json.loads((out / "variants" / "meta.json").read_text())
    docs = [json.loads((out / "variants" / k / "variants.json").read_text()) for k in meta["models"]]
    if figures:
        for doc in docs:
            for which, s in doc["sensitivity"].items():
                sensitivity_figure(
                    s,
                    _figure_title(doc["model"], which),
                    out / "variants" / doc["model"] / f"sensitivity_{which}.png",
                )
    (out / "variants.md").write_text(render(docs, meta.get("skipped", {}), meta, meta["grid"]))
    return out / "variants.md"
