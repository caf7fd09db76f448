"""A team controller of your own, run and scored by the testbed like the built-ins.

The class implements the ``covcomm.loop.Controller`` protocol — ``reset(n_robots)`` and
``plan(positions, *, previous, timings=None)`` — and builds itself with the classmethod
``from_scenario(scenario, world)``. ``plan`` may return bare steps δ (an (N, 2) array, m; the
command is δ/Δt): the testbed then computes H, the rates r_i, the cells and c_i itself, with the
routes of its routing reference, and judges the verdict from what the world reports.

Run it from the repository (or anywhere ``examples`` is importable) with the command line::

    covcomm run paper-fast --world kinematic --duration 2 \
        --controller examples.own_controller:Spread

or, as here, through the Python API. Kinematic, 2 s: a few seconds.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # examples.own_controller importable

from covcomm.run import run_scenario  # noqa: E402
from covcomm.scenario import apply_overrides, load_scenario  # noqa: E402


class Spread:
    """Every robot drifts away from the team's centre at a fraction of α, until it is within
    ``stop_m`` of a wall: simple, communication-blind, and not safe."""

    def __init__(self, arena, speed_mps: float, control_period_s: float) -> None:  # noqa: ANN001
        self.arena = arena
        self.speed_mps = speed_mps
        self.dt = control_period_s
        self.stop_m = 0.2

    @classmethod
    def from_scenario(cls, scenario, world) -> Spread:  # noqa: ANN001, ARG003
        return cls(scenario.arena(), scenario.motion.speed_mps, scenario.motion.control_period_s)

    def reset(self, n_robots: int) -> None:
        pass

    def plan(self, positions: np.ndarray, *, previous, timings=None) -> np.ndarray:  # noqa: ANN001, ARG002
        away = positions - positions.mean(axis=0)
        away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-12)
        near_wall = self.arena.wall_distance(positions) < self.stop_m
        u = 0.5 * self.speed_mps * away
        u[near_wall] = 0.0
        return u * self.dt  # the steps δ, m


if __name__ == "__main__":
    scenario = apply_overrides(
        load_scenario("paper-fast"),
        ["controller=examples.own_controller:Spread", "trace.enabled=false"],
    )
    with tempfile.TemporaryDirectory() as tmp:
        result = run_scenario(
            scenario, world="kinematic", out_dir=Path(tmp) / "run", duration_s=2.0, figures=False
        )
    s = result.summary
    cov = s["coverage"]
    print(f"controller {s['controller']}: H/∫φ {cov['initial'] / cov['phi_mass']:.3f} -> "
          f"{cov['final_ratio']:.3f}")  # fmt: skip
    mark = {True: "held", False: "BROKEN", None: "?"}
    for key, entry in s["verdict"].items():
        print(f"  {key:<20} {mark[entry['holds']]:<7} {entry['says']}")
