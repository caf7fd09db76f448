"""The Robotarium's model as a world: its step, its wheel clipping and its rules, checked in
closed form and against the Robotarium's own formulas."""

import math

import numpy as np
import pytest

from covcomm.arena import Arena
from covcomm.scenario import ScenarioError, apply_overrides, load_scenario
from covcomm.sim.registry import build_world, world_names
from covcomm.sim.robotarium_model import PYPI_2020, V2, RuleCounts, point_to_unicycle
from covcomm.sim.robotarium_world import RobotariumWorld, release_for

SQUARE = Arena.square(2.0)
#: The gritsbot-sized guarded-slow at the Robotarium's step.
ROBOTARIUM_SETS = [
    "robot.preset=gritsbot", "motion.safety_margin_m=0.12", "motion.ap_keepout_m=0.16",
    "robots.ring_radius_m=0.3", "motion.control_period_s=0.033", "motion.trust_region_m=0.0033",
    "physics.timestep_s=0.00165",
]  # fmt: skip


def world(n_steps: int = 1) -> RobotariumWorld:
    return RobotariumWorld(
        SQUARE, np.zeros((0, 2)), release=release_for("gritsbot"),
        control_period_s=0.033 * n_steps, lookahead_m=0.05,
    )  # fmt: skip


def test_published_limits() -> None:
    assert V2.max_wheel_speed_radps == pytest.approx(12.5)
    assert V2.max_angular_speed_radps == pytest.approx(2 * 0.016 / 0.11 * 12.5)
    assert V2.speed_every_direction_mps(0.05) == pytest.approx(0.2 / math.sqrt(1 + 1.1**2))
    assert PYPI_2020.speed_every_direction_mps(0.05) == pytest.approx(0.1379, abs=1e-4)


def test_euler_step_closed_form() -> None:
    poses = np.array([[0.0, 0.0, 0.3]])
    out = V2.step(poses, np.array([[0.1, 1.0]]))
    dt = 0.033
    assert out[0] == pytest.approx([dt * 0.1 * math.cos(0.3), dt * 0.1 * math.sin(0.3), 0.3 + dt])


def test_wheels_are_clipped_one_by_one() -> None:
    # v = 0.2 and ω = 2: the right wheel would need (0.4 + 0.11·2)/0.032 = 19.4 rad/s.
    u = V2.executed(np.array([[0.2, 2.0]]))
    wheels = V2.wheel_speeds(u)
    assert np.abs(wheels).max() == pytest.approx(12.5)
    assert wheels[0, 0] == pytest.approx((0.4 - 0.22) / 0.032)
    # The older release clips v and ω separately instead.
    assert PYPI_2020.executed(np.array([[0.5, 9.0]]))[0] == pytest.approx(
        [0.2, PYPI_2020.max_angular_speed_radps]
    )


def test_near_identity_map_moves_the_point_with_u() -> None:
    u = np.array([[0.03, -0.04]])
    cmd = point_to_unicycle(u, np.array([0.7]), 0.05)
    # ṗ = v h + d ω h⊥
    h, hp = np.array([math.cos(0.7), math.sin(0.7)]), np.array([-math.sin(0.7), math.cos(0.7)])
    assert cmd[0, 0] * h + 0.05 * cmd[0, 1] * hp == pytest.approx(u[0])


def test_collision_rule_shifts_centres_forward() -> None:
    # Two robots facing each other, centres 0.18 m apart: shifted centres 0.13 m ≤ 0.135.
    facing = np.array([[0.0, 0.0, 0.0], [0.18, 0.0, math.pi]])
    rules = RuleCounts()
    rules.validate(V2, facing, np.zeros((2, 2)))
    assert (rules.collision, rules.min_collision_distance_m) == (1, pytest.approx(0.13))
    # Back to back at the same distance: 0.23 m, no error.
    rules = RuleCounts()
    rules.validate(V2, np.array([[0, 0, math.pi], [0.18, 0, 0]]), np.zeros((2, 2)))
    assert (rules.collision, rules.min_collision_distance_m) == (0, pytest.approx(0.23))


