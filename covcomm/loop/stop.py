"""Stop conditions: callables ``stop(record) -> bool`` asked after every step's sinks.

:class:`Converged` is the testbed's strict notion of convergence; it is also a sink, so a run
reports when it converged whether or not it stops there.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from covcomm.motion import MotionStatus
from covcomm.numeric import row_norms

if TYPE_CHECKING:
    from covcomm.loop.records import RunStatus, StepRecord
    from covcomm.loop.simulation import Simulation

__all__ = ["Converged", "StopCondition"]

_MOVED = int(MotionStatus.MOVED)


class StopCondition(Protocol):
    """Ends a run early: called after every step (after the sinks); True stops the run."""

    def __call__(self, record: StepRecord) -> bool: ...


class Converged:
    """Converged: over the last ``window_steps`` steps every robot's net displacement per step
    is below ``step_m``, every robot is feasible now (c_i ≥ 0), and every robot was free to move
    (solved its QP) in at least half the window. The displacement is of where the commands take
    the true points (a step's target plus the truth minus the position the controller saw):
    localisation noise moves the seen positions by √2σ a step, which no robot can help.

    Robots frozen by Algorithm 1 (c_i < 0) or by an infeasible QP do not count as converged;
    robots dithering around their optimum do. The convergence time is the start of the first
    such window.

    Parameters
    ----------
    window_steps : int
        ≥ 1.
    step_m : float, m
        Net displacement per step below which a robot is still.
    stop : bool
        As a stop condition, stop the run once converged (False: only report it).
    """

    name = "convergence"

    def __init__(self, window_steps: int, step_m: float, *, stop: bool = True) -> None:
        if int(window_steps) < 1:
            raise ValueError(f"window_steps={window_steps} must be >= 1")
        self.window = int(window_steps)
        self.step_m = float(step_m)
        self.stop = bool(stop)
        self.start(None)

    @classmethod
    def from_scenario(cls, scenario: Any) -> Converged:
        """``run.convergence_window_s``, ``run.convergence_step_m``, ``run.stop_when_converged``."""
        dt = scenario.motion.control_period_s
        return cls(
            max(1, int(round(scenario.run.convergence_window_s / dt))),
            scenario.run.convergence_step_m,
            stop=scenario.run.stop_when_converged,
        )

    def start(self, sim: Simulation | None) -> None:
        self.dt = 0.0 if sim is None else sim.control_period_s
        self.converged_step: int | None = None
        self._history: deque[np.ndarray] = deque(maxlen=self.window + 1)
        self._moved: deque[np.ndarray] = deque(maxlen=self.window)
        self._moved_count: np.ndarray | None = None

    def on_step(self, record: StepRecord) -> None:
        out = record.scored
        if self.converged_step is not None or out is None:
            return
        free = out.plan.status == _MOVED
        if self._moved_count is None:
            self._moved_count = np.zeros(free.shape[0], dtype=np.int64)
        moved, count = self._moved, self._moved_count
        if len(moved) == moved.maxlen:
            count -= moved[0]
        moved.append(free)
        count += free
        history = self._history
        # The robots' own displacement: where the sent steps take the true points (the
        # targets are of the positions the controller saw, which localisation noise moves by
        # √2σ between two steps, above step_m at σ = 1 mm; without noise the shift is 0).
        start, seen = getattr(record, "start", None), getattr(record, "positions", None)
        shift = None if start is None or seen is None else start.positions - seen
        history.append(out.targets if shift is None else out.targets + shift)
        if len(history) <= self.window:
            return
        net = row_norms(history[-1] - history[0]) / self.window
        if (
            (net < self.step_m).all()
            and (out.routing.c >= 0).all()
            and (2 * count >= self.window).all()
        ):
            self.converged_step = record.k + 1 - self.window

    def __call__(self, record: StepRecord) -> bool:
        return self.stop and self.converged_step is not None

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        k = self.converged_step
        return {
            "converged": k is not None,
            "convergence_time_s": None if k is None else k * sim.control_period_s,
        }
