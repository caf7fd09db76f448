"""The summary of the robots' messages, faults and data traffic: ``comms``, ``faults`` and
``traffic`` (:class:`CommsSink`), from the :class:`~covcomm.comms.report.CommsReport` of every
control step of the message-passing controller.

``traffic`` (when ``[traffic] enabled``) is the check of what the routing constraint (eq. 8)
promises: ``generated``, ``delivered``, ``lost`` and ``queued`` packets (generated = delivered
+ queued + lost, exactly), ``delivered_fraction`` = delivered / generated, ``max_queue`` (the
longest queue of any robot at the end of a control period), ``mean_delay_s`` (generation to
delivery, over delivered packets), ``max_backlog`` (most packets queued in the team at once),
and per robot of origin ``robot_delivered_fraction``, ``robot_mean_delay_s``,
``robot_max_queue``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from covcomm.loop import RunStatus, Simulation, StepRecord

__all__ = ["CommsSink"]


def _ratio(a: float, b: float) -> float | None:
    return float(a / b) if b > 0 else None


class CommsSink:
    """Folds every step's ``control.comms`` into the summary (steps without it are skipped)."""

    name = "comms"

    def start(self, sim: Simulation) -> None:
        s = sim.scenario
        self.scenario = s
        self.dt = sim.control_period_s
        self.steps = 0
        self.fast_steps = 0
        self.sent = 0
        self.lost = 0
        self.beacons_lost = 0
        self.beacons_sent = 0
        self.max_backlog = 0
        self.last = None
        # Per silent robot: who still heard it when it failed, and when the last of them
        # stopped counting it.
        self.hearers: dict[int, np.ndarray] = {}
        self.failed_at: dict[int, float] = {}
        self.excluded_at: dict[int, float] = {}

    def on_step(self, record: StepRecord) -> None:
        out = record.scored
        rep = None if out is None else out.comms
        if rep is None:
            return
        n = rep.heard.shape[0]
        self.steps += 1
        self.fast_steps += rep.fast
        self.sent += int(rep.sent[:, :n].sum())
        self.lost += int(rep.lost[:, :n].sum())
        self.beacons_sent += int(rep.sent[:, n:].sum())
        self.beacons_lost += int(rep.lost[:, n:].sum())
        for s in np.flatnonzero(rep.failed == 2).tolist():
            heard = rep.heard[:, s].copy()
            heard[s] = False
            if s not in self.hearers:
                self.hearers[s], self.failed_at[s] = heard, record.t_s
            elif s not in self.excluded_at and not (heard & self.hearers[s]).any():
                self.excluded_at[s] = record.t_s
        if rep.traffic is not None:
            self.max_backlog = max(self.max_backlog, int(rep.traffic.queues.sum()))
        self.last = rep

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        c = self.scenario.comms
        out: dict[str, Any] = {
            "comms": {
                "loss": c.loss,
                "loss_probability": c.loss_probability,
                "delay_steps": c.delay_steps,
                "update_period_s": c.update_period_s,
                "stale_after_s": c.stale_after_s,
                "messages_sent": self.sent,
                "messages_lost": self.lost,
                "lost_fraction": _ratio(self.lost, self.sent),
                "beacons_sent": self.beacons_sent,
                "beacons_lost": self.beacons_lost,
                "fast_step_fraction": _ratio(self.fast_steps, self.steps),
            },
            "faults": {
                **self.scenario.faults.schedule().summary(),
                # When the last robot that still heard a silent robot at its failure stopped
                # counting it (and that time after the failure); absent: never, in the run.
                "silent_excluded_s": {str(k): v for k, v in self.excluded_at.items()},
                "silent_detection_s": {
                    str(k): v - self.failed_at[k] for k, v in self.excluded_at.items()
                },
            },
        }
        if self.scenario.traffic.enabled:
            out["traffic"] = self._traffic()
        return out

    def _traffic(self) -> dict[str, Any]:
        tr = None if self.last is None else self.last.traffic
        if tr is None:
            return {
                "generated": 0,
                "delivered": 0,
                "lost": 0,
                "queued": 0,
                "delivered_fraction": None,
                "max_queue": 0,
                "mean_delay_s": None,
                "max_backlog": 0,
                "link_rate_hz": self.scenario.traffic.link_rate_hz,
                "robot_delivered_fraction": [],
                "robot_mean_delay_s": [],
                "robot_max_queue": [],
            }
        gen, dlv = int(tr.generated.sum()), int(tr.delivered.sum())
        per_delay = [
            float(d / k) if k else None for d, k in zip(tr.delay_sum_s, tr.delivered, strict=True)
        ]
        per_frac = [
            float(d / g) if g else None for d, g in zip(tr.delivered, tr.generated, strict=True)
        ]
        mean_delay = float(tr.delay_sum_s.sum() / dlv) if dlv else None
        return {
            "generated": gen,
            "delivered": dlv,
            "lost": int(tr.lost.sum()),
            "queued": int(tr.queues.sum()),
            "delivered_fraction": _ratio(dlv, gen),
            "max_queue": int(tr.max_queue.max(initial=0)),
            "mean_delay_s": None
            if mean_delay is None or not math.isfinite(mean_delay)
            else mean_delay,
            "max_backlog": self.max_backlog,
            "link_rate_hz": self.scenario.traffic.link_rate_hz,
            "robot_delivered_fraction": per_frac,
            "robot_mean_delay_s": per_delay,
            "robot_max_queue": tr.max_queue.tolist(),
        }
