"""A node's parameters over its standard rclpy parameter services (no ros2cli needed).

:class:`ParamClient` wraps ``~/list_parameters``, ``~/get_parameters``, ``~/set_parameters``
and ``~/describe_parameters`` of a target node, blocking with a timeout (it spins its own
node).  :class:`ParamSnapshot` reads every parameter without blocking, for a program that spins
an executor already (``wfs_record``).  ``wfs param list|get|set|describe`` (:func:`main`) is
the command-line equivalent of ``ros2 param ...``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from typing import Any

from .service_client import ServiceClient, ServiceError

__all__ = ["ParamClient", "ParamSnapshot", "ParamError", "main", "python_value", "parse_value"]

TYPE_NAMES = {
    0: "not set",
    1: "bool",
    2: "integer",
    3: "double",
    4: "string",
    5: "byte_array",
    6: "bool_array",
    7: "integer_array",
    8: "double_array",
    9: "string_array",
}


class ParamError(ServiceError):
    """The node's parameter services are not there or did not answer in time."""


def _service(node_name: str, what: str) -> str:
    return node_name.rstrip("/") + "/" + what


def python_value(parameter_value) -> Any:
    """A ``rcl_interfaces/msg/ParameterValue`` as a plain Python value (None when not set)."""
    from rclpy.parameter import parameter_value_to_python

    return parameter_value_to_python(parameter_value)


def parse_value(text: str, declared_type: int | None = None):
    """A ``ParameterValue`` from a command-line string, typed as YAML reads it (as ``ros2 param
    set`` does); an integer (array) for a parameter declared as double (array) becomes a double."""
    from rcl_interfaces.msg import ParameterType
    from rclpy.parameter import get_parameter_value

    v = get_parameter_value(text)
    if declared_type == ParameterType.PARAMETER_DOUBLE and v.type == ParameterType.PARAMETER_INTEGER:
        v.type, v.double_value = ParameterType.PARAMETER_DOUBLE, float(v.integer_value)
    elif declared_type == ParameterType.PARAMETER_DOUBLE_ARRAY and v.type == ParameterType.PARAMETER_INTEGER_ARRAY:
        v.type, v.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, [float(x) for x in v.integer_array_value]
    return v


class ParamSnapshot:
    """Reads all parameters of ``node_name`` through ``node``'s executor, without blocking:
    call :meth:`poll` from the spin loop until :attr:`done`; then :attr:`values` (name ->
    value, None for one declared without a value) is set.  :meth:`restart` reads them again.

    rclpy answers a ``get_parameters`` request with no values at all when one of the names is
    declared but not set (e.g. ``hand_point``); the names are then asked one by one, one
    request at a time (the service's response queue holds 10).  A request
    unanswered after ``retry_s`` is sent again (a response can be lost while the service's
    endpoints are still being matched, e.g. just after the node started)."""

    def __init__(self, node, node_name: str, retry_s: float = 2.0):
        from rcl_interfaces.srv import GetParameters, ListParameters

        self.node_name = node_name
        self.retry_s = float(retry_s)
        self._list = node.create_client(ListParameters, _service(node_name, "list_parameters"))
        self._get = node.create_client(GetParameters, _service(node_name, "get_parameters"))
        self.restart()

    def restart(self) -> None:
        self.values: dict[str, Any] | None = None
        self._f_list = self._f_get = None
        self._f_each: dict[str, Any] | None = None
        self._names: list[str] = []
        self._sent_at = 0.0

    @property
    def done(self) -> bool:
        return self.values is not None

    @property
    def available(self) -> bool:
        return self._list.service_is_ready() and self._get.service_is_ready()

    def poll(self) -> bool:
        """Advance the requests; True once the values are there."""
        from rcl_interfaces.srv import GetParameters, ListParameters

        if self.values is not None:
            return True
        if self._f_list is not None and time.monotonic() - self._sent_at > self.retry_s:
            self.restart()  # a request went unanswered: start again
        if self._f_list is None:
            if self.available:
                self._sent_at = time.monotonic()
                self._f_list = self._list.call_async(ListParameters.Request(depth=0))
            return False
        if self._f_get is None:
            if not self._f_list.done():
                return False
            res = self._f_list.result()
            self._names = sorted(res.result.names) if res is not None else []
            self._sent_at = time.monotonic()
            self._f_get = self._get.call_async(GetParameters.Request(names=self._names))
            return False
        if self._f_each is None:
            if not self._f_get.done():
                return False
            res = self._f_get.result()
            vals = list(res.values) if res is not None else []
            if len(vals) == len(self._names):
                self.values = {n: python_value(v) for n, v in zip(self._names, vals)}
                return True
            self._f_each = {}
        pending = [n for n, f in self._f_each.items() if not f.done()]
        if pending:
            return False
        todo = [n for n in self._names if n not in self._f_each]
        if todo:
            self._sent_at = time.monotonic()
            self._f_each[todo[0]] = self._get.call_async(GetParameters.Request(names=[todo[0]]))
            return False
        self.values = {}
        for n, f in self._f_each.items():
            res = f.result()
            self.values[n] = python_value(res.values[0]) if res is not None and len(res.values) == 1 else None
        return True


