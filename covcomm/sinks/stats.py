"""The run's statistics, accumulated step by step (nothing grows with the run length).

:class:`StatsSink` folds every controller step into the summary's ``coverage``,
``communication``, ``stationary_fraction``, ``safety``, ``speed``, ``tracking`` and ``solver``
sections; the world's monitors (contacts, speed maxima over every physics step) are read when
the run ends. With the message-passing controller (imperfect messages, faults or packet
traffic) it also folds its :class:`~covcomm.sinks.comms.CommsSink` into the summary:
``comms``, ``faults`` and ``traffic``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from covcomm.motion import MotionStatus
from covcomm.scenario.comms import comms_active
from covcomm.sinks.comms import CommsSink

if TYPE_CHECKING:
    from covcomm.loop import RunStatus, Simulation, StepRecord
    from covcomm.sim.world import MonitorSummary

__all__ = ["StatsSink"]

#: Motion statuses as plain ints (enum attribute access is slow in the per-step loop).
_INFEASIBLE, _FAILED, _RECOVERY = (
    int(MotionStatus.INFEASIBLE),
    int(MotionStatus.FAILED),
    int(MotionStatus.RECOVERY),
)
_N_STATUS = max(int(v) for v in MotionStatus) + 1
_CONTACT_KINDS = ("robot_robot", "robot_wall", "robot_ap")


def _finite(v: float | None) -> float | None:
    return None if (v is None or not math.isfinite(v)) else float(v)


class StatsSink:
    """Summary statistics of the controller steps of a run."""

    name = "stats"

    def start(self, sim: Simulation) -> None:
        n = sim.n_robots
        self.n, self.dt, self.phi_mass = n, sim.control_period_s, sim.phi_mass
        self.steps = 0
        self.coverage_initial = math.nan
        self.coverage_final = math.nan
        self.coverage_prev = math.nan
        self.min_coverage_increment = math.inf
        self.min_coverage_increment_feasible = math.inf
        self._feasible_prev = False
        self.min_constraint = math.inf
        self.first_feasible_step: int | None = None
        self.max_violation = 0.0
        self.max_violation_after = 0.0
        self.transient_steps = sim.steps_for(sim.scenario.verdict.transient_s)
        self.max_violation_after_transient = 0.0
        #: Steps whose c could not be computed (the routing reference failed): their
        #: violation is unknown, and the verdict's bound cannot be said to hold over them.
        self.unscored_steps = 0
        self.unscored_after_transient = 0
        self.violation_robot_steps = 0
        self.stationary = np.zeros(n, dtype=np.int64)
        self.switches = np.zeros(n, dtype=np.int64)
        self.prev_moving: np.ndarray | None = None
        self.qp_infeasible = 0
        self.qp_failures = 0
        self.recoveries = 0
        self.stuck_run = np.zeros(n, dtype=np.int64)
        self.max_stuck_steps = np.zeros(n, dtype=np.int64)
        self.outside_steps = np.zeros(n, dtype=np.int64)
        self.max_step = 0.0
        self.max_tracking = 0.0
        self.min_point_separation = math.inf
        self.min_body_gap = math.inf
        self.comms: CommsSink | None = CommsSink() if comms_active(sim.scenario) else None
        if self.comms is not None:
            self.comms.start(sim)

    def on_step(self, record: StepRecord) -> None:
        out = record.scored
        if out is None:
            return
        report = record.world
        k = self.steps
        h = out.coverage.coverage
        c = out.routing.c
        if k == 0:
            self.coverage_initial = h
        else:
            inc = h - self.coverage_prev
            self.min_coverage_increment = min(self.min_coverage_increment, inc)
            if self._feasible_prev:
                self.min_coverage_increment_feasible = min(
                    self.min_coverage_increment_feasible, inc
                )
        self.coverage_prev = self.coverage_final = h
        c_min = float(c.min())  # NaN if any c_i is NaN; then "all feasible" is false
        if not np.isfinite(c_min):
            self.unscored_steps += 1
            self.unscored_after_transient += int(k >= self.transient_steps)
        feasible = c_min >= 0.0
        self._feasible_prev = feasible
        self.min_constraint = min(self.min_constraint, c_min)
        viol = max(0.0, -c_min)
        self.max_violation = max(self.max_violation, viol)
        if self.first_feasible_step is None and feasible:
            self.first_feasible_step = k
        if self.first_feasible_step is not None:
            self.max_violation_after = max(self.max_violation_after, viol)
        if k >= self.transient_steps:
            self.max_violation_after_transient = max(self.max_violation_after_transient, viol)
        if not c_min >= 0.0:  # some c_i < 0 (or NaN)
            self.violation_robot_steps += int(np.count_nonzero(c < 0))
        moving = out.plan.moving
        self.stationary += ~moving
        if self.prev_moving is not None:
            self.switches += moving != self.prev_moving
        self.prev_moving = moving
        status = out.plan.status
        counts = np.bincount(status, minlength=_N_STATUS)
        self.qp_infeasible += int(counts[_INFEASIBLE])
        self.qp_failures += int(counts[_FAILED])
        self.recoveries += int(counts[_RECOVERY])
        if counts[_INFEASIBLE] or counts[_FAILED]:
            stuck = (status == _INFEASIBLE) | (status == _FAILED)
            self.stuck_run = np.where(stuck, self.stuck_run + 1, 0)
            np.maximum(self.max_stuck_steps, self.stuck_run, out=self.max_stuck_steps)
        else:  # nobody stuck: every run ends (the maxima stand)
            self.stuck_run[:] = 0
        self.outside_steps += record.outside_safe
        steps = out.plan.steps
        # max ‖δ_i‖ as sqrt of the largest squared norm: the same number (sqrt is monotone).
        self.max_step = max(
            self.max_step, float(np.sqrt(np.einsum("ij,ij->i", steps, steps).max()))
        )
        self.max_tracking = max(self.max_tracking, float(record.tracking_error.max()))
        self.min_point_separation = min(self.min_point_separation, report.min_point_separation_m)
        self.min_body_gap = min(self.min_body_gap, report.min_body_gap_m)
        self.steps += 1
        if self.comms is not None:
            self.comms.on_step(record)

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        out = self.fragment(sim, sim.world.monitors if self.steps else None)
        if self.comms is not None:
            out.update(self.comms.finish(sim, status))
        return out

    def fragment(self, sim: Simulation, mon: MonitorSummary | None) -> dict[str, Any]:
        """The summary sections, from the steps so far and the world's monitors."""
        dt = self.dt
        sim_time = self.steps * dt
        contacts = {k: 0 for k in _CONTACT_KINDS}
        onsets = {k: 0 for k in _CONTACT_KINDS}
        max_pen = {k: 0.0 for k in _CONTACT_KINDS}
        max_point_speed = max_body_speed = math.nan
        if mon is not None:
            for kind, count in mon.contact_events.items():
                contacts[str(kind)] = int(count)
            for kind, count in mon.contact_onsets.items():
                onsets[str(kind)] = int(count)
            for kind, pen in mon.max_penetration_m.items():
                max_pen[str(kind)] = float(pen)
            max_point_speed = float(np.max(mon.max_point_speed))
            max_body_speed = float(np.max(mon.max_body_speed))
        steps = max(self.steps, 1)
        motion = sim.scenario.motion
        rules = getattr(sim.world, "rules", None) if mon is not None else None
        first = self.first_feasible_step
        return {
            "steps": self.steps,
            "sim_time_s": sim_time,
            "coverage": {
                "initial": _finite(self.coverage_initial),
                "final": _finite(self.coverage_final),
                "phi_mass": self.phi_mass,
                "final_ratio": _finite(self.coverage_final / self.phi_mass),
                "min_increment": _finite(self.min_coverage_increment),
                "min_increment_while_feasible": _finite(self.min_coverage_increment_feasible),
            },
            "communication": {
                "min_constraint": _finite(self.min_constraint),
                "max_violation": self.max_violation,
                "max_violation_after_feasible": None if first is None else self.max_violation_after,
                "transient_s": sim.scenario.verdict.transient_s,
                "max_violation_after_transient": (
                    None
                    if self.steps <= self.transient_steps
                    else self.max_violation_after_transient
                ),
                "first_feasible_s": None if first is None else first * dt,
                "violation_time_fraction": self.violation_robot_steps / (steps * self.n),
                "unscored_steps": self.unscored_steps,
                "unscored_steps_after_transient": self.unscored_after_transient,
            },
            "stationary_fraction": (self.stationary / steps).tolist(),
            "mean_stationary_fraction": float(np.mean(self.stationary / steps)),
            "chatter_switches_per_s": float(np.mean(self.switches) / max(sim_time, dt)),
            "safety": {
                "contacts": contacts,
                "contact_onsets": onsets,
                "max_penetration_m": max_pen,
                "min_point_separation_m": _finite(self.min_point_separation),
                "two_rho_m": 2 * motion.safety_margin_m,
                "min_body_gap_m": _finite(self.min_body_gap),
                "time_outside_safe_robot_s": float(self.outside_steps.sum() * dt),
                "robots_outside_safe": int(np.count_nonzero(self.outside_steps)),
                **({"robotarium": dict(rules)} if isinstance(rules, dict) else {}),
            },
            "speed": {
                "alpha_mps": motion.speed_mps,
                "max_point_speed_mps": _finite(max_point_speed),
                "max_body_speed_mps": _finite(max_body_speed),
                "max_step_m": self.max_step,
                "trust_region_m": motion.trust_region_m,
            },
            "tracking": {"max_error_m": self.max_tracking},
            "solver": {
                "qp_failures": self.qp_failures,
                "qp_infeasible": self.qp_infeasible,
                "recovery_steps": self.recoveries,
                "max_stuck_s": float(self.max_stuck_steps.max() * dt),
                "robots_stuck_over_0p5s": int(np.count_nonzero(self.max_stuck_steps * dt > 0.5)),
            },
        }
