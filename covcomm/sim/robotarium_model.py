"""The Robotarium's published model: its constants, its unicycle step and its admission rules.

The numbers are those of the Robotarium's own simulator (``rps``), in two releases:

- ``V2`` (``robotarium_python_simulator`` 2.x, ``rps/robotarium_abc.py``): the GTernal robot,
  0.11 m across, wheel radius 0.016 m, base 0.11 m; a step of 0.033 s; each wheel clipped to
  ``MAX_LINEAR_VELOCITY / WHEEL_RADIUS`` = 12.5 rad/s before the Euler step; a collision when
  two centres, each shifted 0.025 m forward along its heading, come within 0.135 m.
- ``PYPI_2020`` (the PyPI package ``robotarium-python-simulator`` 0.0.0): the GRITSbot,
  0.11 m across, base 0.105 m; v and ω clipped separately in ``set_velocities`` (to 0.2 m/s and
  2 (r / D) v_max / r = 3.64 rad/s) and no wheel clipping in the step; a collision when two
  centres come within 0.11 m.

Both count, at every step and before the step's motion, a boundary error per step (V2; per
robot and step in the older release) when a centre is outside x ∈ [−1.6, 1.6], y ∈ [−1, 1],
a collision per pair and step, and an actuator-limit warning per step when a commanded wheel
speed exceeds the limit. Boundary and collision errors reject a script; the warning does not.

Arrays are (N, 3) poses ``(x, y, θ)`` and (N, 2) commands ``(v, ω)`` (the Robotarium's own
are 3 × N and 2 × N).

Examples
--------
>>> V2.max_wheel_speed_radps, round(V2.max_angular_speed_radps, 3)
(12.5, 3.636)
>>> round(V2.speed_every_direction_mps(0.05), 4)
0.1345
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PYPI_2020", "RELEASES", "V2", "Release", "RuleCounts", "point_to_unicycle"]


@dataclass(frozen=True, kw_only=True)
class Release:
    """One release of the Robotarium's simulator.

    Attributes
    ----------
    name : str
    robot : str
        The robot it models (the matching ``robot.preset``).
    time_step_s : float, s
    max_linear_speed_mps : float, m/s
    robot_diameter_m, wheel_radius_m, base_length_m : float, m
    collision_diameter_m : float, m
        Two (shifted) centres at or within this distance are a collision.
    collision_offset_m : float, m
        Forward shift of each centre before the collision test.
    boundaries_m : (x_min, x_max, y_min, y_max), m
    wheel_clipping : bool
        The step clips each wheel to its limit (V2); else v and ω are clipped separately.
    boundary_per_robot : bool
        A boundary error counts once per robot outside (the older release), else once per step.
    """

    name: str
    robot: str
    time_step_s: float = 0.033
    max_linear_speed_mps: float = 0.2
    robot_diameter_m: float = 0.11
    wheel_radius_m: float = 0.016
    base_length_m: float
    collision_diameter_m: float
    collision_offset_m: float
    boundaries_m: tuple[float, float, float, float] = field(default=(-1.6, 1.6, -1.0, 1.0))
    wheel_clipping: bool
    boundary_per_robot: bool

    @property
    def max_wheel_speed_radps(self) -> float:
        """Wheel speed limit, rad/s (``MAX_LINEAR_VELOCITY / WHEEL_RADIUS``)."""
        return self.max_linear_speed_mps / self.wheel_radius_m

    @property
    def max_angular_speed_radps(self) -> float:
        """ω limit, rad/s (``2 (r / D) v_max / r``, as the simulator computes it)."""
        return 2.0 * (self.wheel_radius_m / self.robot_diameter_m) * self.max_wheel_speed_radps

    def speed_every_direction_mps(self, lookahead_m: float) -> float:
        """Speed a point ``lookahead_m`` ahead of the axle reaches in every direction without
        a wheel exceeding its limit: ``v_max / sqrt(1 + (b / 2d)²)``, m/s."""
        k = self.base_length_m / (2.0 * lookahead_m)
        w_lim = self.max_angular_speed_radps * lookahead_m
        return min(self.max_linear_speed_mps / math.sqrt(1.0 + k * k), w_lim)

    def wheel_speeds(self, commands: np.ndarray) -> np.ndarray:
        """(N, 2) ``(v, ω)`` → (N, 2) left and right wheel speeds, rad/s."""
        v, w = commands[:, 0], commands[:, 1]
        r, b = self.wheel_radius_m, self.base_length_m
        return np.stack([(2 * v - b * w) / (2 * r), (2 * v + b * w) / (2 * r)], axis=1)

    def executed(self, commands: np.ndarray) -> np.ndarray:
        """The ``(v, ω)`` the simulator integrates for commanded ``(v, ω)``, (N, 2)."""
        c = np.asarray(commands, dtype=float)
        if not self.wheel_clipping:
            v = np.clip(c[:, 0], -self.max_linear_speed_mps, self.max_linear_speed_mps)
            lim = self.max_angular_speed_radps
            return np.stack([v, np.clip(c[:, 1], -lim, lim)], axis=1)
        wheels = np.clip(
            self.wheel_speeds(c), -self.max_wheel_speed_radps, self.max_wheel_speed_radps
        )
        r, b = self.wheel_radius_m, self.base_length_m
        return np.stack(
            [r / 2 * (wheels[:, 0] + wheels[:, 1]), r / b * (wheels[:, 1] - wheels[:, 0])], axis=1
        )

    def step(self, poses: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """One Euler step of the unicycles: poses (N, 3) after ``time_step_s`` under the
        executed commands (heading wrapped to (−π, π])."""
        u = self.executed(commands)
        p = np.array(poses, dtype=float)
        dt = self.time_step_s
        p[:, 0] += dt * u[:, 0] * np.cos(poses[:, 2])
        p[:, 1] += dt * u[:, 0] * np.sin(poses[:, 2])
        th = poses[:, 2] + dt * u[:, 1]
        p[:, 2] = np.arctan2(np.sin(th), np.cos(th))
        return p

    def collision_centres(self, poses: np.ndarray) -> np.ndarray:
        """The centres the collision rule compares, (N, 2) m."""
        h = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)
        return poses[:, :2] + self.collision_offset_m * h

    def min_collision_distance_m(self, poses: np.ndarray) -> float:
        """Smallest distance between two collision centres, m (inf for one robot)."""
        c = self.collision_centres(poses)
        if c.shape[0] < 2:
            return math.inf
        d = np.sqrt(((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=2))
        return float(d[np.triu_indices(c.shape[0], 1)].min())

    def boundary_distance_m(self, poses: np.ndarray) -> float:
        """Smallest signed distance of a centre to the boundary, m (< 0: outside)."""
        x0, x1, y0, y1 = self.boundaries_m
        x, y = poses[:, 0], poses[:, 1]
        return float(np.minimum.reduce([x - x0, x1 - x, y - y0, y1 - y]).min())


#: Robotarium V2 (GTernal), the simulator the Robotarium verifies submissions with.
V2 = Release(
    name="v2",
    robot="gternal",
    base_length_m=0.11,
    collision_diameter_m=0.135,
    collision_offset_m=0.025,
    wheel_clipping=True,
    boundary_per_robot=False,
)
#: The PyPI release ``robotarium-python-simulator`` 0.0.0 (2020, GRITSbot).
PYPI_2020 = Release(
    name="pypi-2020",
    robot="gritsbot",
    base_length_m=0.105,
    collision_diameter_m=0.11,
    collision_offset_m=0.0,
    wheel_clipping=False,
    boundary_per_robot=True,
)
RELEASES: dict[str, Release] = {r.name: r for r in (V2, PYPI_2020)}


def point_to_unicycle(
    velocities: np.ndarray, headings: np.ndarray, lookahead_m: float
) -> np.ndarray:
    """The near-identity map: point velocities (N, 2) m/s → ``(v, ω)`` (N, 2).

    ``v = cos θ uₓ + sin θ u_y``, ``ω = (−sin θ uₓ + cos θ u_y) / d``: the point ``d`` ahead
    of the axle then moves with ``u`` exactly (in continuous time). The Robotarium's
    ``si_to_uni_dyn`` with projection distance d is the same map.
    """
    c, s = np.cos(headings), np.sin(headings)
    u = np.asarray(velocities, dtype=float)
    return np.stack([c * u[:, 0] + s * u[:, 1], (-s * u[:, 0] + c * u[:, 1]) / lookahead_m], axis=1)


@dataclass(kw_only=True)
class RuleCounts:
    """The Robotarium's error counters, as its ``_validate`` keeps them.

    Attributes
    ----------
    steps : int
        Steps validated.
    boundary : int
        Boundary errors (per step in V2, per robot and step in the older release).
    collision : int
        Collisions (pair × step).
    actuator : int
        Steps with a commanded wheel speed over the limit (a warning only).
    min_collision_distance_m : float, m
        Closest approach of two collision centres.
    min_boundary_distance_m : float, m
        Closest approach of a centre to the boundary (< 0: outside).
    """

    steps: int = 0
    boundary: int = 0
    collision: int = 0
    actuator: int = 0
    min_collision_distance_m: float = math.inf
    min_boundary_distance_m: float = math.inf

    def validate(
        self,
        release: Release,
        poses: np.ndarray,
        commands: np.ndarray,
        *,
        boundary_distance_m: np.ndarray | None = None,
    ) -> None:
        """Count one step's errors, as the simulator does before it integrates.

        Parameters
        ----------
        release : Release
        poses : (N, 3) poses at the step's start
        commands : (N, 2) commanded ``(v, ω)`` (before clipping)
        boundary_distance_m : (N,) signed distance of each centre to another arena's boundary
            (< 0 outside); default the release's rectangle
        """
        if boundary_distance_m is None:
            b = release.boundaries_m
            x, y = poses[:, 0], poses[:, 1]
            boundary_distance_m = np.minimum.reduce([x - b[0], b[1] - x, y - b[2], b[3] - y])
        outside = boundary_distance_m < 0
        if release.boundary_per_robot:
            self.boundary += int(np.count_nonzero(outside))
        else:
            self.boundary += int(bool(outside.any()))
        dist = float(boundary_distance_m.min())
        self.min_boundary_distance_m = min(self.min_boundary_distance_m, dist)
        c = release.collision_centres(poses)
        n = c.shape[0]
        if n > 1:
            i, j = np.triu_indices(n, 1)
            d = np.sqrt(((c[i] - c[j]) ** 2).sum(axis=1))
            self.collision += int(np.count_nonzero(d <= release.collision_diameter_m))
            self.min_collision_distance_m = min(self.min_collision_distance_m, float(d.min()))
        wheels = release.wheel_speeds(np.asarray(commands, dtype=float))
        self.actuator += int(bool((np.abs(wheels) > release.max_wheel_speed_radps).any()))
        self.steps += 1

    @property
    def admitted(self) -> bool:
        """No boundary or collision error (warnings do not reject)."""
        return self.boundary == 0 and self.collision == 0

    def as_dict(self) -> dict[str, float | int | bool]:
        """The counters as plain values."""
        return {
            "steps": self.steps,
            "boundary_errors": self.boundary,
            "collision_errors": self.collision,
            "actuator_warnings": self.actuator,
            "min_collision_distance_m": self.min_collision_distance_m,
            "min_boundary_distance_m": self.min_boundary_distance_m,
            "admitted": self.admitted,
        }
