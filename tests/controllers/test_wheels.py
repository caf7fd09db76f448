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


def test_mixer_equals_the_functions_while_turning() -> None:
    """The mixer is unicycle_to_wheels then saturate_wheels, on turning robots too (ω ≠ 0:
    the half axle shows): r = 0.02, b = 0.05, ω_max = 20."""
    mixer = WheelMixer(wheel_radius_m=0.02, axle_m=0.05, max_wheel_speed_radps=20.0)
    v, omega = np.array([0.1, 0.0, 0.5, -0.2]), np.array([2.0, 4.0, -1.0, 0.0])
    raw = unicycle_to_wheels(v, omega, 0.02, 0.05)
    # (v ∓ ω b/2)/r for the first robot: (0.1 ∓ 0.05)/0.02 = 2.5, 7.5.
    np.testing.assert_allclose(raw[0], [2.5, 7.5], rtol=1e-14)
    np.testing.assert_allclose(mixer(v, omega), saturate_wheels(raw, 20.0), rtol=1e-15)
    assert np.abs(mixer(v, omega)).max() == pytest.approx(20.0)  # robot 2: 26.25 → 20


def test_no_robots_and_integer_wheel_speeds() -> None:
    assert saturate_wheels(np.zeros((0, 2)), 1.0).shape == (0, 2)
    w = saturate_wheels(np.array([[20, 40], [1, -2]]), 10.0)  # integers, saturated in place
    np.testing.assert_array_equal(w, [[5.0, 10.0], [1.0, -2.0]])
    v, omega = wheels_to_unicycle(np.array([[2, 4]]), 0.05, 0.1)
    np.testing.assert_allclose([v[0], omega[0]], [0.15, 1.0], rtol=1e-14)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: unicycle_to_wheels(np.ones(1), np.ones(1), 0.0, 0.1), "wheel_radius_m=0.0 must"),
        (lambda: unicycle_to_wheels(np.ones(1), np.ones(1), 0.1, -1), "axle_m=-1.0 must"),
        (lambda: wheels_to_unicycle(np.ones((1, 2)), np.nan, 0.1), "wheel_radius_m=nan must"),
        (lambda: wheels_to_unicycle(np.ones((1, 2)), 0.1, 0.0), "axle_m=0.0 must"),
        (lambda: saturate_wheels(np.ones((1, 2)), 0.0), "max_wheel_speed_radps=0.0 must"),
        (
            lambda: WheelMixer(wheel_radius_m=0, axle_m=0.1, max_wheel_speed_radps=1),
            "wheel_radius_m=0.0 must",
        ),
        (
            lambda: WheelMixer(wheel_radius_m=0.1, axle_m=0, max_wheel_speed_radps=1),
            "axle_m=0.0 must be finite and > 0",
        ),
        (
            lambda: WheelMixer(wheel_radius_m=0.1, axle_m=0.1, max_wheel_speed_radps=np.inf),
            "max_wheel_speed_radps=inf must",
        ),
    ],
)
def test_bad_parameters_are_refused_by_name(call, message) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=message):
        call()
