"""Tests for controllers.tracking: the isotropic speed bound and the composed tracker."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controllers.lookahead import LookaheadMapping, unicycle_to_point_velocity
from controllers.tracking import PointTracker, max_isotropic_speed
from controllers.wheels import WheelMixer, wheels_to_unicycle

R, B, D, W_MAX = 0.0205, 0.053, 0.03, 40.0


def make_tracker(gain: float = 0.0) -> PointTracker:
    return PointTracker(
        mapping=LookaheadMapping(distance_m=D, gain_per_s=gain),
        mixer=WheelMixer(wheel_radius_m=R, axle_m=B, max_wheel_speed_radps=W_MAX),
    )


def test_bound_closed_form() -> None:
    expected = R * W_MAX / np.sqrt(1 + (B / (2 * D)) ** 2)
    assert max_isotropic_speed(R, W_MAX, B, D) == pytest.approx(expected, rel=1e-15)
    # The e-puck-sized robot supports α = 0.5 m/s with 40 rad/s wheels.
    assert 0.5 < max_isotropic_speed(R, W_MAX, B, D) < 0.65


def test_bound_is_tight() -> None:
    # Just below the bound no direction saturates; just above, the worst direction does.
    s = max_isotropic_speed(R, W_MAX, B, D)
    phi = np.linspace(0, 2 * np.pi, 3601)
    tracker = make_tracker()
    for speed, saturates in ((s * (1 - 1e-6), False), (s * (1 + 1e-3), True)):
        u = speed * np.column_stack([np.cos(phi), np.sin(phi)])
        wheels = tracker(u, np.zeros(phi.size))
        assert bool(np.abs(wheels).max() >= W_MAX * (1 - 1e-12)) is saturates
        achieved = unicycle_to_point_velocity(
            *wheels_to_unicycle(wheels, R, B), np.zeros(phi.size), D
        )
        assert bool(np.linalg.norm(achieved - u, axis=1).max() > 1e-9) is saturates


@given(
    st.floats(0.0, 3.0),
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
)
def test_saturated_command_keeps_direction(speed: float, phi: float, theta: float) -> None:
    u = speed * np.array([[np.cos(phi), np.sin(phi)]])
    th = np.array([theta])
    wheels = make_tracker()(u, th)
    achieved = unicycle_to_point_velocity(*wheels_to_unicycle(wheels, R, B), th, D)
    # Same direction, never faster than commanded.
    cross = achieved[0, 0] * u[0, 1] - achieved[0, 1] * u[0, 0]
    assert abs(cross) <= 1e-9
    assert achieved[0] @ u[0] >= -1e-12
    assert np.linalg.norm(achieved) <= np.linalg.norm(u) + 1e-12


def test_tracker_property_and_feedback() -> None:
    tracker = make_tracker(gain=50.0)
    assert tracker.max_isotropic_speed_mps == max_isotropic_speed(R, W_MAX, B, D)
    wheels = tracker(
        np.zeros((1, 2)), np.zeros(1), points=np.zeros((1, 2)), references=np.array([[0.002, 0]])
    )
    np.testing.assert_allclose(wheels, [[0.1 / R, 0.1 / R]])


def test_bound_errors() -> None:
    with pytest.raises(ValueError, match=r"lookahead_m=0.0 must be finite and > 0"):
        max_isotropic_speed(R, W_MAX, B, 0.0)
