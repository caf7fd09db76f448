"""The Robotarium's model as a world: unicycles stepped by Euler at 0.033 s, wheels clipped.

Each robot is the Robotarium's unicycle (:mod:`covcomm.sim.robotarium_model`, release V2 with
the ``robot.preset``'s base length: ``gritsbot`` 0.105 m, ``gternal`` 0.11 m). The controlled
point is ``p = c + d (cos θ, sin θ)``; a commanded point velocity ``u`` held for one control
period is turned, at every Robotarium step of it, into ``(v, ω)`` by the near-identity map at
the current heading, the wheels are clipped to 12.5 rad/s and the pose is stepped by Euler, as
the Robotarium's simulator does. The control period must be a whole number of Robotarium
steps (a scenario whose ``motion.control_period_s`` is not is refused in one line).

The monitors report the chassis discs (radius ``robot.body_radius_m``) as the other worlds do,
and beside them the Robotarium's own rules (:attr:`RobotariumWorld.rules`): collision errors
(two centres shifted 0.025 m forward within 0.135 m, per pair and step), boundary errors (a
centre outside the arena, per step) and actuator-limit warnings (a commanded wheel speed over
12.5 rad/s, per step), counted before each step's motion as the Robotarium counts them.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from covcomm.arena import Arena
from covcomm.sim.robotarium_model import V2, Release, RuleCounts, point_to_unicycle
from covcomm.sim.world import (
    ContactEvent,
    ContactKind,
    MonitorAccumulator,
    MonitorSummary,
    WorldSnapshot,
    WorldStepReport,
)

if TYPE_CHECKING:
    from covcomm.scenario import Scenario

__all__ = ["ROBOTARIUM_BASES_M", "RobotariumWorld", "release_for"]

#: Base length (wheel separation) of the Robotarium's robots, by ``robot.preset``, m.
ROBOTARIUM_BASES_M = {"gritsbot": 0.105, "gternal": 0.11}


def release_for(preset_name: str) -> Release:
    """The Robotarium's V2 rules with the preset's robot (its base length).

    Raises
    ------
    ValueError
        A preset that is not a Robotarium robot.
    """
    if preset_name not in ROBOTARIUM_BASES_M:
        raise ValueError(
            f"robot.preset={preset_name!r} is not a Robotarium robot (those are "
            f"{' and '.join(ROBOTARIUM_BASES_M)})"
        )
    return replace(V2, robot=preset_name, base_length_m=ROBOTARIUM_BASES_M[preset_name])


def _pair_distances(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = points.shape[0]
    i, j = np.triu_indices(n, 1)
    d = points[i] - points[j]
    return i, j, np.sqrt((d * d).sum(axis=1))


class RobotariumWorld:
    """N Robotarium unicycles in a convex arena with static access points.

    Parameters
    ----------
    arena : Arena
    access_points : (K, 2) m
    release : Release
        The model (:func:`release_for`).
    control_period_s : float, s
        A whole number of ``release.time_step_s``.
    lookahead_m : d, m
    ap_radius_m : mast radius, m
    body_radius_m : chassis disc radius, m
    """

    def __init__(
        self,
        arena: Arena,
        access_points: np.ndarray,
        *,
        release: Release,
        control_period_s: float,
        lookahead_m: float = 0.05,
        ap_radius_m: float = 0.03,
        body_radius_m: float = 0.055,
    ) -> None:
        steps = control_period_s / release.time_step_s
        if not (steps >= 1 and abs(steps - round(steps)) < 1e-6):
            raise ValueError(
                f"motion.control_period_s={control_period_s:g} must be a whole number of the "
                f"Robotarium's steps of {release.time_step_s:g} s (e.g. {release.time_step_s:g})"
            )
        self.arena = arena
        self.access_points = np.asarray(access_points, dtype=float).reshape(-1, 2)
        self.release = release
        self.substeps = int(round(steps))
        self.lookahead_m = float(lookahead_m)
        self.ap_radius_m = float(ap_radius_m)
        self.body_radius_m = float(body_radius_m)
        self._poses = np.zeros((0, 3))
        self._speed = np.zeros(0)
        self._point_speed = np.zeros(0)
        self._time = 0.0
        self._acc: MonitorAccumulator | None = None
        self._rules = RuleCounts()

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> RobotariumWorld:
        """The world of a scenario, not yet reset.

        Raises
        ------
        ScenarioError
            A preset that is not a Robotarium robot, a control period that is not a whole
            number of Robotarium steps, or α above the speed the wheels reach in every
            direction.
        """
        from covcomm.scenario import ScenarioError, check_speed_supported

        try:
            release = release_for(scenario.robot.preset)
        except ValueError as e:
            raise ScenarioError(str(e), path="robot.preset") from None
        try:
            world = cls(
                scenario.arena(),
                scenario.access_points(),
                release=release,
                control_period_s=scenario.motion.control_period_s,
                lookahead_m=scenario.robot.lookahead_m,
                ap_radius_m=scenario.access_points.radius_m,
                body_radius_m=scenario.robot.body_radius_m,
            )
        except ValueError as e:
            raise ScenarioError(str(e), path="motion.control_period_s") from None
        check_speed_supported(
            scenario,
            wheel_radius_m=release.wheel_radius_m,
            wheel_speed_max_radps=release.max_wheel_speed_radps,
            axle_m=release.base_length_m,
        )
        return world

    # ------------------------------------------------------------------ the World protocol

    @property
    def n_robots(self) -> int:
        return int(self._poses.shape[0])

    @property
    def time_s(self) -> float:
        return self._time

    @property
    def braking_deceleration_mps2(self) -> None:
        """None: the Robotarium's model sets speeds at once."""
        return None

    def _points(self, poses: np.ndarray) -> np.ndarray:
        h = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)
        return poses[:, :2] + self.lookahead_m * h

    def reset(self, positions: np.ndarray, headings: np.ndarray) -> None:
        x = np.array(positions, dtype=float)
        if x.ndim != 2 or x.shape[1] != 2:
            raise ValueError(f"positions must be (N, 2), got shape {x.shape}")
        h = np.array(headings, dtype=float).reshape(-1)
        if h.shape != (x.shape[0],):
            raise ValueError(f"headings must be ({x.shape[0]},), got shape {h.shape}")
        centre = x - self.lookahead_m * np.stack([np.cos(h), np.sin(h)], axis=1)
        self._poses = np.column_stack([centre, h])
        self._speed = np.zeros(x.shape[0])
        self._point_speed = np.zeros(x.shape[0])
        self._time = 0.0
        self._acc = MonitorAccumulator(n_robots=x.shape[0])
        self._rules = RuleCounts()

    def positions(self) -> np.ndarray:
        return self._points(self._poses)

    def snapshot(self) -> WorldSnapshot:
        return WorldSnapshot(
            time_s=self._time,
            positions=self._points(self._poses),
            headings=self._poses[:, 2].copy(),
            body_positions=self._poses[:, :2].copy(),
            point_speed=self._point_speed.copy(),
            body_speed=self._speed.copy(),
        )

    @property
    def monitors(self) -> MonitorSummary:
        if self._acc is None:
            raise RuntimeError("reset() the world first")
        return self._acc.summary()

    @property
    def rules(self) -> dict[str, Any]:
        """The Robotarium's counters since the last reset (:class:`RuleCounts`), with the
        rule's numbers: ``collision_diameter_m``, ``collision_offset_m``."""
        out: dict[str, Any] = self._rules.as_dict()
        out["collision_diameter_m"] = self.release.collision_diameter_m
        out["collision_offset_m"] = self.release.collision_offset_m
        for k in ("min_collision_distance_m", "min_boundary_distance_m"):
            if not math.isfinite(out[k]):
                out[k] = None
        return out

    def advance(self, velocities: np.ndarray, duration_s: float) -> WorldStepReport:
        if self._acc is None:
            raise RuntimeError("reset() the world first")
        u = np.asarray(velocities, dtype=float)
        if u.shape != (self.n_robots, 2):
            raise ValueError(f"velocities must be ({self.n_robots}, 2), got shape {u.shape}")
        rel, dt = self.release, self.release.time_step_s
        steps = duration_s / dt
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise ValueError(f"duration_s={duration_s} is not a multiple of the step {dt}")
        n = self.n_robots
        r, r_ap = self.body_radius_m, self.ap_radius_m
        aps = self.access_points
        max_point = np.zeros(n)
        max_body = np.zeros(n)
        minima = [math.inf] * 4  # point separation, robot gap, wall gap, AP gap
        contacts: list[ContactEvent] = []
        poses = self._poses
        for _ in range(int(round(steps))):
            cmd = point_to_unicycle(u, poses[:, 2], self.lookahead_m)
            self._rules.validate(
                rel, poses, cmd, boundary_distance_m=self.arena.wall_distance(poses[:, :2])
            )
            p0 = self._points(poses)
            poses = rel.step(poses, cmd)
            self._time += dt
            p1 = self._points(poses)
            body_speed = np.abs(rel.executed(cmd)[:, 0])
            point_speed = np.sqrt(((p1 - p0) ** 2).sum(axis=1)) / dt
            np.maximum(max_point, point_speed, out=max_point)
            np.maximum(max_body, body_speed, out=max_body)
            c = poses[:, :2]
            if n > 1:
                _, _, dp = _pair_distances(p1)
                minima[0] = min(minima[0], float(dp.min()))
                i, j, dc = _pair_distances(c)
                minima[1] = min(minima[1], float(dc.min()) - 2 * r)
                for a, b, d in zip(i[dc < 2 * r], j[dc < 2 * r], dc[dc < 2 * r], strict=True):
                    contacts.append(
                        self._event(ContactKind.ROBOT_ROBOT, a, f"robot{b}", b,
                                    0.5 * (c[a] + c[b]), 2 * r - d, dt)
                    )  # fmt: skip
            wd = self.arena.wall_distance(c)
            minima[2] = min(minima[2], float(wd.min()) - r)
            for a in np.flatnonzero(wd < r):
                k = int(np.argmin(self.arena.offsets - c[a] @ self.arena.normals.T))
                contacts.append(
                    self._event(ContactKind.ROBOT_WALL, a, f"wall{k}", k, c[a], r - wd[a], dt)
                )
            if aps.shape[0]:
                da = np.sqrt(((c[:, None, :] - aps[None, :, :]) ** 2).sum(axis=2))
                minima[3] = min(minima[3], float(da.min()) - r - r_ap)
                for a, k in zip(*np.nonzero(da < r + r_ap), strict=True):
                    contacts.append(
                        self._event(ContactKind.ROBOT_AP, a, f"ap{k}", k, c[a],
                                    r + r_ap - da[a, k], dt)
                    )  # fmt: skip
            self._speed, self._point_speed = body_speed, point_speed
        self._poses = poses
        points = self._points(poses)
        report = WorldStepReport(
            time_s=self._time,
            duration_s=duration_s,
            positions=points,
            headings=poses[:, 2].copy(),
            body_positions=poses[:, :2].copy(),
            point_speed=self._point_speed.copy(),
            body_speed=self._speed.copy(),
            max_point_speed=max_point,
            max_body_speed=max_body,
            min_point_separation_m=minima[0],
            min_robot_gap_m=minima[1],
            min_wall_gap_m=minima[2],
            min_ap_gap_m=minima[3],
            contacts=tuple(contacts),
        )
        self._acc.add(report)
        return report

    def _event(self, kind, robot, other, other_index, pos, pen, dur) -> ContactEvent:  # noqa: ANN001
        return ContactEvent(
            time_s=float(self._time),
            kind=kind,
            robot=int(robot),
            other=other,
            other_index=int(other_index),
            position=(float(pos[0]), float(pos[1])),
            penetration_m=float(pen),
            duration_s=float(dur),
        )
