"""A stand-in for the Robotarium's ``rps.robotarium.Robotarium`` (its V2 API) that runs a
submission in the Robotarium's published model (:mod:`covcomm.sim.robotarium_model`) and
counts its errors as the Robotarium does; ``covcomm check robotarium`` puts it on the path of
the script it runs (as ``rps.robotarium``).

Differences from the Robotarium's simulator, all on the side of the check: the drive-in from
the chargers is not simulated (the robots start at the initial conditions, as with V2's
``skip_initialization=True``); instead the initial conditions are checked for what the drive-in
needs (:func:`drive_in_problems`). No figure is drawn, the sensors are not simulated, and the
steps are not throttled to real time.
"""

from __future__ import annotations

import importlib.abc
import json
import os
import sys
from typing import Any

import numpy as np

from covcomm.sim.robotarium_model import V2, Release, RuleCounts

__all__ = ["BLOCKED", "Robotarium", "drive_in_problems"]

#: Modules the testbed has and the Robotarium does not: importing one in a checked script fails.
BLOCKED = frozenset(
    {
        "covcomm", "controllers", "piqp", "qpsolvers", "mujoco", "rerun", "clarabel", "osqp",
        "cvxpy", "gymnasium", "pettingzoo", "dask", "hypothesis",
    }
)  # fmt: skip
#: The drive-in's barrier keeps the robots' projected points (0.05 m ahead) this far apart, m.
BARRIER_SAFETY_RADIUS_M = 0.15
#: Centres this far apart the drive-in reaches: the spacing of V2's own generated poses (it
#: reached 14 of them in 1650 steps; it did not reach 14 robots on two rings with points 0.24 m
#: apart in 6000), m.
DRIVE_IN_SPACING_M = 0.5
#: The Robotarium's charger slots.
CHARGERS = 22


class _Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname: str, path: Any, target: Any = None) -> None:  # noqa: ARG002
        if fullname.split(".")[0] in BLOCKED:
            raise ImportError(f"{fullname} is not available on the Robotarium")
        return None


def drive_in_problems(poses: np.ndarray, release: Release = V2) -> list[str]:
    """What keeps the drive-in from reaching ``poses`` (N, 3), one line each (empty: none).

    The drive-in starts at the charger slots and drives with the unicycle barrier
    certificate (safety radius 0.15 m between points 0.05 m ahead of the robots) until every
    robot is within 0.05 m and 0.2 rad of its pose, so: at most 22 robots; every centre inside
    the arena by a robot radius; the projected points 0.15 m apart; and, as measured with V2's
    simulator, centres :data:`DRIVE_IN_SPACING_M` apart.
    """
    out = []
    n = poses.shape[0]
    if n > CHARGERS:
        out.append(f"{n} robots, more than the {CHARGERS} charger slots")
    x0, x1, y0, y1 = release.boundaries_m
    r = release.robot_diameter_m / 2
    x, y = poses[:, 0], poses[:, 1]
    bad = np.flatnonzero((x < x0 + r) | (x > x1 - r) | (y < y0 + r) | (y > y1 - r))
    if bad.size:
        out.append(
            f"initial conditions of robots {bad.tolist()} are within a robot radius ({r:g} m) "
            "of the boundary"
        )
    if n > 1:
        i, j = np.triu_indices(n, 1)
        dc = np.sqrt(((poses[i, :2] - poses[j, :2]) ** 2).sum(axis=1))
        k = int(dc.argmin())
        if dc[k] < DRIVE_IN_SPACING_M:
            out.append(
                f"initial conditions of robots {int(i[k])} and {int(j[k])} are {dc[k]:.3f} m "
                f"apart, less than the {DRIVE_IN_SPACING_M:g} m the drive-in is known to reach"
            )
        proj = poses[:, :2] + 0.05 * np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])])
        i, j = np.triu_indices(n, 1)
        d = np.sqrt(((proj[i] - proj[j]) ** 2).sum(axis=1))
        k = int(d.argmin())
        if d[k] < BARRIER_SAFETY_RADIUS_M:
            out.append(
                f"initial conditions of robots {int(i[k])} and {int(j[k])} put their projected "
                f"points {d[k]:.3f} m apart, less than the drive-in barrier's "
                f"{BARRIER_SAFETY_RADIUS_M:g} m"
            )
    return out


