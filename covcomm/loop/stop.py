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

__all__ = ["Converged", "StopCondition", "centroid_distances"]

_MOVED = int(MotionStatus.MOVED)


def centroid_distances(coverage: Any, sensing_width_m: float) -> np.ndarray:
    """‖C̃_i − x_i‖ per robot, (N,) m: the distance to the f-weighted centroid of its cell,
    w² ‖∇_i H‖ / (2 r_i) (∇_i H = ∫_{V_i} ∂f/∂x_i φ = (2/w²) r_i (C̃_i − x_i), eq. 2, 4, 5;
    the Voronoi boundary terms cancel). A cell without information (r_i = 0) is at its best
    wherever the robot stands: 0."""
    g = np.asarray(coverage.grad_coverage, dtype=float)
    r = np.asarray(coverage.rates, dtype=float)
    num = sensing_width_m**2 * row_norms(g)
    return np.divide(num, 2.0 * r, out=np.zeros_like(num), where=r > 0)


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

    A step the testbed scored itself (:class:`covcomm.loop.score.Referee`: every controller but
    its own Algorithm-1 ones) says only whether a robot was sent a command: a zero one reads
    ``STATIONARY`` whether the robot was frozen or had arrived. There a still robot counts as
    free when it stands within ``settle_m`` of where its own coverage is best,
    the f-weighted centroid C̃_i of its cell: since ∇_i H = (2/w²) r_i (C̃_i − x_i) for the
    sensing f = exp(−‖q − x‖²/w²) (eq. 2, 4, 5), ‖C̃_i − x_i‖ = w² ‖∇_i H‖ / (2 r_i), from the
    scored step's true positions. A robot held still away from its optimum (a relay, a
    deadlock) still does not count. For the testbed's own controllers ``STATIONARY`` is
    Algorithm 1's own account and is kept.

    Parameters
    ----------
    window_steps : int
        ≥ 1.
    step_m : float, m
        Net displacement per step below which a robot is still.
    stop : bool
        As a stop condition, stop the run once converged (False: only report it).
    sensing_width_m : float, m, optional
        w of the sensing f; None: a still robot of a refereed step never counts as free.
    settle_m : float, m, optional
        How near C̃_i a still robot must stand; default ``window_steps × step_m``, the drift
        the test allows a moving robot over a window (:meth:`from_scenario` adds 3σ of
        localisation noise: no controller knows where its robot is better than that).
    """

    name = "convergence"

    def __init__(
        self,
        window_steps: int,
        step_m: float,
        *,
        stop: bool = True,
        sensing_width_m: float | None = None,
        settle_m: float | None = None,
    ) -> None:
        if int(window_steps) < 1:
            raise ValueError(f"window_steps={window_steps} must be >= 1")
        if sensing_width_m is not None and not float(sensing_width_m) > 0:
            raise ValueError(f"sensing_width_m={sensing_width_m} must be > 0")
        if settle_m is not None and not float(settle_m) >= 0:
            raise ValueError(f"settle_m={settle_m} must be >= 0")
        self.window = int(window_steps)
        self.step_m = float(step_m)
        self.stop = bool(stop)
        self.sensing_width_m = None if sensing_width_m is None else float(sensing_width_m)
        self.settle_m = self.window * self.step_m if settle_m is None else float(settle_m)
        self.start(None)

    @classmethod
    def from_scenario(cls, scenario: Any) -> Converged:
        """``run.convergence_window_s``, ``run.convergence_step_m``, ``run.stop_when_converged``;
        the sensing width, and ``settle_m`` = window × step + 3 ``localization.noise_std_m``."""
        dt = scenario.motion.control_period_s
        window = max(1, int(round(scenario.run.convergence_window_s / dt)))
        step_m = scenario.run.convergence_step_m
        return cls(
            window,
            step_m,
            stop=scenario.run.stop_when_converged,
            sensing_width_m=scenario.sensing().width_m,
            settle_m=window * step_m + 3.0 * scenario.localization.noise_std_m,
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
        if self.sensing_width_m is not None and out is not record.control and not free.all():
            free = free | (centroid_distances(out.coverage, self.sensing_width_m) <= self.settle_m)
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
