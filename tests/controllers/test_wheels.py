"""Tests for controllers.wheels: mixing closed forms, inverse, saturation keeps curvature."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.wheels import (
    WheelMixer,
    saturate_wheels,
    unicycle_to_wheels,
    wheels_to_unicycle,
)

R, B = 0.0205, 0.053


def test_straight_and_turn_in_place() -> None:
    w = unicycle_to_wheels(np.array([0.41, 0.0]), np.array([0.0, 2.0]), R, B)
    np.testing.assert_allclose(w[0], [20.0, 20.0])
    np.testing.assert_allclose(w[1], [-B / R, B / R])


def test_positive_yaw_rate_speeds_up_the_right_wheel() -> None:
    w = unicycle_to_wheels(np.array([0.1]), np.array([1.0]), R, B)
    assert w[0, 1] > w[0, 0]


@given(
    arrays(float, (7,), elements=st.floats(-1, 1)),
    arrays(float, (7,), elements=st.floats(-30, 30)),
)
def test_mixing_round_trip(v: np.ndarray, omega: np.ndarray) -> None:
    v2, w2 = wheels_to_unicycle(unicycle_to_wheels(v, omega, R, B), R, B)
    np.testing.assert_allclose(v2, v, atol=1e-12)
    np.testing.assert_allclose(w2, omega, atol=1e-10)


@given(arrays(float, (9, 2), elements=st.floats(-200, 200)), st.floats(1.0, 100.0))
def test_saturation_keeps_ratio_and_limit(w: np.ndarray, w_max: float) -> None:
    out = saturate_wheels(w, w_max)
    assert np.all(np.abs(out) <= w_max * (1 + 1e-12))
    # Same direction per robot: out = s w with 0 < s <= 1, so ω_L/ω_R is kept.
    cross = out[:, 0] * w[:, 1] - out[:, 1] * w[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9 * (1 + np.abs(w).max() ** 2))
    assert np.all(np.einsum("ij,ij->i", out, w) >= 0)
    inside = np.abs(w).max(axis=1) <= w_max
    np.testing.assert_array_equal(out[inside], w[inside])
    outside = ~inside
    np.testing.assert_allclose(np.abs(out[outside]).max(axis=1), w_max)


def test_saturation_example_ratio() -> None:
    out = saturate_wheels(np.array([[30.0, 60.0]]), 40.0)
    np.testing.assert_allclose(out, [[20.0, 40.0]])
    assert out[0, 0] / out[0, 1] == 0.5


def test_mixer_saturates_and_does_not_mutate() -> None:
    mixer = WheelMixer(wheel_radius_m=R, axle_m=B, max_wheel_speed_radps=40.0)
    v, w = np.array([2.0, 0.1]), np.array([0.0, 0.0])
    v0 = v.copy()
    out = mixer(v, w)
    np.testing.assert_allclose(out, [[40.0, 40.0], [0.1 / R, 0.1 / R]])
    np.testing.assert_array_equal(v, v0)
    assert mixer.max_forward_speed_mps == pytest.approx(R * 40.0)


def test_errors_name_the_value() -> None:
    with pytest.raises(ValueError, match=r"wheel_speeds must be \(N, 2\) \[left, right\], got"):
        saturate_wheels(np.zeros(3), 1.0)
    with pytest.raises(ValueError, match=r"max_wheel_speed_radps=-1.0 must be finite and > 0"):
        WheelMixer(wheel_radius_m=R, axle_m=B, max_wheel_speed_radps=-1.0)
    with pytest.raises(ValueError, match=r"v and omega must both be \(N,\), got shapes"):
        unicycle_to_wheels(np.zeros(2), np.zeros(3), R, B)
