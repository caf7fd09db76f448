"""Checks of a scenario against what only its users know: the wheels, the routing problem."""

from __future__ import annotations

import math

from covcomm.scenario.schema import Scenario
from covcomm.scenario.values import _TOL, ScenarioError, _fmt

__all__ = ["check_feasible_start", "check_speed_supported"]


def check_speed_supported(
    scenario: Scenario, *, wheel_radius_m: float, wheel_speed_max_radps: float, axle_m: float
) -> float:
    """Check that α can be tracked in any direction by the look-ahead mapping.

    The wheels reach ``r ω_max / sqrt(1 + (b / 2d)²)`` in every direction (r wheel radius,
    b axle, d look-ahead). The MuJoCo world calls this with the values read from its model.

    Returns
    -------
    float
        That speed, m/s.

    Raises
    ------
    ScenarioError
        motion.speed_mps above it.
    """
    d = scenario.robot.lookahead_m
    v_max = wheel_radius_m * wheel_speed_max_radps / math.sqrt(1.0 + (axle_m / (2.0 * d)) ** 2)
    if scenario.motion.speed_mps > v_max * (1 + _TOL):
        raise ScenarioError(
            f"motion.speed_mps={_fmt(scenario.motion.speed_mps)} exceeds the speed the wheels "
            f"support in every direction, {v_max:.4g} m/s (wheel radius {wheel_radius_m} m, "
            f"max {wheel_speed_max_radps} rad/s, axle {axle_m} m, robot.lookahead_m={d})",
            path="motion.speed_mps",
        )
    return v_max


def check_feasible_start(scenario: Scenario) -> None:
    """Check that the start admits routes with every c_i >= 0 (the paper's assumption, §2).

    Solves the centralised routing QP of problem (10) at ``scenario.initial_positions()``
    (`covcomm.routing.solve_reference`). The run module calls it before it creates the run
    directory.

    Raises
    ------
    ScenarioError
        Naming the robots that cannot route their rates.
    """
    from covcomm.channel import links
    from covcomm.coverage import evaluate
    from covcomm.geometry import voronoi
    from covcomm.routing import ReferenceStatus, solve_reference

    x = scenario.initial_positions()
    cov = evaluate(voronoi(x, scenario.arena()), scenario.density(), scenario.sensing())
    lk = links(x, scenario.access_points(), scenario.channel())
    ref = solve_reference(lk, cov.rates, weight=scenario.routing.weight)
    if ref.status is not ReferenceStatus.OPTIMAL:
        path = (
            "robots.positions"
            if scenario.robots.positions is not None
            else ("robots.ring_radius_m")
        )
        robots = list(ref.unroutable) or list(ref.unreachable)
        raise ScenarioError(
            f"{path}: the start is not routing-feasible (problem 10 has no routes with every "
            f"c_i >= 0); robots {robots} cannot route their rates to an access point",
            path=path,
        )
