"""The team controller of a Robotarium submission: its margin policy and, for ``robust``, the
speed governor's κ calibrated on the Robotarium's own model.

``main.py`` builds the controller the mapped scenario's ``controller`` names from the copied
modules: Algorithm 1 for the team (:class:`~covcomm.loop.PaperController`, for ``paper`` and
``guarded``: their settings are the scenario's routing and motion keys), or the robust
controller around it (:class:`~covcomm.teams.robust.RobustController`: speed governor,
multiplier caps, feasibility restoration, hold). Both get the margin policy the testbed gives
them in the Robotarium's model (:func:`margin_parameters`).

**κ in the Robotarium.** The testbed's robust controller takes κ = 0 in a world that stops its
robots at once, and calibrates it on the MuJoCo robot otherwise
(:func:`covcomm.teams.robust.calibrated_kappa`); neither is the Robotarium. Its model sets the
wheel speeds at once, but its Euler step at 0.033 s moves the look-ahead point along a chord
that is longer than uΔt when a robot backs while it turns (:mod:`covcomm.sim.calibration`), so
commands ≤ α do not keep the point ≤ α there either (guarded-slow exported: 1.0125 α). At export
time :func:`robotarium_governor` runs the calibration's trials (a start from rest, a step turn
of every angle in [0, π], a stop) in that model with ``calibrated_kappa``'s two rounds, and
writes κ = 2M / (1 − M) and α_plan = α / (1 + κ) into ``submission.json``; the submission does
not calibrate (nor import the calibration).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from covcomm.teams.robust import RobustController, RobustOptions

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World

__all__ = [
    "CALIBRATED_ON",
    "RobotariumGovernor",
    "SubmissionRobustController",
    "controller_parameters",
    "margin_parameters",
    "robotarium_governor",
]

#: What the robust controller's κ was calibrated on, as ``submission.json`` states it.
CALIBRATED_ON = "the Robotarium's model (unicycle, Euler at 0.033 s, wheels clipped)"


@dataclasses.dataclass(frozen=True, kw_only=True)
class RobotariumGovernor:
    """The speed governor of a robust submission.

    Attributes
    ----------
    speed_mps : float
        α, the bound the point speed keeps, m/s.
    overshoot : float or None
        M, the largest relative point-speed overshoot measured in the Robotarium's model over
        both rounds and every calibration speed; None when ``RobustOptions.kappa`` was given.
    kappa : float
        κ = 2M / (1 − M) (the larger of the two rounds).
    """

    speed_mps: float
    overshoot: float | None
    kappa: float

    @property
    def plan_speed_mps(self) -> float:
        """α_plan = α / (1 + κ), m/s."""
        return self.speed_mps / (1.0 + self.kappa)


def robotarium_governor(
    scenario: Scenario, options: RobustOptions | None = None
) -> RobotariumGovernor:
    """κ of the robust controller's speed governor, calibrated on the Robotarium's model.

    The rounds of :func:`covcomm.teams.robust.calibrated_kappa`: the overshoot M at each of
    ``options.calibration_speeds`` × the planning speed (α first, then α / (1 + κ) of the first
    round), κ = 2M / (1 − M) of the largest M (capped at 1/2 as there), the larger κ kept.

    Parameters
    ----------
    scenario : Scenario
        A mapped scenario (its robot a Robotarium robot, its period 0.033 s).
    options : RobustOptions, optional
        Default ``RobustOptions()``; a given ``kappa`` is taken as it is.
    """
    from covcomm.sim.calibration import speed_overshoot
    from covcomm.teams.robust import kappa_from_overshoot

    options = options or RobustOptions()
    alpha = scenario.motion.speed_mps
    if options.kappa is not None:
        return RobotariumGovernor(speed_mps=alpha, overshoot=None, kappa=options.kappa)
    kappa, plan, largest = 0.0, alpha, 0.0
    for _ in range(2):
        m = max(
            speed_overshoot(scenario, f * plan, world="robotarium").kappa
            for f in options.calibration_speeds
        )
        largest = max(largest, m)
        kappa = max(kappa, kappa_from_overshoot(min(m, 0.5)))
        plan = alpha / (1.0 + kappa)
    return RobotariumGovernor(speed_mps=alpha, overshoot=largest, kappa=kappa)


def margin_parameters(scenario: Scenario) -> dict[str, Any]:
    """The keywords of :class:`~covcomm.loop.margins.MarginPolicy` the testbed's controllers
    get in the Robotarium's model (:meth:`~covcomm.loop.margins.MarginPolicy.from_scenario`
    with a world that sets speeds at once: no braking term)."""
    m, tau = scenario.motion, scenario.actuation.latency_s
    return {
        "braking_deceleration_mps2": None,
        "latency_s": tau if m.latency_margin else 0.0,
        "control_period_s": m.control_period_s,
        "localization_margin_m": m.localization_margin_sigmas * scenario.localization.noise_std_m,
        "prediction_latency_s": tau if m.predict_latency else 0.0,
    }


def controller_parameters(
    scenario: Scenario, governor: RobotariumGovernor | None = None
) -> dict[str, Any]:
    """The controller's part of ``submission.json``: ``controller``, ``margins`` and, for
    ``robust``, ``robust`` (κ, M, α, α_plan and the options ``main.py`` builds it with).

    Parameters
    ----------
    scenario : Scenario
        A mapped scenario.
    governor : RobotariumGovernor, optional
        For ``robust``: default :func:`robotarium_governor` of the scenario.
    """
    out: dict[str, Any] = {
        "controller": scenario.controller,
        "margins": margin_parameters(scenario),
    }
    if scenario.controller == "robust":
        g = governor or robotarium_governor(scenario)
        options = dataclasses.asdict(RobustOptions(kappa=g.kappa))
        out["robust"] = {
            "kappa": g.kappa,
            "overshoot": g.overshoot,
            "speed_mps": g.speed_mps,
            "plan_speed_mps": g.plan_speed_mps,
            "calibrated_on": CALIBRATED_ON,
            "options": {k: list(v) if isinstance(v, tuple) else v for k, v in options.items()},
        }
    return out


class SubmissionRobustController(RobustController):
    """The robust controller as a submission runs it, in any world: κ of
    :func:`robotarium_governor` (the Robotarium's model) instead of the world's. For reading a
    submission's verdict in the testbed's worlds:
    ``controller = "covcomm.export.robotarium_robust:SubmissionRobustController"``.
    """

    @classmethod
    def from_scenario(
        cls, scenario: Scenario, world: World, *, options: RobustOptions | None = None
    ) -> RobustController:
        """:meth:`RobustController.from_scenario` with ``options.kappa`` from the Robotarium's
        model."""
        options = options or RobustOptions()
        if options.kappa is None:
            kappa = robotarium_governor(scenario, options).kappa
            options = dataclasses.replace(options, kappa=kappa)
        return super().from_scenario(scenario, world, options=options)
