"""The speed-overshoot calibration in the Robotarium's model, against its closed form: the
Euler step moves the look-ahead point along a chord, longer than uΔt when the robot backs while
it turns."""

import math

import numpy as np
import pytest

from covcomm.export.robotarium import map_scenario
from covcomm.scenario import Scenario, load_scenario
from covcomm.sim.calibration import speed_overshoot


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
