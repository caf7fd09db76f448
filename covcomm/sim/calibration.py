"""Calibration of a scenario's robot model: how far the look-ahead point overshoots a command.

The look-ahead mapping (:mod:`controllers.lookahead`) makes the controlled point follow ``ṗ = u``
exactly for a unicycle whose wheels follow their set points at once. The MuJoCo robot is not
one: its tyres slip sideways when the command turns (the centripetal acceleration ``v ω`` reaches
``α² / 2d`` = 4.2 m/s² at α = 0.5 m/s, d = 30 mm, above what the tyres transmit) and its chassis
lurches after it brakes, so the *measured* point speed exceeds the commanded one although the
wheel speeds do not (one robot turning by 166° at 0.5 m/s: point 1.048 u, wheel-implied point
speed 0.996 u). :func:`speed_overshoot` measures the ratio on the scenario's own robot model —
its preset, tyre friction, per-robot physics and actuation pipeline (latency, tracker rate,
noise) — under the commands that excite it most: a start from rest, a step turn of every
angle in [0, π] from steady motion, and a stop.

The same trials run in the Robotarium's published model (``world="robotarium"``,
:class:`~covcomm.sim.robotarium_world.RobotariumWorld`): its wheels follow their set points at
once, but its Euler step of 0.033 s moves the chassis along the tangent and turns it by ωΔt, so
the point moves along a chord that is longer than uΔt when the robot backs while it turns
(|Δp|² = (vΔt)² + (2d sin(ωΔt/2))² − 4vΔt d sin²(ωΔt/2), v < 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World

__all__ = [
    "CALIBRATION_WORLDS",
    "SpeedOvershoot",
    "StoppingDistance",
    "calibration_world",
    "speed_overshoot",
    "stopping_distance",
]

#: Spacing of the calibration robots' grid, m (no two can meet in a trial).
_SPACING_M = 0.8
#: Steady motion before the step, and the response watched after it, s.
_APPROACH_S = 0.3
_RESPONSE_S = 0.4


@dataclass(frozen=True, kw_only=True)
class SpeedOvershoot:
    """The calibration's result.

    Attributes
    ----------
    speed_mps : float
        The commanded point speed s, m/s.
    ratio : float
        Largest measured point speed over s, at any physics step of any trial (≥ 0).
    worst_turn_rad : float
        The step turn of the worst trial (NaN: the stop; −1: the start from rest).
    turns : int
        Step turns tried (evenly spaced in [0, π]).
    """

    speed_mps: float
    ratio: float
    worst_turn_rad: float
    turns: int

    @property
    def kappa(self) -> float:
        """κ = max(ratio − 1, 0): the relative overshoot."""
        return max(self.ratio - 1.0, 0.0)


#: The robot models :func:`speed_overshoot` calibrates.
CALIBRATION_WORLDS = ("mujoco", "robotarium")


def speed_overshoot(
    scenario: Scenario, speed_mps: float, *, turns: int = 25, world: str = "mujoco"
) -> SpeedOvershoot:
    """Measure the point-speed overshoot of ``scenario``'s robot model at ``speed_mps``.

    The scenario's N robots (its physics draws, its actuation) are put on a grid 0.8 m apart
    in an open arena, heading +x; each trial drives them straight at ``speed_mps`` for 0.3 s
    from rest, then commands robot i the same speed turned by its angle (or, for one robot per
    round, a stop) for 0.4 s. Rounds are repeated until ``turns`` angles and the stop are done.

    Parameters
    ----------
    scenario : Scenario
    speed_mps : float
        s > 0, at most what the wheels reach in every direction.
    turns : int
        ≥ 2 step turns, evenly spaced in [0, π].
    world : {"mujoco", "robotarium"}
        The robot model: the scenario's MuJoCo robot (its preset, physics and actuation), or
        the Robotarium's unicycle (its preset's base; the control period a whole number of
        0.033 s steps).

    Raises
    ------
    ValueError
        ``speed_mps`` not positive, ``turns`` < 2 or an unknown ``world``.
    """
    if not (np.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed_mps={speed_mps} must be finite and > 0")
    if int(turns) != turns or turns < 2:
        raise ValueError(f"turns={turns} must be an integer >= 2")
    if world not in CALIBRATION_WORLDS:
        raise ValueError(f"world={world!r} must be one of {list(CALIBRATION_WORLDS)}")
    n = scenario.n_robots
    model = calibration_world(scenario, world)
    return _trials(model, n, speed_mps, scenario.motion.control_period_s, int(turns))


def calibration_world(scenario: Scenario, world: str = "mujoco") -> World:
    """``scenario``'s N robots in an open square arena of the calibration grid's size (0.8 m
    between robots), not yet reset: its MuJoCo robot model (preset, physics, actuation) or
    the Robotarium's (``world="robotarium"``)."""
    n = scenario.n_robots
    side = int(np.ceil(np.sqrt(n)))
    extent = _SPACING_M * (side + 1)
    square = [[0.0, 0.0], [extent, 0.0], [extent, extent], [0.0, extent]]
    if world == "mujoco":
        from covcomm.scenario import preset
        from covcomm.sim.actuation import ActuationModel
        from covcomm.sim.mujoco_world import MujocoWorld
        from covcomm.sim.robot_physics import RobotPhysics

        model = MujocoWorld(
            n,
            arena_vertices=square,
            timestep_s=scenario.physics.timestep_s,
            control_period_s=scenario.motion.control_period_s,
            feedback_gain_per_s=scenario.tracking.feedback_gain,
            lookahead_m=scenario.robot.lookahead_m,
            robot_file=preset(scenario.robot.preset).model_file,
            physics=RobotPhysics.from_scenario(scenario),
            actuation=ActuationModel.from_scenario(scenario),
        )
    else:
        from covcomm.arena import Arena
        from covcomm.sim.robotarium_world import RobotariumWorld, release_for

        model = RobotariumWorld(
            Arena(np.array(square)),
            np.zeros((0, 2)),
            release=release_for(scenario.robot.preset),
            control_period_s=scenario.motion.control_period_s,
            lookahead_m=scenario.robot.lookahead_m,
            body_radius_m=scenario.robot.body_radius_m,
        )
    return model