def test_boundary_and_actuator_counts() -> None:
    rules = RuleCounts()
    poses = np.array([[1.7, 0.0, 0.0], [0.0, -1.2, 0.0]])
    rules.validate(V2, poses, np.array([[0.3, 0.0], [0.0, 0.0]]))
    assert (rules.boundary, rules.actuator, rules.admitted) == (1, 1, False)
    old = RuleCounts()
    old.validate(PYPI_2020, poses, np.zeros((2, 2)))
    assert old.boundary == 2  # the older release counts every robot outside


def test_world_points_follow_a_straight_command() -> None:
    w = world(n_steps=3)
    w.reset(np.array([[1.0, 1.0], [1.5, 1.0]]), np.array([0.0, 0.0]))
    u = np.array([[0.1, 0.0], [0.0, 0.0]])
    rep = w.advance(u, 0.099)
    assert rep.positions[0] == pytest.approx([1.0 + 0.1 * 0.099, 1.0])
    assert rep.body_positions[0] == pytest.approx([0.95 + 0.0099, 1.0])
    assert w.rules["steps"] == 3 and w.rules["collision_errors"] == 0
    # shifted centres: (0.95 + 0.025, 1.0) then moving, (1.45 + 0.025, 1.0) still
    assert w.rules["min_collision_distance_m"] == pytest.approx(0.5 - 2 * 0.0033)


def test_world_counts_a_collision_and_reports_contact() -> None:
    w = world()
    w.reset(np.array([[1.0, 1.0], [1.13, 1.0]]), np.array([0.0, math.pi]))
    rep = w.advance(np.zeros((2, 2)), 0.033)
    # centres 0.23 apart (chassis gap 0.12), shifted centres 0.18: no error
    assert w.rules["collision_errors"] == 0 and rep.min_robot_gap_m == pytest.approx(0.12)
    w.reset(np.array([[1.0, 1.0], [1.03, 1.0]]), np.array([0.0, math.pi]))
    rep = w.advance(np.zeros((2, 2)), 0.033)
    assert w.rules["collision_errors"] == 1 and rep.min_robot_gap_m == pytest.approx(0.02)


def test_registered_and_refusals() -> None:
    assert "robotarium" in world_names()
    base = load_scenario("guarded-slow")
    s = apply_overrides(base, ROBOTARIUM_SETS)
    assert isinstance(build_world(s, "robotarium"), RobotariumWorld)
    match = r"robot\.preset='epuck-fast' is not a Robotarium robot \(those are gritsbot and"
    with pytest.raises(ScenarioError, match=match):
        build_world(base, "robotarium")
    bad = apply_overrides(s, ["motion.control_period_s=0.04", "physics.timestep_s=0.002"])
    with pytest.raises(ScenarioError, match=r"control_period_s=0\.04 must be a whole number"):
        build_world(bad, "robotarium")
    fast = apply_overrides(s, ["motion.speed_mps=0.15"])
    with pytest.raises(ScenarioError, match=r"motion\.speed_mps=0\.15 exceeds 0\.1379"):
        build_world(fast, "robotarium")


def test_cli_run_in_the_robotarium_world(tmp_path) -> None:  # noqa: ANN001
    import json

    from covcomm.cli import main

    out = tmp_path / "run"
    sets = [a for s in ROBOTARIUM_SETS for a in ("--set", s)]
    argv = ["run", "guarded-slow", "--world", "robotarium", *sets, "--duration", "0.33"]
    assert main([*argv, "--out", str(out), "--quiet", "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    rules = summary["safety"]["robotarium"]
    assert summary["world"] == "robotarium" and rules["steps"] == 10
    assert rules["collision_errors"] == rules["boundary_errors"] == 0
    assert rules["min_collision_distance_m"] >= 0.24 - 2 * 0.025 - 1e-3  # 2ρ less both shifts
    assert np.load(out / "timeseries.npz")["headings"].shape == (10, 14)
