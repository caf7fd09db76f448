"""The speed-overshoot calibration in the Robotarium's model, against its closed form: the
Euler step moves the look-ahead point along a chord, longer than uΔt when the robot backs while
it turns."""

import math

import numpy as np
import pytest

from covcomm.export.robotarium import map_scenario
from covcomm.scenario import Scenario, load_scenario
from covcomm.sim.calibration import speed_overshoot, stopping_distance


def chord_ratio(phi: np.ndarray, speed_mps: float, d: float, dt: float) -> np.ndarray:
    """|Δp| / (s Δt) of one Euler step of a unicycle whose point command is the speed s at the
    angle φ to its heading: v = s cos φ, ω = s sin φ / d, and
    |Δp|² = (vΔt)² + (2d sin(ωΔt/2))² − 4 vΔt d sin²(ωΔt/2)."""
    v, w = speed_mps * np.cos(phi), speed_mps * np.sin(phi) / d
    half = np.sin(w * dt / 2)
    sq = (v * dt) ** 2 + (2 * d * half) ** 2 - 4 * v * dt * d * half**2
    return np.sqrt(sq) / (speed_mps * dt)


@pytest.fixture(scope="module")
def mapped() -> Scenario:
    return map_scenario(load_scenario("robust-slow"))[0]


def test_robotarium_overshoot_is_the_euler_chord(mapped: Scenario) -> None:
    s, d, dt = mapped.motion.speed_mps, mapped.robot.lookahead_m, 0.033
    phi = np.linspace(0.0, math.pi, 20001)
    exact = chord_ratio(phi, s, d, dt)
    assert exact.max() > 1.012 and phi[exact.argmax()] > math.pi / 2  # backing while turning
    assert exact[phi <= math.pi / 2].max() <= 1.0 + 1e-12  # forward: the chord is shorter
    got = speed_overshoot(mapped, s, world="robotarium", turns=181)
    # Every step after the turn is one such chord at the angle left to turn, so the trials'
    # largest is the closed form's largest over the angles they pass through.
    assert got.ratio <= exact.max() + 1e-12
    assert got.ratio >= exact.max() - 1e-5
    assert math.pi / 2 < got.worst_turn_rad <= math.pi


def test_the_overshoot_shrinks_with_the_speed(mapped: Scenario) -> None:
    s = mapped.motion.speed_mps
    ratios = [speed_overshoot(mapped, f * s, world="robotarium").ratio for f in (1.0, 0.7, 0.4)]
    assert ratios[0] > ratios[1] > ratios[2] > 1.0


def test_unknown_world_is_refused(mapped: Scenario) -> None:
    with pytest.raises(ValueError, match=r"^world='kinematic' must be one of \['mujoco', "):
        speed_overshoot(mapped, 0.1, world="kinematic")


# ------------------------------------------------------------------ stopping distance (MuJoCo)


@pytest.fixture(scope="module")
def fast() -> Scenario:
    return load_scenario("robust-fast")


def test_stopping_envelope_bounds_a_stop_it_was_not_fitted_on(fast: Scenario) -> None:
    """The envelope v²/2a + τ_b v, fitted on the trials' grid of angles and approach times,
    bounds a stop off that grid (37° to the heading after 0.15 s), to 0.5 mm; the straight
    chassis' v²/2a alone does not bound the trials (τ_b > 0)."""
    from covcomm.sim.calibration import calibration_world

    a = 4.957678355501813  # the torque-limited deceleration of the model (MujocoWorld)
    s = 0.8 * fast.motion.speed_mps
    env = stopping_distance(fast, s, a)
    assert env.lag_s > 0.005
    # The worst trial lies on the envelope.
    assert env.distance(env.worst_speed_mps) == pytest.approx(env.worst_distance_m, rel=1e-9)
    world, n, dt = calibration_world(fast), fast.n_robots, fast.motion.control_period_s
    side = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    world.reset(0.8 * (1.0 + np.c_[idx % side, idx // side]) - [0.4, 0.0], np.zeros(n))
    beta = math.radians(37.0)
    u = np.tile([s * math.cos(beta), s * math.sin(beta)], (n, 1))
    for _ in range(15):
        report = world.advance(u, dt)
    v = float(np.maximum(report.point_speed, report.max_point_speed)[0])
    p0 = report.positions[0].copy()
    far = 0.0
    for _ in range(60):
        far = max(far, float(np.linalg.norm(world.advance(0 * u, dt).positions[0] - p0)))
    assert far > v * v / (2 * a)  # the straight braking model is short here
    assert far <= env.distance(v) + 5e-4


def test_a_slower_deceleration_needs_less_lag_and_friction_more(fast: Scenario) -> None:
    """τ_b falls as the envelope's a falls (v²/2a covers more), to 0 once a is small enough;
    on a μ = 0.4 floor the same a needs a longer lag than on μ = 1 (the tyres slip)."""
    from covcomm.scenario import apply_overrides

    s = fast.motion.speed_mps
    lags = [stopping_distance(fast, s, a).lag_s for a in (4.96, 4.0, 0.5)]
    assert lags[0] > lags[1] > lags[2] == 0.0
    slippery = apply_overrides(fast, ["physics.friction=0.4"])
    assert stopping_distance(slippery, s, 4.96).lag_s > lags[0]


def test_stopping_distance_refuses_bad_input(fast: Scenario) -> None:
    with pytest.raises(ValueError, match=r"^speed_mps=0\.0 must be finite and > 0$"):
        stopping_distance(fast, 0.0, 4.0)
    with pytest.raises(ValueError, match=r"^deceleration_mps2=-1\.0 must be finite and > 0$"):
        stopping_distance(fast, 0.4, -1.0)
    with pytest.raises(ValueError, match=r"^angles=1 must be an integer >= 2$"):
        stopping_distance(fast, 0.4, 4.0, angles=1)


def test_a_robot_still_at_rest_when_stopped_is_no_stop(fast: Scenario) -> None:
    """With 30 ms of actuation latency the shortest approaches stop robots that have not
    started (their commands still in flight): they are left out, so the lag stays finite
    (without the guard τ_b was 5e9 s and froze the robust team); the commands in flight of
    the others lengthen their stops."""
    from covcomm.scenario import apply_overrides

    late = apply_overrides(fast, ["actuation.latency_s=0.03"])
    lag = stopping_distance(late, 0.4, 4.96).lag_s
    assert stopping_distance(fast, 0.4, 4.96).lag_s < lag < 0.2
