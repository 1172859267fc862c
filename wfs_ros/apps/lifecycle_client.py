"""A managed node's lifecycle over its standard services (no ros2cli needed).

:class:`LifecycleClient` wraps ``~/get_state``, ``~/get_available_transitions`` and
``~/change_state`` of a target node; ``wfs lifecycle get|set NODE [TRANSITION|STATE]``
(:func:`main`) is the command-line equivalent of ``ros2 lifecycle get|set``.  ``set`` takes a
transition label (configure, activate, deactivate, cleanup, shutdown) or the label of the state to
reach by one transition (inactive, active, unconfigured, finalized).
"""

from __future__ import annotations

import argparse
import sys
import time

from .service_client import ServiceClient, ServiceError


class LifecycleError(ServiceError):
    """The node's lifecycle services are not there, did not answer in time, or the transition is
    not available in its current state."""


#: the primary state each transition state leads to on success
REACHES = {
    "configuring": "inactive",
    "activating": "active",
    "deactivating": "inactive",
    "cleaningup": "unconfigured",
    "shuttingdown": "finalized",
}


class LifecycleClient(ServiceClient):
    error = LifecycleError
    client_name = "wfs_lifecycle_client"

    def get(self) -> str:
        """The current state's label (``unconfigured``, ``inactive``, ``active``, ``finalized``, ...)."""
        from lifecycle_msgs.srv import GetState

        return str(self._call(GetState, "get_state", GetState.Request()).current_state.label)

    def transitions(self) -> list[tuple[int, str, str]]:
        """``(id, label, primary state it reaches)`` of the transitions available now."""
        from lifecycle_msgs.srv import GetAvailableTransitions

        res = self._call(GetAvailableTransitions, "get_available_transitions", GetAvailableTransitions.Request())
        return [
            (int(t.transition.id), str(t.transition.label), REACHES.get(t.goal_state.label, str(t.goal_state.label)))
            for t in res.available_transitions
        ]

    def set(self, target: str) -> tuple[bool, str, float]:
        """Trigger the transition ``target`` (a transition label, or the label of the state it
        reaches); ``(success, state after it, seconds the call took)``."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState

        available = self.transitions()
        chosen = [t for t in available if t[1] == target] or [t for t in available if t[2] == target]
        if not chosen:
            state = self.get()
            labels = sorted({t[1] for t in available} | {t[2] for t in available})
            raise LifecycleError(f"no transition {target!r} from state {state!r}; available: {labels}")
        tid, label, goal = chosen[0]
        t0 = time.perf_counter()
        res = self._call(
            ChangeState, "change_state", ChangeState.Request(transition=Transition(id=tid, label=label)), resend=False
        )
        dt = time.perf_counter() - t0
        # a node may exit once finalized: its state is then the transition's goal
        return bool(res.success), goal if res.success else self.get(), dt


def add_parser(sub) -> None:
    """``wfs lifecycle ...`` sub-commands (for :mod:`wfs_ros.apps.cli`)."""
    p = sub.add_parser(
        "lifecycle",
        help="get/set a managed node's lifecycle state (pip-only equivalent of `ros2 lifecycle`)",
        description="A managed node's lifecycle over its services (ROS_DOMAIN_ID from the environment).",
    )
    p.add_argument("--timeout", type=float, default=30.0, help="s to wait for the node and a transition (default 30)")
    ps = p.add_subparsers(dest="lifecycle_cmd", required=True)
    a = ps.add_parser("get", help="the current state")
    a.add_argument("node", nargs="?", default="/wfs_node")
    a = ps.add_parser("set", help="trigger a transition (label, or the state it leads to)")
    a.add_argument("node")
    a.add_argument("target", metavar="TRANSITION|STATE")
    a = ps.add_parser("list", help="the transitions available now")
    a.add_argument("node", nargs="?", default="/wfs_node")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    """Exit code 0, 1 when the transition failed, 2 when the node did not answer or the
    transition is not available."""
    client = None
    try:
        client = LifecycleClient(args.node, timeout_s=args.timeout)
        if args.lifecycle_cmd == "get":
            print(client.get())
        elif args.lifecycle_cmd == "list":
            for _tid, label, goal in client.transitions():
                print(f"{label} -> {goal}")
        else:
            ok, state, dt = client.set(args.target)
            if not ok:
                print(f"wfs lifecycle: {args.target} failed after {dt:.3f} s; now {state}", file=sys.stderr)
                return 1
            print(f"{args.target}: {state} ({dt:.3f} s)")
        return 0
    except LifecycleError as exc:
        print(f"wfs lifecycle: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
