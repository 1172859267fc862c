"""config/wfs.yaml and the node's parameter table (wfs_ros/ros/param_table.py) agree; no rclpy."""

from __future__ import annotations

from pathlib import Path

import yaml

from wfs_ros.ros.param_table import BY_NAME, PARAMETERS, TYPES, build_runtime_config

CONFIG = Path(__file__).resolve().parents[2] / "config" / "wfs.yaml"

#: values of config/wfs.yaml that differ from the table's defaults on purpose (name -> why)
DELIBERATE_OVERRIDES: dict[str, str] = {}


def _ros_type(value) -> str:
    """The ROS 2 type rcl gives a YAML value (a list of ints is an integer array, mixed lists are refused)."""
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list) and value:
        kinds = {_ros_type(v) for v in value}
        return f"{kinds.pop()}_array" if len(kinds) == 1 else f"mixed array {sorted(kinds)}"
    return type(value).__name__


def _problems(values: dict) -> list[str]:
    """What the node would refuse, or what differs from the defaults without being listed."""
    out = []
    for name, value in values.items():
        p = BY_NAME.get(name)
        if p is None:
            out.append(f"{name}: not a parameter")
            continue
        if _ros_type(value) != p.type:
            out.append(f"{name}: {_ros_type(value)}, the table's is {p.type}")
            continue
        if p.range is not None and not (p.range[0] <= value <= p.range[1]):
            out.append(f"{name}: {value} outside {p.range}")
        if p.choices is not None and value not in p.choices:
            out.append(f"{name}: {value!r} not in {p.choices}")
        if value != p.default and name not in DELIBERATE_OVERRIDES:
            out.append(f"{name}: {value!r}, the default is {p.default!r}")
    return out


def _config() -> dict:
    doc = yaml.safe_load(CONFIG.read_text())
    assert list(doc) == ["/**"], list(doc)
    return doc["/**"]["ros__parameters"]


def test_every_parameter_has_a_ros_type_and_a_valid_default():
    for p in PARAMETERS:
        assert p.type in TYPES, p.name
        if p.default is None:
            continue
        assert _ros_type(p.default) == p.type, p.name
        if p.range is not None:
            assert p.range[0] <= p.default <= p.range[1], p.name
            assert p.type in ("integer", "double"), p.name
        if p.choices is not None:
            assert p.default in p.choices, p.name
    build_runtime_config({p.name: p.default for p in PARAMETERS})


def test_config_file_agrees_with_the_table():
    values = _config()
    assert _problems(values) == []
    # the file lists every parameter but those that start unset (it shows them commented out)
    assert {p.name for p in PARAMETERS} - set(values) == {p.name for p in PARAMETERS if p.default is None}
    assert set(DELIBERATE_OVERRIDES) <= set(values)
    build_runtime_config({**{p.name: p.default for p in PARAMETERS}, **values})


def test_the_check_sees_a_bad_config():
    """Positive control: an unknown key, an integer for a double, a value out of range, a bad choice,
    an integer array for a double array and a changed default are all reported."""
    values = {
        **_config(),
        "tolerance": 1.0,
        "f_max": 1500,
        "sides": 2,
        "lp": "cplex",
        "output_directions": [1, 0, 0],
        "tol": 2.0,
    }
    assert sorted(_problems(values)) == sorted(
        [
            "f_max: integer, the table's is double",
            "sides: 2 outside (3, 360)",
            "sides: 2, the default is 16",
            "tol: 2.0, the default is 1.0",
            "lp: 'cplex' not in ('highs', 'osqp', 'scipy')",
            "lp: 'cplex', the default is 'highs'",
            "output_directions: integer_array, the table's is double_array",
            "tolerance: not a parameter",
        ]
    )
