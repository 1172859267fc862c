"""The node's parameters on rclpy: declaring the table of :mod:`wfs_ros.ros.param_table` on a node,
reading their values, and checking the command line's ``-p`` values were applied.

:func:`declare` needs a node created with ``automatically_declare_parameters_from_overrides=True``:
then every override (``--params-file``, ``-p``, ``parameter_overrides``) is a declared parameter
when it runs, which is how it sees (public rclpy API) an override that is not in the table.
"""

from __future__ import annotations

import numpy as np

from .param_table import BY_NAME, PARAMETERS, Param, StartupError, one_of


def _descriptor(p: Param):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    extra = {}
    if p.range is not None:
        lo, hi = p.range
        if p.type == "integer":
            extra["integer_range"] = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            extra["floating_point_range"] = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    if p.choices is not None:
        extra["additional_constraints"] = one_of(p.choices)
    return ParameterDescriptor(description=p.description, read_only=p.read_only, **extra)


#: string parameters whose word for "none" YAML reads as false (``-p rerun:=off``): false means it
FALSE_MEANS = {"rerun": "off"}
#: parameters rclpy declares on every node itself
RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")
#: prefix of the QoS overrides, declared by rclpy when the endpoints are created
QOS_PREFIX = "qos_overrides."


def _override_is_false(node, name: str, declared: set[str]) -> bool:
    """Whether the override of ``name`` is the bool false; undeclares ``name`` (an override that
    was declared automatically, or the untyped probe that reads it)."""
    from rcl_interfaces.msg import ParameterDescriptor

    if name in declared:
        value = node.get_parameter(name).value
    else:
        value = node.declare_parameter(name, None, ParameterDescriptor(dynamic_typing=True)).value
    node.undeclare_parameter(name)
    return value is False


def declare(node) -> None:
    """Declare every parameter of the table on ``node``, with its descriptor and its override if
    one is given; refuses an override the table does not have (StartupError)."""
    from rclpy.parameter import Parameter

    declared = set(node.list_parameters([], 0).names)  # rclpy's own and the overrides
    false = {name for name in FALSE_MEANS if _override_is_false(node, name, declared)}
    for name in declared - set(FALSE_MEANS):
        if name in BY_NAME or name.startswith(QOS_PREFIX):
            node.undeclare_parameter(name)  # declared again with its descriptor (the QoS: by rclpy)
    unset = {"double_array": Parameter.Type.DOUBLE_ARRAY, "string_array": Parameter.Type.STRING_ARRAY}
    for p in PARAMETERS:
        default = FALSE_MEANS[p.name] if p.name in false else unset[p.unset] if p.default is None else p.default
        try:
            node.declare_parameter(p.name, default, _descriptor(p), ignore_override=p.name in false)
        except Exception as exc:
            raise StartupError(f"parameter '{p.name}': {exc}") from exc
    unknown = sorted(
        n for n in declared if n not in BY_NAME and n not in RCLPY_PARAMETERS and not n.startswith(QOS_PREFIX)
    )
    if unknown:
        raise StartupError(f"unknown parameter(s) {unknown}; known: {sorted(BY_NAME)}")


def values(node) -> dict:
    """Every parameter's current value (None for an unset one)."""
    from rclpy.exceptions import ParameterUninitializedException

    out = {}
    for name in BY_NAME:
        try:
            out[name] = node.get_parameter(name).value
        except ParameterUninitializedException:
            out[name] = None
    return out


def check_command_line(node, argv, node_name: str) -> None:
    """rcl merges ``-p`` values into the ``--params-file`` ones and silently keeps the file's
    value when the types differ: refuse (StartupError) instead of running with another value."""
    for name, raw in command_line_parameters(argv or [], node_name):
        if name not in BY_NAME and name not in RCLPY_PARAMETERS and not name.startswith(QOS_PREFIX):
            raise StartupError(f"unknown parameter '{name}' on the command line; known: {sorted(BY_NAME)}")
        value = node.get_parameter(name).value if name in BY_NAME else None
        if name in FALSE_MEANS and value == FALSE_MEANS[name] and applied(False, raw):
            continue
        if name in BY_NAME and not applied(value, raw):
            p = node.get_parameter(name)
            raise StartupError(
                f"parameter '{name}': command-line value {raw!r} was not applied (the parameter is "
                f"{p.type_.name}, now {p.value!r}): wrong type?"
            )


def command_line_parameters(argv, node_name: str = "wfs_node") -> list:
    """``(name, raw value)`` of every ``-p`` / ``--param NAME:=VALUE`` after ``--ros-args``
    (``NODE:NAME:=VALUE`` only for this node)."""
    out, ros, i = [], False, 0
    args = list(argv)
    while i < len(args):
        a = args[i]
        if a == "--ros-args":
            ros = True
        elif a == "--":
            ros = False
        elif ros and a in ("-p", "--param") and i + 1 < len(args) and ":=" in args[i + 1]:
            name, raw = args[i + 1].split(":=", 1)
            if ":" in name:
                node, name = name.rsplit(":", 1)
                if node.strip("/").split("/")[-1] != node_name:
                    name = None
            if name:
                out.append((name, raw))
            i += 1
        i += 1
    return out


def applied(value, raw: str) -> bool:
    """Whether a parameter's value is what the command line asked for (``raw``, YAML text)."""
    import yaml

    if isinstance(value, str) and value == raw:
        return True
    try:
        want = yaml.safe_load(raw)
    except yaml.YAMLError:
        return False
    if isinstance(value, str) or isinstance(want, str):
        return isinstance(value, str) and isinstance(want, str) and value == want
    if isinstance(value, bool) or isinstance(want, bool):
        return value is want or (isinstance(value, bool) and isinstance(want, bool) and value == want)
    try:
        a = np.asarray(list(value) if not np.isscalar(value) else value, dtype=float)
        b = np.asarray(want, dtype=float)
        return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))
    except (TypeError, ValueError):
        return value == want
