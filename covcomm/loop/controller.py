"""The controller side of the loop: the :class:`Controller` protocol and the paper's controller.

A controller is called once per control step with the positions the robots measured and the
world's report of the previous interval, and returns a :class:`~covcomm.network.ControlStep`
whose ``plan.steps`` the loop sends as velocities ``δ / Δt`` (eq. 26) — or just the steps δ,
an (N, 2) array in m, for a controller that computes nothing else (it routes nothing). It keeps
whatever state its agents keep between steps. Team controllers are registered by name in
:mod:`covcomm.teams` (with a classmethod ``from_scenario(scenario, world)``); whatever a
controller returns, the testbed scores the step itself (:mod:`covcomm.loop.score`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from covcomm.loop.margins import MarginPolicy
from covcomm.motion import MotionOptions
from covcomm.network import AgentState, ControlStep, Network
from covcomm.routing import DualRouter

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World, WorldStepReport

__all__ = ["Controller", "PaperController", "build_network"]


@runtime_checkable
class Controller(Protocol):
    """Plans every robot's step from what it measured."""

    def reset(self, n_robots: int) -> None:
        """Forget every agent's state (a new run of ``n_robots``)."""
        ...

    def plan(
        self,
        positions: np.ndarray,
        *,
        previous: WorldStepReport | None,
        timings: dict[str, float] | None = None,
    ) -> ControlStep | np.ndarray:
        """The step at t_k: a ControlStep, or the steps δ, (N, 2) m.

        Parameters
        ----------
        positions : (N, 2) m
            The controlled points as measured at t_k.
        previous : WorldStepReport or None
            The world's report of the interval that ended at t_k (None at the first step).
        timings : dict, optional
            Filled with wall-clock seconds per phase.
        """
        ...


def build_network(scenario: Scenario) -> Network:
    """The team's controller (Algorithm 1) of a scenario."""
    m = scenario.motion
    return Network(
        arena=scenario.arena(),
        density=scenario.density(),
        sensing=scenario.sensing(),
        channel=scenario.channel(),
        access_points=scenario.access_points(),
        router=DualRouter(
            weight=scenario.routing.weight,
            rule=scenario.routing.step_rule,
            step_size=scenario.routing.step_size,
            iterations=scenario.routing.iterations_per_step,
            margin=scenario.routing.margin,
        ),
        motion=MotionOptions(
            trust_region_m=m.trust_region_m,
            safety_margin_m=m.safety_margin_m,
            ap_keepout_m=m.ap_keepout_m,
            protect_neighbours=m.protect_neighbours,
            recovery=m.recovery,
        ),
        hessian_min=m.hessian_min,
        hessian_max=m.hessian_max,
        resume_threshold=m.resume_threshold,
        move_tolerance=m.move_tolerance,
    )


class PaperController:
    """Algorithm 1 for the whole team, with its agents' state and the margin policies
    (:class:`~covcomm.loop.margins.MarginPolicy`: latency, braking and localisation margins,
    and planning from the positions predicted over the latency).

    Parameters
    ----------
    network : Network
        Geometry, coverage, routing and motion of every agent.
    braking_deceleration_mps2, latency_s, control_period_s, localization_margin_m,
    prediction_latency_s
        The margin policy's (:class:`~covcomm.loop.margins.MarginPolicy`).
    """

    def __init__(
        self,
        network: Network,
        *,
        braking_deceleration_mps2: float | None = None,
        latency_s: float = 0.0,
        control_period_s: float = 0.01,
        localization_margin_m: float = 0.0,
        prediction_latency_s: float = 0.0,
    ) -> None:
        self.network = network
        self.margins = MarginPolicy(
            braking_deceleration_mps2=braking_deceleration_mps2,
            latency_s=latency_s,
            control_period_s=control_period_s,
            localization_margin_m=localization_margin_m,
            prediction_latency_s=prediction_latency_s,
        )
        self.state: AgentState | None = None

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: World) -> Controller:
        """The scenario's controller and its margin policy
        (:meth:`~covcomm.loop.margins.MarginPolicy.from_scenario`): this class, or the
        message-passing :class:`~covcomm.comms.MessageController` when the scenario's
        messages are imperfect, robots fail or packets are simulated
        (:func:`covcomm.scenario.comms.comms_active`)."""
        from covcomm.scenario.comms import comms_active

        if comms_active(scenario):
            from covcomm.comms import MessageController

            return MessageController.from_scenario(scenario, world)
        c = cls(build_network(scenario))
        c.margins = MarginPolicy.from_scenario(scenario, world)
        return c

    def reset(self, n_robots: int) -> None:
        self.state = self.network.initial_state(n_robots)
        self.margins.reset()

    def plan(
        self,
        positions: np.ndarray,
        *,
        previous: WorldStepReport | None,
        timings: dict[str, float] | None = None,
    ) -> ControlStep:
        if self.state is None:
            raise RuntimeError("reset() the controller before plan()")
        n = self.state.multipliers.shape[0]
        out = self.network.step(
            self.margins.predict(positions),
            self.state,
            extra_margin_m=self.margins.extra(previous, n),
            timings=timings,
        )
        self.state = out.state
        self.margins.record(out.plan.steps)
        return out
