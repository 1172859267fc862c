"""The verdicts on the paper's claims P1-P4, each with its criterion, from the numbers of
:func:`.analysis.derive_numbers`."""

from __future__ import annotations

import numpy as np

from .analysis import CONSTRAINED

#: P4 expectation (paper Introduction): sign of (constrained - dislocating) mean group tension
P4_EXPECTED = {"ROTCUFF": +1, "BIC": +1, "DELT": -1, "PECM": -1}


def verdicts(num: dict, tol: float, f_max: float) -> dict:
    """Verdict on each claim P1-P4 of the paper, with the criterion used (see the report)."""
    P = list(num["table2"])
    out = {}
    red = {p: num["table2"][p]["disloc+comp"]["max_set"] for p in P}
    worst = min(min(v for v in num["table2"][p][m]["hull"].values()) for p in P for m in CONSTRAINED)
    ok1 = all(v > tol for v in red.values())
    out["P1"] = {
        "criterion": (
            f"the largest force (max vertex norm) with both GH constraints is lower than without by more "
            f"than the ICHM tolerance ({tol:g} N) in every posture, and no Table-2 difference is below "
            f"-{tol:g} N (constrained set inside the unconstrained one, up to the tolerance)"
        ),
        "values": {"max_force_reduction_N": red, "lowest_table2_difference_N": worst},
        "verdict": "supported"
        if ok1 and worst >= -tol
        else ("partly supported" if ok1 or any(v > tol for v in red.values()) else "not supported"),
    }
    inside = all(
        (num["gh"][p]["disloc"]["qp_strict_pct"] or 0) == 0 and (num["gh"][p]["disloc"]["lp_strict_pct"] or 0) == 0
        for p in P
    )
    active = {p: num["gh"][p]["solver_independent"]["outside_ellipse_set_pct"] for p in P}
    out["P2"] = {
        "criterion": (
            "with the non-dislocation constraint (inscribed 16-gon), no WFS vertex has its GH JRF outside the "
            "ellipse (strict count, both the LP and the minimum-effort tensions) in any posture, while some "
            "unconstrained WFS vertices lie outside the constrained set for every tension distribution "
            "(the constraint is active)"
        ),
        "values": {
            "constrained_outside_pct": {
                p: [num["gh"][p]["disloc"]["qp_strict_pct"], num["gh"][p]["disloc"]["lp_strict_pct"]] for p in P
            },
            "unconstrained_outside_for_every_distribution_pct": active,
        },
        "verdict": (
            "supported"
            if inside and any((v or 0) > 0 for v in active.values())
            else ("supported but vacuous (constraint never active)" if inside else "not supported")
        ),
    }
    cmax = {p: num["compression"][p]["disloc+comp"]["set_max"] for p in P}
    c0 = {p: num["compression"][p]["none"]["set_max"] for p in P}
    ok3 = all(cmax[p] <= f_max + 1e-2 and cmax[p] < c0[p] - 1e-6 for p in P)
    out["P3"] = {
        "criterion": (
            f"the largest GH compression over every feasible tension set (one LP) is at most f_max = {f_max:g} N "
            "with both constraints and lower than without constraints, in every posture"
        ),
        "values": {"max_compression_with_N": cmax, "max_compression_without_N": c0},
        "verdict": "supported" if ok3 else "not supported",
    }
    checks = {}
    for p in P:
        co = num["coordination"][p]
        if co["n_dislocating"] == 0:
            continue
        for g, sign in P4_EXPECTED.items():
            if g not in co["groups"]:
                continue
            d = co["groups"][g]["disloc"][0] - co["groups"][g]["none_dislocating"][0]
            checks[f"{p}/{g}"] = {
                "change_N": d,
                "expected": "+" if sign > 0 else "-",
                "agrees": bool(np.sign(d) == sign),
            }
    n_ok = sum(c["agrees"] for c in checks.values())
    out["P4"] = {
        "criterion": (
            "minimum-effort tensions, compression limit off: the mean group tension over the vertices of the WFS "
            "with the non-dislocation constraint, minus that over the dislocating vertices of the unconstrained "
            "WFS, is > 0 for ROTCUFF and BIC and < 0 for DELT and PECM; supported if every posture and group "
            "agrees, partly if at least half do"
        ),
        "values": checks,
        "agree": f"{n_ok}/{len(checks)}",
        "verdict": (
            "supported"
            if checks and n_ok == len(checks)
            else ("partly supported" if checks and n_ok >= len(checks) / 2 else "not supported")
        ),
    }
    return out