def _trials(world: World, n: int, speed_mps: float, dt: float, turns: int) -> SpeedOvershoot:
    """The trials of :func:`speed_overshoot` in ``world`` (N robots, reset here)."""
    side = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    grid = _SPACING_M * (1.0 + np.c_[idx % side, idx // side]) - [0.5 * _SPACING_M, 0.0]
    angles = np.linspace(0.0, np.pi, turns)
    # One list of commands: the turns, then the stop (NaN).
    todo = list(angles) + [np.nan]
    best, worst = 0.0, np.nan
    straight = np.tile([speed_mps, 0.0], (n, 1))
    for start in range(0, len(todo), n):
        chunk = np.array(todo[start : start + n])
        phi = np.resize(chunk, n)  # robots beyond the chunk repeat it
        world.reset(grid, np.zeros(n))
        peak_start = np.zeros(n)
        for _ in range(round(_APPROACH_S / dt)):
            peak_start = np.maximum(peak_start, world.advance(straight, dt).max_point_speed)
        turn = speed_mps * np.c_[np.cos(phi), np.sin(phi)]
        turn[np.isnan(phi)] = 0.0
        peak = np.zeros(n)
        for _ in range(round(_RESPONSE_S / dt)):
            peak = np.maximum(peak, world.advance(turn, dt).max_point_speed)
        if peak_start.max() / speed_mps > best:
            best, worst = float(peak_start.max() / speed_mps), -1.0
        i = int(np.argmax(peak))
        if peak[i] / speed_mps > best:
            best, worst = float(peak[i] / speed_mps), float(phi[i])
    return SpeedOvershoot(speed_mps=float(speed_mps), ratio=best, worst_turn_rad=worst, turns=turns)


#: The approach phases of :func:`stopping_distance`'s trials (from rest), s, and how long a
#: stop is watched.
_STOP_APPROACHES_S = (0.03, 0.06, 0.1, 0.2, 0.4)
_STOP_WATCH_S = 0.6


@dataclass(frozen=True, kw_only=True)
class StoppingDistance:
    """The result of :func:`stopping_distance`: an envelope of the measured stops.

    Attributes
    ----------
    speed_mps : float
        The commanded point speed s of the trials, m/s.
    deceleration_mps2 : float
        a of the envelope (given: the braking margin's deceleration).
    lag_s : float
        τ_b ≥ 0: the smallest lag with ``v² / 2a + τ_b v`` ≥ every measured stop.
    acceleration_mps2 : float
        The largest rise of the measured point speed over one control period, over Δt, in
        the trials' approaches from rest.
    worst_distance_m, worst_speed_mps, worst_angle_rad, worst_approach_s : float
        The trial that sets τ_b: how far the point went, from what speed, commanded at what
        angle to the heading, after how long an approach.
    trials : int
    """

    speed_mps: float
    deceleration_mps2: float
    lag_s: float
    acceleration_mps2: float
    worst_distance_m: float
    worst_speed_mps: float
    worst_angle_rad: float
    worst_approach_s: float
    trials: int

    def distance(self, speed_mps: np.ndarray | float) -> np.ndarray | float:
        """The envelope ``v² / 2a + τ_b v``, m."""
        v = np.asarray(speed_mps, dtype=float)
        return v * v / (2.0 * self.deceleration_mps2) + self.lag_s * v


def stopping_distance(
    scenario: Scenario, speed_mps: float, deceleration_mps2: float, *, angles: int = 13
) -> StoppingDistance:
    """Measure how far ``scenario``'s MuJoCo robot's look-ahead point goes once stopped.

    A braking margin ``v² / 2a`` with the world's deceleration a (the wheels' torque limit,
    or the tyres' friction limit) is the stop of a chassis braking in a straight line. The
    look-ahead point stops later: a robot commanded across its heading moves its point by
    spinning, and the spin's stop is not the chassis' (from rest at 0.34 m/s across the
    heading the point goes 17.5 mm where v²/2a is 11.7 mm), and at μ = 0.4 the tyres slip
    as they brake. Each trial starts a robot from rest, commands ``speed_mps`` at an angle
    to its heading (``angles`` angles evenly spaced in [0, π]) for one of the approach
    times (0.03–0.4 s: a robot still accelerating, and one at speed), then stops it and
    watches the point for 0.6 s. v is the largest point speed of the last control period
    before the stop (what the margins are computed from), the distance the farthest the
    point gets from where it was at the stop, at the control instants.

    Parameters
    ----------
    scenario : Scenario
        Its robot model (preset, physics, actuation), as :func:`speed_overshoot`.
    speed_mps : float
        s > 0.
    deceleration_mps2 : float
        a > 0 of the envelope.
    angles : int
        ≥ 2.

    Raises
    ------
    ValueError
        A speed or deceleration not positive, or fewer than 2 angles.
    """
    if not (np.isfinite(speed_mps) and speed_mps > 0):
        raise ValueError(f"speed_mps={speed_mps} must be finite and > 0")
    if not (np.isfinite(deceleration_mps2) and deceleration_mps2 > 0):
        raise ValueError(f"deceleration_mps2={deceleration_mps2} must be finite and > 0")
    if int(angles) != angles or angles < 2:
        raise ValueError(f"angles={angles} must be an integer >= 2")
    world = calibration_world(scenario, "mujoco")
    n, dt = scenario.n_robots, scenario.motion.control_period_s
    side = int(np.ceil(np.sqrt(n)))
    idx = np.arange(n)
    grid = _SPACING_M * (1.0 + np.c_[idx % side, idx // side]) - [0.5 * _SPACING_M, 0.0]
    todo = [(t, b) for t in _STOP_APPROACHES_S for b in np.linspace(0.0, np.pi, int(angles))]
    a = float(deceleration_mps2)
    lag, accel, worst = 0.0, 0.0, (np.nan, np.nan, np.nan, np.nan)
    watch = round(_STOP_WATCH_S / dt)
    for start in range(0, len(todo), n):
        chunk = todo[start : start + n]
        m = len(chunk)
        approach = np.resize([round(t / dt) for t, _ in chunk], n)
        beta = np.resize([b for _, b in chunk], n)
        command = speed_mps * np.c_[np.cos(beta), np.sin(beta)]
        world.reset(grid, np.zeros(n))
        v_prev, v_stop = np.zeros(n), np.zeros(n)
        p_stop = np.zeros((n, 2))
        far = np.zeros(n)
        for k in range(int(approach.max()) + watch):
            going = k < approach
            report = world.advance(np.where(going[:, None], command, 0.0), dt)
            v = np.maximum(report.point_speed, report.max_point_speed)
            rise = np.where(going, (v - v_prev) / dt, 0.0)
            accel = max(accel, float(rise[:m].max()))
            v_prev = v
            last = k == approach - 1
            v_stop[last] = v[last]
            p_stop[last] = report.positions[last]
            after = k >= approach
            gone = np.linalg.norm(report.positions - p_stop, axis=1)
            far = np.where(after, np.maximum(far, gone), far)
        # A robot still at rest when stopped (an actuation latency holds its first commands)
        # has no stop to measure.
        moving = v_stop > 1e-3 * speed_mps
        excess = np.where(moving, (far - v_stop**2 / (2 * a)) / np.maximum(v_stop, 1e-12), 0.0)
        j = int(np.argmax(excess[:m]))
        if excess[j] > lag or np.isnan(worst[0]):
            lag = max(lag, float(excess[j]))
            worst = (float(far[j]), float(v_stop[j]), float(beta[j]), approach[j] * dt)
    return StoppingDistance(
        speed_mps=float(speed_mps),
        deceleration_mps2=a,
        lag_s=lag,
        acceleration_mps2=accel,
        worst_distance_m=worst[0],
        worst_speed_mps=worst[1],
        worst_angle_rad=worst[2],
        worst_approach_s=float(worst[3]),
        trials=len(todo),
    )
