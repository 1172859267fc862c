"""The reference assistance controller's math (wfs_ros.apps.assist.assistance)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wfs_ros.apps.assist import assistance

U = np.array([0.6, -0.0, 0.8])  # a unit direction


def test_zero_well_inside_the_limits():
    for k in (0.0, 0.1, 0.3, 0.49):
        a = assistance(k * 100.0 * U, 100.0, ellipse_measure=0.3, utilization_limit=0.5, ellipse_limit=0.8)
        assert np.array_equal(a.robot, np.zeros(3))
        assert np.allclose(a.human, k * 100.0 * U)
        assert a.share == 1.0


def test_grows_monotonically_beyond_the_utilization_limit_and_never_exceeds_the_capacity():
    cap, lim = 120.0, 0.6
    sizes = np.linspace(0.0, 4.0 * cap, 200)
    robot = []
    for f in sizes:
        a = assistance(f * U, cap, utilization_limit=lim)
        assert np.allclose(a.robot + a.human, f * U)
        assert np.linalg.norm(a.human) <= lim * cap * (1 + 1e-12)
        assert np.linalg.norm(a.human) <= cap
        # the split is along the required force
        assert np.allclose(np.cross(a.robot, U), 0.0, atol=1e-9)
        robot.append(np.linalg.norm(a.robot))
    robot = np.array(robot)
    assert np.all(np.diff(robot) >= -1e-12)
    assert np.all(robot[sizes <= lim * cap] == 0.0)
    beyond = sizes > lim * cap
    assert np.allclose(robot[beyond], sizes[beyond] - lim * cap)


def test_ellipse_term_ramps_from_the_limit_to_the_ellipse():
    R = 10.0 * U  # well inside the utilization limit
    shares = [assistance(R, 1000.0, e, 0.5, 0.8).share for e in np.linspace(0.0, 1.2, 121)]
    assert np.all(np.diff(shares) <= 1e-12)  # the robot's part grows with the measure
    assert assistance(R, 1000.0, 0.8, 0.5, 0.8).share == 1.0
    assert assistance(R, 1000.0, 0.9, 0.5, 0.8).share == pytest.approx(0.5)
    assert assistance(R, 1000.0, 1.0, 0.5, 0.8).share == 0.0
    a = assistance(R, 1000.0, math.inf, 0.5, 0.8)  # no compression at all: the robot takes it all
    assert a.share == 0.0 and np.allclose(a.robot, R)
    assert assistance(R, 1000.0, math.nan, 0.5, 0.8).share == 1.0  # no measure: term left out


def test_the_stricter_limit_wins():
    a = assistance(80.0 * U, 100.0, 0.9, 0.5, 0.8)  # utilization allows 0.625, ellipse 0.5
    assert a.share == pytest.approx(0.5) and "ellipse" in a.reason
    a = assistance(400.0 * U, 100.0, 0.9, 0.5, 0.8)  # utilization allows 0.125
    assert a.share == pytest.approx(0.125) and "utilization" in a.reason


def test_unknown_capacity_takes_the_whole_force_and_bad_input_raises():
    a = assistance(5.0 * U, math.nan)
    assert np.allclose(a.robot, 5.0 * U) and np.allclose(a.human, 0.0)
    assert assistance(5.0 * U, math.inf).share == 1.0
    with pytest.raises(ValueError, match="finite"):
        assistance([math.nan, 0.0, 0.0], 10.0)
    with pytest.raises(ValueError, match="utilization_limit"):
        assistance(U, 10.0, utilization_limit=1.5)
    with pytest.raises(ValueError, match="ellipse_limit"):
        assistance(U, 10.0, ellipse_limit=1.0)
