"""The WFS of one posture's LP data under a set of options: ICHM, then the GH quantities."""

from __future__ import annotations

import time
from collections.abc import Callable

from ..lp import make_backend
from ..lp.base import LPBackend
from .basis import BasisSet
from .gh import add_gh_quantities
from .ichm import ICHMSettings, ichm
from .problem import LPData, WFSOptions, build_lp
from .result import WFSResult


def ichm_settings(options: WFSOptions) -> ICHMSettings:
    """The ICHM settings of ``options`` (the time budget is a deadline: :func:`solve_wfs`)."""
    return ICHMSettings(tol=options.tol, max_lps=options.max_lps)


def solve_wfs(
    lp: LPData,
    options: WFSOptions,
    backend: LPBackend,
    seeds: BasisSet | None = None,
    deadline: float | None = None,
    preempt: Callable[[], bool] | None = None,
) -> WFSResult:
    """The result of the ICHM on ``lp`` with the GH quantities of its vertices, cut at
    ``deadline`` (``time.perf_counter()``; None: ``options.time_budget`` from now, 0 = none) or
    when ``preempt()`` is true (asked between LP batches)."""
    if deadline is None and options.time_budget > 0:
        deadline = time.perf_counter() + options.time_budget
    res = ichm(lp, backend, ichm_settings(options), seeds, deadline, preempt)
    add_gh_quantities(res, lp, options.ratio_cc, options.ratio_ap)
    res.options, res.backend = options, backend
    return res


def compute_wfs(state, options: WFSOptions | None = None, backend: LPBackend | None = None) -> WFSResult:
    """Cold WFS of one :class:`~wfs_ros.models.base.ArmState`."""
    options = options or WFSOptions()
    return solve_wfs(build_lp(state, options), options, backend or make_backend(options.lp))
