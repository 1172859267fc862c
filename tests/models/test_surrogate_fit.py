"""Piecewise grid splines of the surrogate (no OpenSim): interpolation, derivatives, pieces, spikes."""

from __future__ import annotations

import numpy as np
import pytest

from wfs_ros.models.surrogate.fit import GridSpline, fit_grid, repair_spikes
from wfs_ros.models.surrogate.sampling import BREAK_EPS, axis_nodes


def _f(x, y, z):
    return np.sin(x) * np.cos(0.7 * y) + 0.3 * z**2 * x


def _grad(x, y, z):
    return np.array([np.cos(x) * np.cos(0.7 * y) + 0.3 * z**2, -0.7 * np.sin(x) * np.sin(0.7 * y), 0.6 * z * x])


def test_smooth_function_value_and_gradient():
    nodes = [np.linspace(-1, 1, 15), np.linspace(0, 2, 13), np.linspace(-0.5, 1, 11)]
    X, Y, Z = np.meshgrid(*nodes, indexing="ij")
    spl = fit_grid(nodes, _f(X, Y, Z)[..., None], [[], [], []])
    rng = np.random.default_rng(0)
    for p in rng.uniform([-1, 0, -0.5], [1, 2, 1], (50, 3)):
        out = spl.evaluate(p)
        assert out.shape == (4, 1)
        assert out[0, 0] == pytest.approx(_f(*p), abs=2e-5)
        np.testing.assert_allclose(out[1:, 0], _grad(*p), atol=5e-4)
    # the grid nodes are interpolated exactly
    assert spl.evaluate([nodes[0][3], nodes[1][4], nodes[2][5]])[0, 0] == pytest.approx(
        _f(nodes[0][3], nodes[1][4], nodes[2][5]), abs=1e-12
    )


def test_piece_split_keeps_a_kink_and_a_jump():
    """|x - 0.3| + step at 0.3 along axis 0: each side has its own slope, right up to the break."""
    b = 0.3
    x = axis_nodes(-1.0, 1.0, 0.1, [b])
    y = np.linspace(0, 1, 6)
    X, Y = np.meshgrid(x, y, indexing="ij")
    F = np.abs(X - b) + 0.05 * (X > b) + Y**2
    spl = fit_grid([x, y], F[..., None], [[b], []])
    for xv, slope in ((b - 1e-3, -1.0), (b + 1e-3, 1.0), (-1.0, -1.0), (1.0, 1.0)):
        out = spl.evaluate([xv, 0.5])
        assert out[1, 0] == pytest.approx(slope, abs=1e-6)
        assert out[2, 0] == pytest.approx(1.0, abs=1e-6)
    assert spl.evaluate([b + 2 * BREAK_EPS, 0.0])[0, 0] == pytest.approx(0.05, abs=1e-5)
    # without the split the kink is smeared into a wrong slope next to it
    smooth = fit_grid([x, y], F[..., None], [[], []])
    assert abs(smooth.evaluate([b + 0.02, 0.5])[1, 0] - 1.0) > 0.05


def test_storage_round_trip_and_damage_detected():
    nodes = [axis_nodes(0.0, 1.0, 0.1, [0.5]), np.linspace(0, 1, 5)]
    X, Y = np.meshgrid(*nodes, indexing="ij")
    spl = fit_grid(nodes, np.stack([X * Y, X + Y], axis=-1), [[0.5], []])
    arrays = spl.to_arrays("p_")
    back = GridSpline.from_arrays(arrays, "p_", 2)
    np.testing.assert_array_equal(back.evaluate([0.3, 0.7]), spl.evaluate([0.3, 0.7]))
    broken = dict(arrays)
    broken["p_coefs"] = arrays["p_coefs"][:-1]
    with pytest.raises(ValueError):
        GridSpline.from_arrays(broken, "p_", 2)


def test_repair_spikes_replaces_isolated_failures_only():
    nodes = [np.linspace(0, 1, 12), np.linspace(0, 1, 10)]
    X, Y = np.meshgrid(*nodes, indexing="ij")
    F = (0.2 + 0.01 * np.sin(3 * X) + 0.005 * Y)[..., None]
    bad = F.copy()
    bad[4, 5, 0] = 90.0  # a metre-long wrap failure
    bad[7, 2, 0] = np.nan
    bad[8, 7, 0] += 0.03  # a 3 cm spike
    fixed, n = repair_spikes(nodes, bad, 5e-3, plausible=(0.3, 3.0))
    assert n == 3
    assert np.abs(fixed - F).max() < 1e-3
    same, n0 = repair_spikes(nodes, F, 5e-3, plausible=(0.3, 3.0))
    assert n0 == 0
    np.testing.assert_array_equal(same, F)
