"""The section of ``variants.md`` for one model: the ranking, the default and best rows beside the
paper's tables, the marginals, the per-number summary and the sensitivity."""

from __future__ import annotations

import numpy as np

from ..analysis import TABLE2_COLUMNS
from ..report import fmt
from . import MODES, POSTURES, READING_DIMS, VARIANT_DIMS
from .sensitivity import FORCE_HEADLINES, PARAMETERS, SHARE_HEADLINES, amplitudes, inner_values

SHOWN = 12  # rows of the ranking in variants.md
SIDE_BY_SIDE = 3  # best variants whose tables are shown beside the paper's
MODE_LABEL = {"disloc": "ON / OFF", "disloc+comp": "ON / ON"}


def reproduced(paper_value: float, error: float, is_share: bool) -> bool:
    """A number counts as reproduced within 5 pp (shares) or max(5 N, 20 % of the paper's value)."""
    return error <= (5.0 if is_share else max(5.0, 0.2 * abs(paper_value)))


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
