"""Tests for controllers.lookahead: closed forms, inverse round trips, feedback, errors."""

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from controllers.lookahead import (
    LookaheadMapping,
    centre_from_point,
    lookahead_point,
    point_velocity_to_unicycle,
    unicycle_to_point_velocity,
)

finite = st.floats(-10.0, 10.0, allow_nan=False)
angles = st.floats(-10.0, 10.0, allow_nan=False)
distances = st.floats(1e-3, 1.0)


@st.composite
def commands(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, float]:
    n = draw(st.integers(1, 20))
    u = draw(arrays(float, (n, 2), elements=finite))
    th = draw(arrays(float, (n,), elements=angles))
    return u, th, draw(distances)


def test_forward_command_drives_straight() -> None:
    v, w = point_velocity_to_unicycle(np.array([[0.2, 0.0]]), np.array([0.0]), 0.03)
    assert v.tolist() == [0.2]
    assert w.tolist() == [0.0]


def test_sideways_command_turns_in_place() -> None:
    # Heading +x, command +y: v = 0, ω = u_y / d.
    v, w = point_velocity_to_unicycle(np.array([[0.0, 0.06]]), np.array([0.0]), 0.03)
    np.testing.assert_allclose(v, [0.0], atol=1e-15)
    np.testing.assert_allclose(w, [2.0])


def test_rotated_heading_closed_form() -> None:
    # Heading +y: a +x command is to the robot's right, so it turns clockwise.
    v, w = point_velocity_to_unicycle(np.array([[0.1, 0.0]]), np.array([np.pi / 2]), 0.05)
    np.testing.assert_allclose(v, [0.0], atol=1e-15)
    np.testing.assert_allclose(w, [-2.0])


def test_backward_command_reverses() -> None:
    v, w = point_velocity_to_unicycle(np.array([[-0.1, 0.0]]), np.array([0.0]), 0.05)
    np.testing.assert_allclose([v[0], w[0]], [-0.1, 0.0], atol=1e-15)


def test_lookahead_point_closed_form() -> None:
    p = lookahead_point(np.array([[1.0, 1.0], [0.0, 0.0]]), np.array([0.0, np.pi]), 0.03)
    np.testing.assert_allclose(p, [[1.03, 1.0], [-0.03, 0.0]], atol=1e-15)


@given(commands())
def test_unicycle_round_trip(case: tuple[np.ndarray, np.ndarray, float]) -> None:
    u, th, d = case
    v, w = point_velocity_to_unicycle(u, th, d)
    np.testing.assert_allclose(unicycle_to_point_velocity(v, w, th, d), u, atol=1e-9)


@given(commands())
def test_centre_round_trip(case: tuple[np.ndarray, np.ndarray, float]) -> None:
    c, th, d = case
    np.testing.assert_allclose(
        centre_from_point(lookahead_point(c, th, d), th, d), c, rtol=0, atol=1e-12
    )


@settings(max_examples=50)
@given(commands())
def test_point_speed_is_exact_for_a_unicycle(case: tuple[np.ndarray, np.ndarray, float]) -> None:
    # Integrate the unicycle one tiny step: the point moves by u dt to first order.
    u, th, d = case
    u = u / 10.0
    v, w = point_velocity_to_unicycle(u, th, d)
    dt = 1e-7
    c0 = np.zeros_like(u)
    p0 = lookahead_point(c0, th, d)
    c1 = c0 + dt * v[:, None] * np.column_stack([np.cos(th), np.sin(th)])
    p1 = lookahead_point(c1, th + dt * w, d)
    np.testing.assert_allclose((p1 - p0) / dt, u, atol=1e-5 * (1 + 1 / d))


def test_feedback_adds_proportional_term() -> None:
    mapping = LookaheadMapping(distance_m=0.05, gain_per_s=10.0)
    v, w = mapping(
        np.zeros((1, 2)),
        np.zeros(1),
        points=np.array([[1.0, 1.0]]),
        references=np.array([[1.01, 1.0]]),
    )
    np.testing.assert_allclose([v[0], w[0]], [0.1, 0.0], atol=1e-12)


def test_zero_gain_ignores_references() -> None:
    mapping = LookaheadMapping(distance_m=0.05)
    v, _ = mapping(np.array([[0.1, 0.0]]), np.zeros(1), points=np.ones((1, 2)))
    assert v.tolist() == [0.1]


def test_inputs_not_mutated() -> None:
    u = np.array([[0.1, 0.2], [0.3, -0.1]])
    th = np.array([0.3, -2.0])
    u0, th0 = u.copy(), th.copy()
    LookaheadMapping(distance_m=0.03, gain_per_s=1.0)(u, th, points=u, references=u)
    np.testing.assert_array_equal(u, u0)
    np.testing.assert_array_equal(th, th0)


