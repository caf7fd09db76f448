"""The testbed's own account of a control step: what happened, scored the same way for every
controller.

The outputs (:mod:`covcomm.sinks`: statistics, time series, trace, verdict) read each step's
:attr:`~covcomm.loop.StepRecord.scored`, a :class:`~covcomm.network.ControlStep`. For the
testbed's own implementations of Algorithm 1 (:data:`SELF_SCORED`: ``paper``, ``guarded``,
``lloyd-filtered`` and the message-passing controller) that is the controller's step itself —
their perception *is* the testbed's computation (:meth:`covcomm.network.Network.perceive` at
the positions the loop gave them), so nothing is computed twice and their outputs stay as they
were. For every other controller, and for a command given to
:meth:`~covcomm.loop.Simulation.step`, a :class:`Referee` computes it from what happened:

- the Voronoi and safe cells, H and the rates r_i (eq. 4, 5) at the robots' true positions at
  t_k (not the ones a controller may have been shown);
- the links at those positions, and c_i (eq. 8) of the controller's routes when it returned a
  :class:`~covcomm.network.ControlStep` whose links are those links, else of the testbed's
  routing reference: the centralised optimum of problem (10) at those positions
  (:func:`covcomm.routing.solve_reference`, constraints c_i ≥ 1e-9 so that round-off of the
  solver does not read as a violation), or, where no routes can satisfy every robot, the
  least-shortfall routes — the smallest violation any routing could reach there;
- the step the robots were sent, δ = u Δt, with ``MOVED`` for a robot that was sent a non-zero
  command and ``STATIONARY`` for one that was not.

With ``[traffic] enabled`` the packets of a step that carries none move on the routes it is
scored with here (:mod:`covcomm.loop.traffic`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from covcomm.channel import Links, links
from covcomm.coverage import evaluate
from covcomm.geometry import safe_cells, voronoi
from covcomm.motion import MotionPlan, MotionStatus
from covcomm.network import AgentState, ControlStep
from covcomm.routing import (
    ReferenceStatus,
    RoutingResult,
    RoutingStatus,
    constraint,
    constraint_gradient,
    solve_reference,
)

if TYPE_CHECKING:
    from covcomm.scenario import Scenario

__all__ = ["REFERENCE_MARGIN", "SELF_SCORED", "Referee", "self_scored"]

#: The routing reference's constraints are c_i ≥ this (PIQP solves to 1e-10).
REFERENCE_MARGIN = 1e-9
_MOVED, _STATIONARY = int(MotionStatus.MOVED), int(MotionStatus.STATIONARY)
#: The testbed's own Algorithm-1 controllers (module and class name): their steps are their
#: own account. Exactly these classes; a subclass elsewhere is scored by the :class:`Referee`.
SELF_SCORED = frozenset(
    {
        "covcomm.loop.controller.PaperController",
        "covcomm.teams.guarded.GuardedController",
        "covcomm.comms.controller.MessageController",
        "covcomm.teams.lloyd.FilteredLloydController",
    }
)


def self_scored(controller: object) -> bool:
    """True for an instance of one of :data:`SELF_SCORED`."""
    cls = type(controller)
    return f"{cls.__module__}.{cls.__qualname__}" in SELF_SCORED


class Referee:
    """Scores control steps from what happened (module docstring).

    Parameters
    ----------
    scenario : Scenario
        The arena, density, sensing, channel, APs, ρ and routing weight w.
    """

    def __init__(self, scenario: Scenario) -> None:
        self.arena = scenario.arena()
        self.density = scenario.density()
        self.sensing = scenario.sensing()
        self.channel = scenario.channel()
        self.access_points = scenario.access_points()
        self.safety_margin_m = scenario.motion.safety_margin_m
        self.weight = scenario.routing.weight

    def score(
        self,
        positions: np.ndarray,
        steps: np.ndarray,
        targets: np.ndarray,
        planned: ControlStep | None = None,
    ) -> ControlStep:
        """The testbed's ControlStep of one step.

        Parameters
        ----------
        positions : (N, 2) m
            The true controlled points at t_k.
        steps : (N, 2) m
            What the robots were sent, u Δt.
        targets : (N, 2) m
            Where that command takes them.
        planned : ControlStep, optional
            The controller's own step: its routes are scored when its links are the links
            at ``positions``.
        """
        x = np.asarray(positions, dtype=float)
        n = x.shape[0]
        tess = voronoi(x, self.arena)
        safe = safe_cells(tess, self.arena, self.safety_margin_m)
        cov = evaluate(tess, self.density, self.sensing)
        lk = links(x, self.access_points, self.channel)
        routing = self._controller_routes(planned, lk, cov.rates)
        if routing is None:
            routing = self._reference_routes(lk, cov.rates)
        if np.isfinite(routing.T).all():
            grad_c = constraint_gradient(lk, routing.T) - cov.grad_rates
        else:
            grad_c = np.full((n, 2), np.nan)
        moving = np.einsum("ij,ij->i", steps, steps) > 0.0
        status = np.where(moving, _MOVED, _STATIONARY).astype(np.int8)
        state = AgentState.initial(n)
        state = AgentState(
            multipliers=routing.lam,
            curvature=state.curvature,
            last_gradient=state.last_gradient,
            last_position=state.last_position,
            moving=moving,
        )
        return ControlStep(
            tessellation=tess,
            safe=safe,
            coverage=cov,
            links=lk,
            routing=routing,
            grad_constraint=grad_c,
            plan=MotionPlan(steps=np.array(steps, dtype=float), status=status),
            targets=targets,
            state=state,
        )

    @staticmethod
    def _controller_routes(
        planned: ControlStep | None, lk: Links, rates: np.ndarray
    ) -> RoutingResult | None:
        """c_i of the controller's routes, when they are on the links at the true positions."""
        if planned is None or getattr(planned, "routing", None) is None:
            return None
        theirs = getattr(planned, "links", None)
        T = np.asarray(getattr(planned.routing, "T", np.empty(0)), dtype=float)
        if (
            theirs is None
            or T.shape != lk.src.shape
            or not np.array_equal(theirs.src, lk.src)
            or not np.array_equal(theirs.dst, lk.dst)
            or not np.isfinite(T).all()
        ):
            return None
        T = np.clip(T, 0.0, 1.0)
        c = constraint(lk, T, rates)
        lam = np.asarray(getattr(planned.routing, "lam", np.full(rates.shape, np.nan)), float)
        status = RoutingStatus.FEASIBLE if (c >= 0).all() else RoutingStatus.VIOLATED
        return RoutingResult(T=T, lam=lam, c=c, status=status, iterations=0)

    def _reference_routes(self, lk: Links, rates: np.ndarray) -> RoutingResult:
        ref = solve_reference(lk, rates, weight=self.weight, margin=REFERENCE_MARGIN)
        status = (
            RoutingStatus.FEASIBLE
            if ref.status is ReferenceStatus.OPTIMAL and (ref.c >= 0).all()
            else RoutingStatus.VIOLATED
        )
        return RoutingResult(T=ref.T, lam=ref.lam, c=ref.c, status=status, iterations=0)