class Robotarium:
    """The Robotarium's V2 interface over its published model (keyword-only constructor)."""

    def __init__(self, **kwargs: Any) -> None:
        n = kwargs.get("number_of_robots", -1)
        show = kwargs.get("show_figure", False)
        ic = kwargs.get("initial_conditions", np.array([]))
        real_time = kwargs.get("sim_in_real_time", True)
        assert isinstance(n, int), f"NumberOfRobots must be an integer. Received {type(n)}."
        assert isinstance(show, bool), "ShowFigure must be a boolean."
        assert isinstance(real_time, bool), "SimInRealTime must be a boolean."
        assert isinstance(ic, np.ndarray), "InitialConditions must be a numpy ndarray."
        assert 0 <= n <= 50, "Number of robots must be >= 0 and <= 50"
        if ic.size == 0:
            raise AssertionError("the check needs initial_conditions (3 x N)")
        assert ic.shape == (3, n), f"initial_conditions must be 3 x {n}, got {ic.shape}"
        self.number_of_robots = n
        self.release = V2
        self._poses = np.array(ic, dtype=float).T.copy()  # (N, 3)
        self._commands = np.zeros((n, 2))
        self._called_step_already = True
        self._checked_poses_already = False
        self._rules = RuleCounts()
        self._drive_in = drive_in_problems(self._poses)
        self._initial = self._poses.copy()
        sys.meta_path.insert(0, _Blocker())

    def get_poses(self) -> np.ndarray:
        assert not self._checked_poses_already, "Can only call get_poses() once per call of step()!"
        self._called_step_already = False
        self._checked_poses_already = True
        return self._poses.T.copy()

    def set_velocities(self, ids: np.ndarray, velocities: np.ndarray) -> None:
        v = np.asarray(velocities, dtype=float)
        assert v.shape[0] == 2 and v.shape[1] <= self.number_of_robots, (
            f"velocities must be 2 x N, got {v.shape}"
        )
        self._commands[np.asarray(ids)] = v.T

    def step(self) -> None:
        assert not self._called_step_already, "Make sure you call get_poses before calling step()!"
        self._called_step_already = True
        self._checked_poses_already = False
        self._rules.validate(self.release, self._poses, self._commands)
        self._poses = self.release.step(self._poses, self._commands)

    def debug(self) -> None:
        """Print the Robotarium's verdict in its words and hand the counters to the check."""
        rules = self._rules
        print(
            f"Your simulation took approximately {rules.steps * self.release.time_step_s:.2f} "
            "real seconds to execute.\n"
        )
        hard = rules.boundary + rules.collision
        if hard == 0 and rules.actuator == 0:
            print("No errors or warnings in your simulation!  Your script will run on the "
                  "Robotarium!\n")  # fmt: skip
        elif hard == 0:
            print("No hard errors detected, your script will run on the Robotarium!\n")
            pct = 100 * rules.actuator / max(rules.steps, 1)
            print(
                f"WARNING: {rules.actuator} out of {rules.steps} (~{pct:.0f}%) timesteps had "
                "velocity command(s) exceed actuator limits."
            )
        else:
            print("Errors detected, your script will NOT run on the Robotarium!\n")
            print("Errors:")
            if rules.collision:
                print(f"\t Simulation had {rules.collision} time steps where robots were too "
                      "close (potential collision).")  # fmt: skip
            if rules.boundary:
                print(f"\t Simulation had {rules.boundary} time steps where robots were "
                      "outside boundaries.")  # fmt: skip
        out = os.environ.get("COVCOMM_ROBOTARIUM_REPORT")
        if out:
            data = rules.as_dict()
            data["drive_in_problems"] = self._drive_in
            data["n_robots"] = self.number_of_robots
            with open(out, "w", encoding="utf-8") as f:
                json.dump(data, f)