def test_shape_errors_show_the_shape() -> None:
    with pytest.raises(ValueError, match=r"velocities must be \(N, 2\), got shape \(2, 3\)"):
        point_velocity_to_unicycle(np.zeros((2, 3)), np.zeros(2), 0.03)
    with pytest.raises(ValueError, match=r"headings must be \(2,\).*got shape \(3,\)"):
        point_velocity_to_unicycle(np.zeros((2, 2)), np.zeros(3), 0.03)
    with pytest.raises(ValueError, match=r"distance_m=0.0 must be finite and > 0"):
        LookaheadMapping(distance_m=0.0)
    with pytest.raises(ValueError, match=r"gain_per_s=-1 must be finite and >= 0"):
        LookaheadMapping(distance_m=0.03, gain_per_s=-1)
    with pytest.raises(ValueError, match=r"needs points and references"):
        LookaheadMapping(distance_m=0.03, gain_per_s=1.0)(np.zeros((1, 2)), np.zeros(1))


def test_package_imports_neither_mujoco_nor_covcomm() -> None:
    code = (
        "import sys, controllers, controllers.tracking; "
        "bad = [m for m in sys.modules if m.split('.')[0] in ('mujoco', 'covcomm')]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


X2, TH = np.zeros((2, 2)), np.zeros(2)
MAP = LookaheadMapping(distance_m=0.05, gain_per_s=2.0)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: lookahead_point(np.zeros(3), TH, 0.05), r"centres must be \(N, 2\), got shape"),
        (lambda: lookahead_point(X2, np.zeros(3), 0.05), r"headings must be \(2,\) to match"),
        (lambda: lookahead_point(X2, TH, 0.0), "distance_m=0.0 must be finite and > 0"),
        (lambda: centre_from_point(np.zeros((2, 3)), TH, 0.05), r"points must be \(N, 2\)"),
        (lambda: centre_from_point(X2, np.zeros(1), 0.05), r"headings must be \(2,\)"),
        (lambda: centre_from_point(X2, TH, -1.0), "distance_m=-1.0 must be"),
        (lambda: point_velocity_to_unicycle(np.zeros(2), TH, 0.05), r"velocities must be \(N, 2\)"),
        (lambda: point_velocity_to_unicycle(X2, np.zeros(3), 0.05), r"headings must be \(2,\)"),
        (lambda: point_velocity_to_unicycle(X2, TH, np.nan), "distance_m=nan must be"),
        (
            lambda: unicycle_to_point_velocity(X2, TH, TH, 0.05),
            r"v must be \(N,\), got shape \(2, 2",
        ),
        (lambda: unicycle_to_point_velocity(TH, np.zeros(3), TH, 0.05), r"omega must be \(2,\)"),
        (lambda: unicycle_to_point_velocity(TH, TH, np.zeros(1), 0.05), r"headings must be \(2,\)"),
        (lambda: unicycle_to_point_velocity(TH, TH, TH, 0.0), "distance_m=0.0 must be"),
        (lambda: LookaheadMapping(distance_m=0.0), "distance_m=0.0 must be"),
        (
            lambda: LookaheadMapping(distance_m=0.05, gain_per_s=-1.0),
            "gain_per_s=-1.0 must be finite",
        ),
        (lambda: MAP(np.zeros(2), TH), r"velocities must be \(N, 2\)"),
        (lambda: MAP(X2, np.zeros(3)), r"headings must be \(2,\)"),
        (
            lambda: MAP(X2, TH),
            r"2.0 > 0 needs points and references, got points=None, references=None$",
        ),
        (lambda: MAP(X2, TH, points=X2), r"got points=array, references=None$"),
        (lambda: MAP(X2, TH, references=X2), r"got points=None, references=array$"),
        (lambda: MAP(X2, TH, points=np.zeros(2), references=X2), r"points must be \(N, 2\)"),
        (lambda: MAP(X2, TH, points=X2, references=np.zeros(2)), r"references must be \(N, 2\)"),
        (
            lambda: MAP(X2, TH, points=np.zeros((3, 2)), references=X2),
            r"points \(3, 2\) and references \(2, 2\) must match velocities",
        ),
        (
            lambda: MAP(X2, TH, points=X2, references=np.zeros((3, 2))),
            r"and references \(3, 2\) must",
        ),
    ],
)
def test_bad_inputs_are_refused_by_name(call, message) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=message):
        call()


def test_integer_inputs_are_taken_as_floats() -> None:
    p = lookahead_point(np.array([[1, 2]]), np.array([0]), 0.5)
    np.testing.assert_array_equal(p, [[1.5, 2.0]])
    v, w = point_velocity_to_unicycle(np.array([[1, 0]]), np.array([0]), 0.5)
    np.testing.assert_array_equal([v[0], w[0]], [1.0, 0.0])
    u = unicycle_to_point_velocity(np.array([1]), np.array([2]), np.array([0]), 0.5)
    np.testing.assert_allclose(u, [[1.0, 1.0]], rtol=1e-15)
