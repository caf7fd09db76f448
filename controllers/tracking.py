"""Point tracking for a differential drive: look-ahead mapping followed by wheel mixing.

The tracker turns a commanded velocity of the controlled point into saturated wheel speeds:
``u → (v, ω)`` by the look-ahead mapping (:mod:`controllers.lookahead`), then
``(v, ω) → (ω_L, ω_R)`` with curvature-preserving saturation (:mod:`controllers.wheels`).

With wheel limit ``ω_max`` the point can move at speed ``s`` in *every* direction only if

    s ≤ r ω_max / sqrt(1 + (b / 2d)²),

the bound :func:`max_isotropic_speed` returns: for ``u = s (cos φ, sin φ)`` relative to the
heading, ``r ω_{R,L} = s (cos φ ± (b/2d) sin φ)``, whose largest magnitude over ``φ`` is
``s sqrt(1 + (b/2d)²)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.lookahead import LookaheadMapping
from controllers.wheels import WheelMixer

__all__ = ["PointTracker", "max_isotropic_speed"]


def max_isotropic_speed(
    wheel_radius_m: float, max_wheel_speed_radps: float, axle_m: float, lookahead_m: float
) -> float:
    """Largest point speed reachable in every direction, ``r ω_max / sqrt(1 + (b/2d)²)``.

    Parameters
    ----------
    wheel_radius_m : float
        ``r`` > 0, m.
    max_wheel_speed_radps : float
        ``ω_max`` > 0, rad/s.
    axle_m : float
        Wheel separation ``b`` > 0, m.
    lookahead_m : float
        Look-ahead distance ``d`` > 0, m.

    Returns
    -------
    float, m/s

    Examples
    --------
    With ``b = 2d`` the bound is ``r ω_max / sqrt(2)``:

    >>> round(max_isotropic_speed(0.02, 40.0, 0.06, 0.03) * 2**0.5, 12)
    0.8
    """
    values = {
        "wheel_radius_m": wheel_radius_m,
        "max_wheel_speed_radps": max_wheel_speed_radps,
        "axle_m": axle_m,
        "lookahead_m": lookahead_m,
    }
    for name, x in values.items():
        if not (np.isfinite(x) and x > 0.0):
            raise ValueError(f"{name}={x} must be finite and > 0")
    ratio = axle_m / (2.0 * lookahead_m)
    return float(wheel_radius_m * max_wheel_speed_radps / np.sqrt(1.0 + ratio * ratio))


@dataclass(frozen=True, kw_only=True)
class PointTracker:
    """Commanded point velocities → saturated wheel speeds.

    Parameters
    ----------
    mapping : LookaheadMapping
        Look-ahead distance and optional reference feedback gain.
    mixer : WheelMixer
        Wheel radius, axle and wheel speed limit.

    Examples
    --------
    >>> tracker = PointTracker(
    ...     mapping=LookaheadMapping(distance_m=0.05),
    ...     mixer=WheelMixer(wheel_radius_m=0.05, axle_m=0.1, max_wheel_speed_radps=10.0),
    ... )
    >>> tracker(np.array([[0.1, 0.0]]), np.zeros(1)).tolist()
    [[2.0, 2.0]]
    """

    mapping: LookaheadMapping
    mixer: WheelMixer

    @property
    def max_isotropic_speed_mps(self) -> float:
        """Point speed reachable in every direction without saturating, m/s."""
        return max_isotropic_speed(
            self.mixer.wheel_radius_m,
            self.mixer.max_wheel_speed_radps,
            self.mixer.axle_m,
            self.mapping.distance_m,
        )

    def __call__(
        self,
        velocities: np.ndarray,
        headings: np.ndarray,
        *,
        points: np.ndarray | None = None,
        references: np.ndarray | None = None,
    ) -> np.ndarray:
        """Wheel speeds that move the controlled points with ``velocities``.

        Parameters
        ----------
        velocities : (N, 2) array, m/s
            Commanded point velocities ``u``.
        headings : (N,) array, rad
        points, references : (N, 2) arrays, m, optional
            Current and reference controlled points, used when the mapping has a
            feedback gain.

        Returns
        -------
        (N, 2) array, rad/s
            ``[left, right]``, each ``|ω| ≤ ω_max``.
        """
        v, omega = self.mapping(velocities, headings, points=points, references=references)
        return self.mixer(v, omega)
