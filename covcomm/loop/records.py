"""What the closed loop hands out: one :class:`StepRecord` per control step, one
:class:`RunOutcome` per :meth:`~covcomm.loop.Simulation.run`."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from covcomm.network import ControlStep
    from covcomm.sim.world import WorldSnapshot, WorldStepReport

__all__ = ["RunOutcome", "RunStatus", "StepRecord"]


class RunStatus(enum.StrEnum):
    """How a run ended."""

    COMPLETE = "complete"
    """Every requested step ran."""
    STOPPED = "stopped"
    """The stop condition ended it early (e.g. converged); a finished run too."""
    INTERRUPTED = "interrupted"
    """KeyboardInterrupt (Ctrl-C, or a signal handler raising it) at a step boundary."""
    FAILED = "failed"
    """An exception inside the loop; see :attr:`RunOutcome.error`."""

    @property
    def finished(self) -> bool:
        """True for a run that ended as asked (complete or stopped)."""
        return self in (RunStatus.COMPLETE, RunStatus.STOPPED)


@dataclass(frozen=True, kw_only=True, eq=False, slots=True)
class StepRecord:
    """One control step of the closed loop, from t_k to t_k + Δt.

    Attributes
    ----------
    k : int
        Control-step index since the last reset.
    t_s : float, s
        t_k = k Δt.
    positions : (N, 2) array, m
        The controlled points as the controller saw them at t_k (after any sensing
        perturbation; the truth is ``start.positions``).
    velocities : (N, 2) array, m/s
        The command sent to the world, held over the interval (eq. 26).
    targets : (N, 2) array, m
        Where the command takes the points: ``positions + velocities Δt``.
    control : ControlStep or None
        What the controller computed; None when the caller gave the command (or the
        controller returned bare steps).
    scored : ControlStep
        The testbed's account of the step, which every output reads (:mod:`covcomm.loop.score`):
        ``control`` itself for the testbed's own Algorithm-1 controllers, else H, r_i, c_i and
        the cells computed by the testbed at the true positions.
    start : WorldSnapshot
        The world's true state at t_k (points, chassis, headings, speeds).
    world : WorldStepReport
        The world's report of the interval (extrema over every physics step, contacts, the
        state at t_k + Δt).
    tracking_error : (N,) array, m
        ‖p_i(t_k + Δt) − target_i‖.
    outside_safe : (N,) bool array or None
        Robots outside their safe cell F_i or inside an AP keep-out at t_k, at their true
        positions (with perturbed sensing, against the true positions' safe cells; None
        without a controller step).
    clock_s : float, s
        ``time.perf_counter()`` when the step began.
    timings : dict[str, float]
        Wall-clock seconds of the phases so far (controller phases, ``world``; the run loop
        adds each sink's ``on_step`` as it returns).
    """

    k: int
    t_s: float
    positions: np.ndarray
    velocities: np.ndarray
    targets: np.ndarray
    control: ControlStep | None
    scored: ControlStep
    start: WorldSnapshot
    world: WorldStepReport
    tracking_error: np.ndarray
    outside_safe: np.ndarray | None
    clock_s: float
    timings: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True, eq=False)
class RunOutcome:
    """The result of :meth:`~covcomm.loop.Simulation.run`.

    Attributes
    ----------
    status : RunStatus
    steps : int
        Control steps this call ran.
    wall_time_s : float, s
        Wall clock of the loop, sinks included.
    summary : dict
        The sinks' summary fragments, merged (nested dicts merged key by key).
    last : StepRecord or None
        The last step's record.
    error : BaseException or None
        What ended a failed run (the first of :attr:`errors`).
    errors : tuple of BaseException
        Every exception of the run: the step's, then each failing sink's ``finish``.
    """

    status: RunStatus
    steps: int
    wall_time_s: float
    summary: dict[str, Any]
    last: StepRecord | None = None
    error: BaseException | None = None
    errors: tuple[BaseException, ...] = ()
