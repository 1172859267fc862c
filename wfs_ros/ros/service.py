"""``~/max_force`` (wfs_msgs/srv/MaxForce): the exact LP along one direction at the latest posture.

The request's direction and the answer's vectors are in the output frame of that posture's answer
(``base_frame`` with its thorax pose, else the thorax frame); the LP runs in the thorax frame."""

from __future__ import annotations

import math

import numpy as np

from ..conventions import CONSTRAINT_MODES, Status
from ..core.exact import ray_lp
from ..core.problem import build_lp
from ..lp import make_backend
from .convert import time_msg


def _xyz(msg, v) -> None:
    msg.x, msg.y, msg.z = (float(x) for x in v)


def answer_max_force(request, response, latest, cfg):
    """Fill ``response`` for ``request``; ``latest`` = ``(stamp_ns, Cycle, OutputFrame)`` of the
    newest good cycle (None before the first), ``cfg`` the node's RuntimeConfig.  Raises nothing it can
    catch: failures become a status."""
    response.success = False
    try:
        if latest is None:
            response.status = Status.INPUT_REJECTED.code
            response.message = "no joint state has been processed yet"
            return response
        stamp, cyc, frame = latest
        response.stamp = time_msg(stamp)
        response.coordinates = [float(x) for x in cyc.q]
        u = np.array([request.direction.x, request.direction.y, request.direction.z], float)
        if not np.all(np.isfinite(u)) or np.linalg.norm(u) < 1e-12:
            response.status = Status.INPUT_REJECTED.code
            response.message = "direction must be finite and non-zero"
            return response
        mode = request.constraints or cfg.options.constraints
        if mode not in CONSTRAINT_MODES:
            response.status = Status.INPUT_REJECTED.code
            response.message = f"constraints must be '' or one of {list(CONSTRAINT_MODES)}, got {mode!r}"
            return response
        opts = cfg.options.with_(constraints=mode)
        lp = build_lp(cyc.state, opts, bounds=(cyc.lp.lb, cyc.lp.ub))  # the subject's, fatigued
        lam, t = ray_lp(lp, frame.to_model(u), None, backend=make_backend(opts.lp))
        if t is None or not math.isfinite(lam):
            empty = Status.GH_INFEASIBLE if mode != "none" else Status.INFEASIBLE
            response.status = empty.code
            response.message = (
                f"no feasible hand force along {np.round(u / np.linalg.norm(u), 4).tolist()} "
                f"with constraints {mode!r} (LP infeasible or failed)"
            )
            return response
        t = np.asarray(t, float)
        jw = lp.jrf_world(t)
        response.success = True
        response.status = Status.OK.code
        response.message = f"constraints {mode}"
        response.force = float(lam)
        _xyz(response.force_vector, frame.from_model(lp.force(t)))
        response.muscle_names = list(cyc.state.muscles)
        response.tensions = [float(x) for x in t]
        _xyz(response.jrf_world, frame.from_model(jw))
        _xyz(response.jrf_gf, jw @ lp.R_0_GF)
    except Exception as exc:  # noqa: BLE001 - any failure is the service's answer
        response.success = False
        response.status = Status.SOLVER_FAILURE.code
        response.message = f"{type(exc).__name__}: {exc}"
    return response