class ParamClient(ServiceClient):
    """Blocking parameter calls to ``node_name`` from a node of its own (own context, ``domain``:
    default the environment's ``ROS_DOMAIN_ID``)."""

    error = ParamError
    client_name = "wfs_param_client"

    def list(self) -> list[str]:
        from rcl_interfaces.srv import ListParameters

        return sorted(self._call(ListParameters, "list_parameters", ListParameters.Request(depth=0)).result.names)

    def get(self, names: Sequence[str] | None = None) -> dict[str, Any]:
        """name -> value (None for a parameter that is not set or not declared)."""
        from rcl_interfaces.srv import GetParameters

        names = self.list() if names is None else list(names)
        res = self._call(GetParameters, "get_parameters", GetParameters.Request(names=names))
        if len(res.values) == len(names):
            return {n: python_value(v) for n, v in zip(names, res.values)}
        out = {}  # one of them is declared without a value (see ParamSnapshot): ask one by one
        for n in names:
            r = self._call(GetParameters, "get_parameters", GetParameters.Request(names=[n]))
            out[n] = python_value(r.values[0]) if len(r.values) == 1 else None
        return out

    def describe(self, names: Sequence[str]) -> list:
        from rcl_interfaces.srv import DescribeParameters

        return list(
            self._call(
                DescribeParameters, "describe_parameters", DescribeParameters.Request(names=list(names))
            ).descriptors
        )

    def set(self, name: str, text: str) -> tuple[bool, str]:
        """Set one parameter from a command-line string; ``(successful, reason)``."""
        from rcl_interfaces.msg import Parameter
        from rcl_interfaces.srv import SetParameters

        (desc,) = self.describe([name])
        value = parse_value(text, desc.type or None)
        res = self._call(
            SetParameters, "set_parameters", SetParameters.Request(parameters=[Parameter(name=name, value=value)])
        )
        r = res.results[0]
        return bool(r.successful), str(r.reason)


def add_parser(sub) -> None:
    """``wfs param ...`` sub-commands (for :mod:`wfs_ros.apps.cli`)."""
    p = sub.add_parser(
        "param",
        help="list/get/set/describe a node's parameters (pip-only equivalent of `ros2 param`)",
        description="A node's parameters over its rclpy parameter services (ROS_DOMAIN_ID from the environment).",
    )
    p.add_argument("--timeout", type=float, default=5.0, help="s to wait for the node (default 5)")
    ps = p.add_subparsers(dest="param_cmd", required=True)
    a = ps.add_parser("list", help="parameter names")
    a.add_argument("node", nargs="?", default="/wfs_node")
    a = ps.add_parser("get", help="values (all when no NAME is given)")
    a.add_argument("node")
    a.add_argument("names", nargs="*", metavar="NAME")
    a.add_argument("--json", action="store_true", help="one JSON object")
    a = ps.add_parser("set", help="set one parameter (typed as YAML reads VALUE; refused with the node's reason)")
    a.add_argument("node")
    a.add_argument("name")
    a.add_argument("value")
    a = ps.add_parser("describe", help="type, description, range, read-only")
    a.add_argument("node")
    a.add_argument("names", nargs="+", metavar="NAME")
    p.set_defaults(func=main)


def _range(d) -> str:
    if d.floating_point_range:
        r = d.floating_point_range[0]
        return f" range [{r.from_value:g}, {r.to_value:g}]"
    if d.integer_range:
        r = d.integer_range[0]
        return f" range [{r.from_value}, {r.to_value}]"
    return ""


def main(args: argparse.Namespace) -> int:
    """Exit code 0, 1 when a set was refused, 2 when the node did not answer."""
    client = None
    try:
        client = ParamClient(args.node, timeout_s=args.timeout)
        if args.param_cmd == "list":
            for n in client.list():
                print(n)
        elif args.param_cmd == "get":
            vals = client.get(args.names or None)
            if args.json:
                print(json.dumps(vals))
            else:
                for n, v in vals.items():
                    print(f"{n}: {v!r}" if v is not None else f"{n}: (not set)")
        elif args.param_cmd == "set":
            ok, reason = client.set(args.name, args.value)
            if not ok:
                print(f"wfs param: set {args.name} refused: {reason}", file=sys.stderr)
                return 1
            print(f"set {args.name} = {args.value}")
        elif args.param_cmd == "describe":
            for d in client.describe(args.names):
                ro = " read-only" if d.read_only else ""
                print(f"{d.name}: {TYPE_NAMES.get(d.type, d.type)}{_range(d)}{ro}; {d.description}")
        return 0
    except ParamError as exc:
        print(f"wfs param: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
