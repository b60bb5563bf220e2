"""The Doppler model: an independent formula, sign conventions, invariances and both Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

from sdftrack.doppler import (
    SPEED_OF_LIGHT_MPS,
    doppler_gradients,
    doppler_shift_hz,
    planar_doppler_and_jacobian,
    planar_doppler_hz,
    planar_doppler_jacobian,
    wavelength_m,
)

CARRIER_HZ = 900.0e6


def random_geometry(rng: np.random.Generator, n: int | None = None):
    """Emitter near the ground, UAV a few hundred metres up, both moving (shape (n, 3) or (3,))."""
    shape = (3,) if n is None else (n, 3)
    emitter_p = rng.uniform(-3000, 3000, shape)
    emitter_p[..., 2] = rng.uniform(0, 5, shape[:-1])
    uav_p = rng.uniform(-3000, 3000, shape)
    uav_p[..., 2] = rng.uniform(100, 500, shape[:-1])
    emitter_v = rng.normal(0, 10, shape)
    emitter_v[..., 2] = 0.0
    uav_v = rng.normal(0, 25, shape)
    return emitter_p, emitter_v, uav_p, uav_v


def range_rate_by_central_differences(emitter_p, emitter_v, uav_p, uav_v, step_s=1e-3):
    """d|p_e(t) - p_uav(t)|/dt at t = 0 for straight-line motion, from the ranges only."""

    def range_at(t):
        return np.linalg.norm((emitter_p + emitter_v * t) - (uav_p + uav_v * t), axis=-1)

    return (range_at(step_s) - range_at(-step_s)) / (2 * step_s)


# --- independent formula ------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("offset_hz", [0.0, 37.5])
def test_matches_minus_range_rate_over_wavelength(seed, offset_hz):
    rng = np.random.default_rng(seed)
    emitter_p, emitter_v, uav_p, uav_v = random_geometry(rng, 50)
    expected = -(CARRIER_HZ / SPEED_OF_LIGHT_MPS) * range_rate_by_central_differences(
        emitter_p, emitter_v, uav_p, uav_v
    )
    got = doppler_shift_hz(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ, offset_hz)
    np.testing.assert_allclose(got, expected + offset_hz, rtol=1e-7, atol=1e-7)


def test_wavelength():
    assert wavelength_m(CARRIER_HZ) == pytest.approx(SPEED_OF_LIGHT_MPS / CARRIER_HZ)
    assert wavelength_m(SPEED_OF_LIGHT_MPS) == pytest.approx(1.0)


def test_maximum_shift_is_speed_over_wavelength():
    """Head-on at long range the shift is the full v/lambda."""
    got = doppler_shift_hz([1e7, 0, 0], [0, 0, 0], [0, 0, 0], [25, 0, 0], CARRIER_HZ)
    assert got == pytest.approx(25 / wavelength_m(CARRIER_HZ), rel=1e-9)
    # Broadside: no shift.
    got = doppler_shift_hz([0, 1000, 0], [0, 0, 0], [0, 0, 0], [25, 0, 0], CARRIER_HZ)
    assert got == pytest.approx(0.0, abs=1e-12)


def test_broadcasts_like_a_loop():
    rng = np.random.default_rng(11)
    emitter_p, emitter_v, uav_p, uav_v = random_geometry(rng, 12)
    batch = doppler_shift_hz(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ, np.arange(12.0))
    single = [doppler_shift_hz(emitter_p[i], emitter_v[i], uav_p[i], uav_v[i], CARRIER_HZ, float(i)) for i in range(12)]
    np.testing.assert_allclose(batch, single, rtol=1e-12)
    # One emitter against several UAVs broadcasts too.
    against_one = doppler_shift_hz(emitter_p[0], emitter_v[0], uav_p, uav_v, CARRIER_HZ)
    assert against_one.shape == (12,)
    assert against_one[0] == pytest.approx(single[0])


# --- sign conventions ---------------------------------------------------------------------


EMITTER_ON_GROUND = np.array([2000.0, 0.0, 1.5])
UAV_ABOVE = np.array([0.0, 0.0, 300.0])


def test_uav_flying_towards_a_stationary_emitter_sees_a_positive_shift():
    f = doppler_shift_hz(EMITTER_ON_GROUND, np.zeros(3), UAV_ABOVE, [25.0, 0, 0], CARRIER_HZ)
    assert f > 0
    cos_angle = 2000.0 / np.linalg.norm(EMITTER_ON_GROUND - UAV_ABOVE)
    assert f == pytest.approx(25.0 * cos_angle / wavelength_m(CARRIER_HZ), rel=1e-12)


def test_uav_flying_away_sees_a_negative_shift():
    f = doppler_shift_hz(EMITTER_ON_GROUND, np.zeros(3), UAV_ABOVE, [-25.0, 0, 0], CARRIER_HZ)
    assert f < 0


def test_emitter_driving_towards_the_uav_gives_a_positive_shift():
    f = doppler_shift_hz(EMITTER_ON_GROUND, [-10.0, 0, 0], UAV_ABOVE, np.zeros(3), CARRIER_HZ)
    assert f > 0


def test_emitter_driving_away_gives_a_negative_shift():
    f = doppler_shift_hz(EMITTER_ON_GROUND, [10.0, 0, 0], UAV_ABOVE, np.zeros(3), CARRIER_HZ)
    assert f < 0


def test_offset_is_added_as_is():
    base = doppler_shift_hz(EMITTER_ON_GROUND, np.zeros(3), UAV_ABOVE, [25.0, 3, 0], CARRIER_HZ)
    shifted = doppler_shift_hz(EMITTER_ON_GROUND, np.zeros(3), UAV_ABOVE, [25.0, 3, 0], CARRIER_HZ, -12.25)
    assert shifted - base == pytest.approx(-12.25, abs=1e-9)


# --- invariances --------------------------------------------------------------------------


def rotation_about_up(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("seed", range(4))
def test_invariances(seed):
    rng = np.random.default_rng(100 + seed)
    emitter_p, emitter_v, uav_p, uav_v = random_geometry(rng, 20)
    reference = doppler_shift_hz(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ)

    # Translating the whole scene.
    shift = rng.uniform(-1e4, 1e4, 3)
    translated = doppler_shift_hz(emitter_p + shift, emitter_v, uav_p + shift, uav_v, CARRIER_HZ)
    np.testing.assert_allclose(translated, reference, rtol=1e-9, atol=1e-9)

    # Rotating positions and velocities about the vertical axis.
    rotation = rotation_about_up(rng.uniform(0, 2 * np.pi))
    rotated = doppler_shift_hz(
        emitter_p @ rotation.T, emitter_v @ rotation.T, uav_p @ rotation.T, uav_v @ rotation.T, CARRIER_HZ
    )
    np.testing.assert_allclose(rotated, reference, rtol=1e-9, atol=1e-9)

    # Adding a common velocity to both (only the relative velocity matters).
    drift = rng.normal(0, 20, 3)
    drifted = doppler_shift_hz(emitter_p, emitter_v + drift, uav_p, uav_v + drift, CARRIER_HZ)
    np.testing.assert_allclose(drifted, reference, rtol=1e-9, atol=1e-9)

    # Swapping the roles of emitter and receiver.
    swapped = doppler_shift_hz(uav_p, uav_v, emitter_p, emitter_v, CARRIER_HZ)
    np.testing.assert_allclose(swapped, reference, rtol=1e-9, atol=1e-9)

    # Proportional to the carrier.
    doubled = doppler_shift_hz(emitter_p, emitter_v, uav_p, uav_v, 2 * CARRIER_HZ)
    np.testing.assert_allclose(doubled, 2 * reference, rtol=1e-12)

    # Scaling all velocities scales the shift; scaling all distances leaves it unchanged.
    np.testing.assert_allclose(
        doppler_shift_hz(emitter_p, 3 * emitter_v, uav_p, 3 * uav_v, CARRIER_HZ), 3 * reference, rtol=1e-9
    )
    np.testing.assert_allclose(
        doppler_shift_hz(7 * emitter_p, emitter_v, 7 * uav_p, uav_v, CARRIER_HZ), reference, rtol=1e-9, atol=1e-9
    )


# --- Jacobians ----------------------------------------------------------------------------


def numerical_gradient(function, x: np.ndarray, step: float) -> np.ndarray:
    gradient = np.empty_like(x)
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx.flat[k] = step
        gradient.flat[k] = (function(x + dx) - function(x - dx)) / (2 * step)
    return gradient


@pytest.mark.parametrize("seed", range(8))
def test_doppler_gradients_match_central_differences(seed):
    rng = np.random.default_rng(seed)
    emitter_p, emitter_v, uav_p, uav_v = random_geometry(rng)
    d_position, d_velocity = doppler_gradients(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ)
    assert d_position.shape == d_velocity.shape == (3,)
    expected_position = numerical_gradient(
        lambda p: doppler_shift_hz(p, emitter_v, uav_p, uav_v, CARRIER_HZ), emitter_p, 1e-2
    )
    expected_velocity = numerical_gradient(
        lambda v: doppler_shift_hz(emitter_p, v, uav_p, uav_v, CARRIER_HZ), emitter_v, 1e-3
    )
    np.testing.assert_allclose(d_position, expected_position, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d_velocity, expected_velocity, rtol=1e-6, atol=1e-9)


def test_doppler_gradients_broadcast():
    rng = np.random.default_rng(3)
    emitter_p, emitter_v, uav_p, uav_v = random_geometry(rng, 6)
    d_position, d_velocity = doppler_gradients(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ)
    assert d_position.shape == d_velocity.shape == (6, 3)
    for i in range(6):
        single = doppler_gradients(emitter_p[i], emitter_v[i], uav_p[i], uav_v[i], CARRIER_HZ)
        np.testing.assert_allclose(d_position[i], single[0], rtol=1e-12)
        np.testing.assert_allclose(d_velocity[i], single[1], rtol=1e-12)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("with_offset", [False, True])
def test_planar_jacobian_matches_central_differences(seed, with_offset):
    rng = np.random.default_rng(1000 + seed)
    _, _, uav_p, uav_v = random_geometry(rng)
    state = np.concatenate([rng.uniform(-3000, 3000, 2), rng.normal(0, 10, 2)])
    if with_offset:
        state = np.append(state, rng.normal(0, 30))
    altitude = rng.uniform(0, 5)
    jacobian = planar_doppler_jacobian(state, uav_p, uav_v, CARRIER_HZ, altitude)
    assert jacobian.shape == ((5,) if with_offset else (4,))
    steps = np.array([1e-2, 1e-2, 1e-3, 1e-3, 1e-3])[: len(state)]
    expected = np.empty(len(state))
    for k in range(len(state)):
        dx = np.zeros(len(state))
        dx[k] = steps[k]
        plus = planar_doppler_hz(state + dx, uav_p, uav_v, CARRIER_HZ, altitude)
        minus = planar_doppler_hz(state - dx, uav_p, uav_v, CARRIER_HZ, altitude)
        expected[k] = (plus - minus) / (2 * steps[k])
    np.testing.assert_allclose(jacobian, expected, rtol=1e-6, atol=1e-9)
    if with_offset:
        assert jacobian[4] == 1.0


def test_planar_model_is_the_3d_model_on_the_plane():
    rng = np.random.default_rng(5)
    _, _, uav_p, uav_v = random_geometry(rng, 10)
    state = np.column_stack([rng.uniform(-2000, 2000, (10, 2)), rng.normal(0, 8, (10, 2)), rng.normal(0, 5, 10)])
    altitude = 1.5
    emitter_p = np.column_stack([state[:, :2], np.full(10, altitude)])
    emitter_v = np.column_stack([state[:, 2:4], np.zeros(10)])
    np.testing.assert_allclose(
        planar_doppler_hz(state, uav_p, uav_v, CARRIER_HZ, altitude),
        doppler_shift_hz(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ, state[:, 4]),
        rtol=1e-12,
    )
    np.testing.assert_allclose(
        planar_doppler_hz(state[:, :4], uav_p, uav_v, CARRIER_HZ, altitude),
        doppler_shift_hz(emitter_p, emitter_v, uav_p, uav_v, CARRIER_HZ),
        rtol=1e-12,
    )
    jacobian = planar_doppler_jacobian(state, uav_p, uav_v, CARRIER_HZ, altitude)
    assert jacobian.shape == (10, 5)
    np.testing.assert_array_equal(jacobian[:, 4], 1.0)
    np.testing.assert_allclose(
        planar_doppler_jacobian(state[:, :4], uav_p, uav_v, CARRIER_HZ, altitude), jacobian[:, :4], rtol=1e-12
    )


@pytest.mark.parametrize("with_offset", [False, True])
@pytest.mark.parametrize("shape", [(), (7,), (3, 20)])
def test_one_pass_value_and_jacobian_equal_the_separate_functions(with_offset, shape):
    rng = np.random.default_rng(len(shape) + 10 * with_offset)
    state = np.concatenate(
        [rng.uniform(-3000, 3000, shape + (2,)), rng.normal(0, 10, shape + (2,))]
        + ([rng.normal(0, 30, shape + (1,))] if with_offset else []),
        axis=-1,
    )
    uav_p = rng.uniform(-2000, 2000, shape + (3,))
    uav_v = rng.normal(0, 30, shape + (3,))
    doppler_hz, jacobian = planar_doppler_and_jacobian(state, uav_p, uav_v, CARRIER_HZ, 1.5)
    assert doppler_hz.shape == shape and jacobian.shape == state.shape
    np.testing.assert_allclose(doppler_hz, planar_doppler_hz(state, uav_p, uav_v, CARRIER_HZ, 1.5), rtol=1e-12)
    np.testing.assert_allclose(
        jacobian, planar_doppler_jacobian(state, uav_p, uav_v, CARRIER_HZ, 1.5), rtol=1e-10, atol=1e-15
    )
