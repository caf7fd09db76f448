"""The testbed's packets for controllers whose steps carry none: :class:`ScoredTraffic`.

With ``[traffic] enabled`` the message-passing controller (:mod:`covcomm.comms.controller`)
moves the packets on the routes it chose. A controller that routes nothing (``lloyd``), a
filter that routes without messages (``lloyd-filtered``), a user's controller and a command
given to :meth:`~covcomm.loop.Simulation.step` report no traffic; for their steps the testbed
moves the packets itself, on the routes the step is scored with
(:attr:`~covcomm.loop.StepRecord.scored`): the controller's own routes where it has them, else
the routes of the testbed's routing reference (:mod:`covcomm.loop.score`) — the very routes
whose c_i (eq. 8) the run is charged for. So delivered data is measured the same way for every
controller, by the same queues (:class:`~covcomm.comms.traffic.PacketQueues`, the stream
``"traffic"``): generation at link_rate_hz · r_i, slots of T_ij, reception with R_ij (eq. 58)
at the scored positions.

Such a step has no messages: its :class:`~covcomm.comms.report.CommsReport` counts none sent
and none lost, every robot working and every AP up (no faults are simulated without the
message-passing controller), and ``believed_constraint`` is the scored c_i.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from covcomm import seeding
from covcomm.comms.report import CommsReport
from covcomm.comms.traffic import PacketQueues

if TYPE_CHECKING:
    from covcomm.network import ControlStep
    from covcomm.scenario import Scenario

__all__ = ["ScoredTraffic", "carries_traffic"]


def carries_traffic(step: ControlStep) -> bool:
    """True when ``step`` reports its own packets (``comms.traffic``)."""
    comms = getattr(step, "comms", None)
    return comms is not None and getattr(comms, "traffic", None) is not None


class ScoredTraffic:
    """Packets on the scored routes of steps that carry none (module docstring).

    Parameters
    ----------
    scenario : Scenario
        ``[traffic] link_rate_hz``, the control period and the seed.
    """

    def __init__(self, scenario: Scenario) -> None:
        dt = scenario.motion.control_period_s
        self.slots = int(round(scenario.traffic.link_rate_hz * dt))
        self.link_rate_hz = self.slots / dt
        self.seed = int(scenario.seed)
        self.n_aps = scenario.access_points().shape[0]
        self.queues: PacketQueues | None = None

    def reset(self, n_robots: int) -> None:
        """Empty queues for a new run of ``n_robots`` (the stream drawn from its start)."""
        self.queues = PacketQueues(
            n_robots,
            slots=self.slots,
            link_rate_hz=self.link_rate_hz,
            rng=seeding.rng(self.seed, "traffic"),
        )

    def advance(self, t_s: float, scored: ControlStep) -> ControlStep:
        """The control period [t, t + Δt] on ``scored``'s routes; ``scored`` with the report.

        Parameters
        ----------
        t_s : s
            t_k, the start of the period.
        scored : ControlStep
            The testbed's account of the step: rates r_i, links (with R_ij) and routes T_ij.
            Routes that are not finite carry nothing (a robot without them keeps its packets).

        Returns
        -------
        ControlStep
            ``scored`` with ``comms`` a :class:`CommsReport` whose ``traffic`` is the queues'
            report after the period.
        """
        if self.queues is None:
            raise RuntimeError("reset() the traffic before advance()")
        q = self.queues
        n, k = q.n, self.n_aps
        lk, T = scored.links, np.asarray(scored.routing.T, dtype=float)
        share = np.clip(np.nan_to_num(T, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0)
        q.advance(
            t_s,
            rates=scored.coverage.rates,
            src=lk.src,
            dst=lk.dst,
            share=share,
            success=lk.reliability,
            silent=np.zeros(n, dtype=bool),
        )
        none = np.zeros((n, n + k), dtype=np.int64)
        report = CommsReport(
            fast=True,
            failed=np.zeros(n, dtype=np.int8),
            dead_aps=np.zeros(k, dtype=bool),
            heard=np.ones((n, n), dtype=bool),
            sent=none,
            lost=none,
            believed_constraint=np.asarray(scored.routing.c, dtype=float),
            route_src=lk.src,
            route_dst=lk.dst,
            route_share=share,
            traffic=q.report(),
        )
        return dataclasses.replace(scored, comms=report)
