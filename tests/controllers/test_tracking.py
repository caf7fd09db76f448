"""Tests for controllers.tracking: the isotropic speed bound and the composed tracker."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from controllers.lookahead import LookaheadMapping, unicycle_to_point_velocity
from controllers.tracking import HeldPointTracker, PointTracker, max_isotropic_speed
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


# ---------------------------------------------------------------- the preallocated fast path


@given(
    st.integers(1, 20),
    st.sampled_from([0.0, 50.0]),
    st.floats(0.0, 2.0),
    st.integers(0, 2**32 - 1),
)
def test_held_command_gives_the_same_bits_as_the_tracker(
    n: int, gain: float, speed: float, seed: int
) -> None:
    # speed up to 2 m/s: well past the isotropic bound (~0.6 m/s), so some robots saturate.
    rng = np.random.default_rng(seed)
    tracker = make_tracker(gain)
    held = HeldPointTracker(tracker, n)
    for _ in range(3):  # one command held over several headings, then the next command
        u = speed * rng.uniform(-1.0, 1.0, (n, 2))
        u_before = u.copy()
        held.hold(u)
        for _ in range(3):
            th = rng.uniform(-4.0, 4.0, n)
            p, ref = rng.uniform(0.0, 2.0, (2, n, 2))
            kw = {"points": p, "references": ref} if gain else {}
            expected = tracker(u, th, **kw)
            # out as a strided view, as the MuJoCo world passes a view onto data.ctrl
            ctrl = np.full(2 * n + 3, np.nan)
            out = ctrl[1 : 1 + 2 * n].reshape(n, 2)
            held.wheels(th, out, **kw)
            np.testing.assert_array_equal(out, expected)
            assert np.isnan(ctrl[0]) and np.isnan(ctrl[-2:]).all()  # nothing else written
        np.testing.assert_array_equal(u, u_before)  # hold copies, never writes, its input


def test_held_command_saturates_exactly_at_the_limit() -> None:
    tracker = make_tracker()
    held = HeldPointTracker(tracker, 2)
    u = np.array([[3.0, 0.0], [0.0, 0.001]])  # far beyond ω_max straight ahead; slow
    held.hold(u)
    out = np.empty((2, 2))
    held.wheels(np.zeros(2), out)
    np.testing.assert_array_equal(out, tracker(u, np.zeros(2)))
    assert np.abs(out[0]).max() == W_MAX


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ((0.0, 40.0, 0.05, 0.03), "wheel_radius_m=0.0 must be finite and > 0"),
        ((0.02, -1.0, 0.05, 0.03), "max_wheel_speed_radps=-1.0 must be"),
        ((0.02, 40.0, np.inf, 0.03), "axle_m=inf must be"),
        ((0.02, 40.0, 0.05, 0.0), "lookahead_m=0.0 must be"),
    ],
)
def test_isotropic_speed_refuses_each_parameter_by_name(args, message) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=message):
        max_isotropic_speed(*args)


@pytest.mark.parametrize("gain", [0.5, 50.0])
def test_held_tracker_saturates_what_the_feedback_adds(gain: float) -> None:
    """A slow command (no wheel could saturate from it alone) plus reference feedback that
    asks for far more: the held tracker still saturates, equal to the tracker's own call."""
    tracker = PointTracker(
        mapping=LookaheadMapping(distance_m=0.03, gain_per_s=gain),
        mixer=WheelMixer(wheel_radius_m=0.02, axle_m=0.05, max_wheel_speed_radps=10.0),
    )
    u = np.array([[0.01, 0.0], [0.0, -0.01]])
    th = np.array([0.3, -1.0])
    points = np.zeros((2, 2))
    refs = np.array([[2.0, 1.0], [-3.0, 0.5]]) / gain
    held = HeldPointTracker(tracker, 2)
    held.hold(u)
    out = np.empty((2, 2))
    held.wheels(th, out, points=points, references=refs)
    expected = tracker(u, th, points=points, references=refs)
    np.testing.assert_array_equal(out, expected)
    assert np.abs(out).max() == pytest.approx(10.0)
