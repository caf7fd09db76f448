"""The margin and prediction policy of a controller: :class:`MarginPolicy`.

Every robot's safety margin and AP keep-out grow by ``extra_i`` (zero when no policy is on, and
then no extra margin is passed at all):

    extra_i = τ v_i + v_i² / 2a + τ_b v_i + m_loc,

the distance covered before a new command takes effect (latency τ), the braking distance
(deceleration a, and a braking lag τ_b for a robot whose measured stops are longer than
v² / 2a: :func:`covcomm.sim.calibration.stopping_distance`) and a fixed localisation margin.
v_i is the point speed at t_k (from the previous interval's report); with a latency, the larger
of it and the speeds of the commands still in flight (the last ⌈τ/Δt⌉ of the controller's commands).

With a prediction latency τ_p, Algorithm 1 runs on the positions each robot predicts for the
moment its new command takes effect: its measured position plus the steps of its own commands
in flight, ``x̂_i = x_i + Σ_{j=1..q} δ_i(t_{k−j}) + (r/Δt) δ_i(t_{k−q−1})`` with τ_p = q Δt + r
(each robot knows its own commands; its neighbours get its prediction).

Both controllers of the loop use it: :class:`~covcomm.loop.PaperController` and
:class:`~covcomm.comms.MessageController`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World, WorldStepReport

__all__ = ["MarginPolicy"]


class MarginPolicy:
    """What a controller adds to its margins, and the positions it plans from.

    Parameters
    ----------
    braking_deceleration_mps2 : float or None
        a > 0 for the braking term; None: no braking term.
    latency_s : float, s
        τ >= 0 for the latency term; 0: none.
    control_period_s : float, s
        Δt (needed with a latency: the commands' speeds are their steps / Δt).
    localization_margin_m : float, m
        m_loc >= 0.
    prediction_latency_s : float, s
        τ_p >= 0; 0: plan from the measured positions.
    braking_lag_s : float, s
        τ_b >= 0 of the braking term (only with a braking deceleration); default 0.
    """

    def __init__(
        self,
        *,
        braking_deceleration_mps2: float | None = None,
        latency_s: float = 0.0,
        control_period_s: float = 0.01,
        localization_margin_m: float = 0.0,
        prediction_latency_s: float = 0.0,
        braking_lag_s: float = 0.0,
    ) -> None:
        if braking_deceleration_mps2 is not None and not braking_deceleration_mps2 > 0:
            raise ValueError(
                f"braking_deceleration_mps2={braking_deceleration_mps2} must be > 0 or None"
            )
        margins = (
            ("latency_s", latency_s),
            ("localization_margin_m", localization_margin_m),
            ("prediction_latency_s", prediction_latency_s),
            ("braking_lag_s", braking_lag_s),
        )
        for name, value in margins:
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name}={value} must be finite and >= 0")
        if not (np.isfinite(control_period_s) and control_period_s > 0):
            raise ValueError(f"control_period_s={control_period_s} must be finite and > 0")
        self.braking_deceleration_mps2 = braking_deceleration_mps2
        self.latency_s = float(latency_s)
        self.control_period_s = float(control_period_s)
        self.localization_margin_m = float(localization_margin_m)
        self.braking_lag_s = float(braking_lag_s)
        self._in_flight = max(1, int(np.ceil(self.latency_s / self.control_period_s - 1e-9)))
        ratio = float(prediction_latency_s) / self.control_period_s
        whole = int(np.floor(ratio + 1e-9))
        #: Weights of the last commands' steps in the prediction, newest first.
        self.prediction_weights = [1.0] * whole + ([ratio - whole] if ratio - whole > 1e-9 else [])
        self.reset()

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: World) -> MarginPolicy:
        """The scenario's policy. Braking margins (``motion.braking_margin``) use the world's
        braking capability (none in a world that stops robots at once), with
        ``motion.braking_friction_limited`` the smaller of it and the world's friction limit
        (``friction_deceleration_mps2``) whatever the world was built with — a controller's
        remedies set the flag on its own copy of the scenario; latency margins
        (``motion.latency_margin``) ``actuation.latency_s``; the localisation margin is
        ``motion.localization_margin_sigmas · localization.noise_std_m``; the prediction
        (``motion.predict_latency``) ``actuation.latency_s``."""
        m, tau = scenario.motion, scenario.actuation.latency_s
        decel = world.braking_deceleration_mps2 if m.braking_margin else None
        friction = getattr(world, "friction_deceleration_mps2", None)
        if decel is not None and m.braking_friction_limited and friction is not None:
            decel = min(decel, float(friction))
        return cls(
            braking_deceleration_mps2=decel,
            latency_s=tau if m.latency_margin else 0.0,
            control_period_s=m.control_period_s,
            localization_margin_m=m.localization_margin_sigmas * scenario.localization.noise_std_m,
            prediction_latency_s=tau if m.predict_latency else 0.0,
        )

    def reset(self) -> None:
        """Forget the commands in flight (a new run)."""
        self._recent: list[np.ndarray] = []  # speeds of the last commands, newest last
        self._steps: list[np.ndarray] = []  # the last commands' steps, newest last

    @property
    def commands_in_flight(self) -> int:
        """How many of the last commands' speeds the latency term holds now."""
        return len(self._recent)

    def predict(self, positions: np.ndarray) -> np.ndarray:
        """x̂ (N, 2) m: the measured ``positions`` themselves without a prediction latency."""
        weights = self.prediction_weights
        if not weights:
            return positions
        out = np.array(positions, dtype=float)
        for w, step in zip(weights, reversed(self._steps), strict=False):
            out += w * step
        return out

    def record(self, steps: np.ndarray) -> None:
        """Note the command just planned, (N, 2) m per step."""
        if self.prediction_weights:
            self._steps.append(steps)
            del self._steps[: -len(self.prediction_weights)]
        if self.latency_s > 0:
            speed = np.sqrt(np.einsum("ij,ij->i", steps, steps)) / self.control_period_s
            self._recent.append(speed)
            del self._recent[: -self._in_flight]

    def amend(self, steps: np.ndarray) -> None:
        """Replace the command :meth:`record` noted last by the one actually sent, (N, 2) m
        (for a controller that changes the planned steps afterwards); nothing without a
        prediction or latency term."""
        if self.prediction_weights and self._steps:
            self._steps[-1] = steps
        if self.latency_s > 0 and self._recent:
            self._recent[-1] = np.sqrt(np.einsum("ij,ij->i", steps, steps)) / self.control_period_s

    def extra(self, previous: WorldStepReport | None, n_robots: int) -> np.ndarray | None:
        """extra_i of the module docstring, (N,) m, or None when no policy is on."""
        decel, tau = self.braking_deceleration_mps2, self.latency_s
        if decel is None and tau == 0 and self.localization_margin_m == 0:
            return None
        extra = None
        if previous is not None:
            v = previous.point_speed
            if tau > 0 and self._recent:
                v = np.maximum(v, np.max(self._recent, axis=0))
            if decel is not None:
                extra = v**2 / (2.0 * decel)
                if self.braking_lag_s > 0:
                    extra = extra + self.braking_lag_s * v
            if tau > 0:
                extra = tau * v if extra is None else extra + tau * v
        if self.localization_margin_m > 0:
            m = self.localization_margin_m
            extra = np.full(n_robots, m) if extra is None else extra + m
        return extra
