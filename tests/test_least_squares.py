"""The robust least-squares routine against scipy's Huber fit, and its weights and cost against their definitions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import least_squares

from sdftrack.estimate.least_squares import huber_cost, huber_weights, robust_levenberg_marquardt

K = 1.5


def test_huber_weights_and_cost_follow_the_definition():
    r = np.array([[-4.0, -1.5, -0.2, 0.0, 0.7, 1.5, 3.0]])
    expected_weight = [K / 4.0, 1.0, 1.0, 1.0, 1.0, 1.0, K / 3.0]
    np.testing.assert_allclose(huber_weights(r, K)[0], expected_weight, rtol=1e-15)
    rho = [K * 4.0 - K**2 / 2, 0.5 * 1.5**2, 0.02, 0.0, 0.245, 0.5 * 1.5**2, K * 3.0 - K**2 / 2]
    assert huber_cost(r, K)[0] == pytest.approx(sum(rho), rel=1e-14)


def _exponential_problem(rng):
    """``y = a exp(-b t)`` with noise and two gross outliers; normalised by sigma."""
    t = np.linspace(0.0, 4.0, 40)
    sigma = 0.05
    y = 2.0 * np.exp(-0.7 * t) + rng.normal(0.0, sigma, t.size)
    y[[5, 22]] += 1.0

    def residual(p):
        a, b = p[..., 0:1], p[..., 1:2]
        model = a * np.exp(-b * t)
        jacobian = np.stack([np.exp(-b * t), -a * t * np.exp(-b * t)], axis=-1)
        return (y - model) / sigma, jacobian

    return t, y, sigma, residual


def test_batched_fit_matches_scipy_huber_from_every_start():
    rng = np.random.default_rng(4)
    _, _, sigma, residual = _exponential_problem(rng)
    starts = np.array([[1.0, 0.3], [3.0, 1.5], [2.0, 0.7]])
    fit = robust_levenberg_marquardt(residual, lambda jac, r: jac / sigma, starts, np.ones(2, bool), 60, K)
    reference = least_squares(lambda p: residual(p[None])[0][0], [2.0, 0.7], loss="huber", f_scale=K, xtol=1e-14)
    for params in fit.params:
        np.testing.assert_allclose(params, reference.x, rtol=1e-6)
    np.testing.assert_allclose(fit.cost, huber_cost(residual(fit.params)[0], K), rtol=1e-12)
    # The outliers are down-weighted: the fit is near the truth, unlike plain least squares.
    assert abs(fit.params[0, 1] - 0.7) < 0.02


def test_fixed_parameters_stay_and_the_cost_never_rises():
    rng = np.random.default_rng(5)
    _, _, sigma, residual = _exponential_problem(rng)
    start = np.array([[1.0, 0.7]])
    free = np.array([True, False])
    costs = []
    for iterations in range(6):
        fit = robust_levenberg_marquardt(residual, lambda jac, r: jac[..., free] / sigma, start, free, iterations, K)
        costs.append(fit.cost[0])
        assert fit.params[0, 1] == 0.7
    assert all(later <= earlier for earlier, later in itertools.pairwise(costs))
    assert costs[-1] < costs[0]
    np.testing.assert_array_equal(start, [[1.0, 0.7]])  # the start is not modified
