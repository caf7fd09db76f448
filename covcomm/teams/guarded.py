"""``guarded``: Algorithm 1 with the remedies of the guarded-* built-ins, as one controller.

The remedies (:data:`covcomm.scenario.builtin.GUARDED_REMEDIES`, beyond the paper): a routing
margin, five primal–dual iterations per step, protection of the neighbours' linearised
constraints, recovery of robots found outside their safe set, the braking margin, and the
latency, localisation and friction margins. ``controller = "guarded"`` on ``paper-fast`` runs
exactly ``guarded-fast`` (the same time series bit for bit).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from covcomm.loop.controller import Controller, PaperController
from covcomm.scenario.builtin import GUARDED_REMEDIES, with_overrides
from covcomm.teams import register

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World

__all__ = ["GuardedController", "guarded_scenario"]


def guarded_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` with the guarded remedies' routing and motion settings."""
    return with_overrides(scenario, GUARDED_REMEDIES)


@register("guarded")
class GuardedController(PaperController):
    """Algorithm 1 with the guarded remedies (see the module)."""

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: World) -> Controller:
        """The paper's controller of :func:`guarded_scenario` (message-passing when the
        scenario's communication calls for it)."""
        return super().from_scenario(guarded_scenario(scenario), world)
