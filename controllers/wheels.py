"""Differential-drive wheel mixing with curvature-preserving saturation.

A differential drive with wheel radius ``r`` and wheel separation (axle) ``b`` moving with
forward speed ``v`` and yaw rate ``ω`` turns its wheels at

    ω_L = (v − ω b / 2) / r,        ω_R = (v + ω b / 2) / r.

When either wheel would exceed the limit ``ω_max``, both wheels of that robot are scaled by
the same factor, so the ratio ``ω_L / ω_R`` — the path curvature — is kept and only the speed
along the path drops. For the look-ahead point this keeps the direction of ``ṗ``.

Wheel speeds are ``(N, 2)`` arrays, columns ``[left, right]``, rad/s, positive rolling forward.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WheelMixer", "saturate_wheels", "unicycle_to_wheels", "wheels_to_unicycle"]


def _positive(name: str, x: float) -> float:
    x = float(x)
    if not (np.isfinite(x) and x > 0.0):
        raise ValueError(f"{name}={x} must be finite and > 0")
    return x


def _speeds(v: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(v, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if v.ndim != 1 or omega.shape != v.shape:
        raise ValueError(f"v and omega must both be (N,), got shapes {v.shape} and {omega.shape}")
    return v, omega


def _wheel_array(wheel_speeds: np.ndarray) -> np.ndarray:
    w = np.asarray(wheel_speeds, dtype=float)
    if w.ndim != 2 or w.shape[1] != 2:
        raise ValueError(f"wheel_speeds must be (N, 2) [left, right], got shape {w.shape}")
    return w


def unicycle_to_wheels(
    v: np.ndarray, omega: np.ndarray, wheel_radius_m: float, axle_m: float
) -> np.ndarray:
    """Wheel speeds ``ω_{L,R} = (v ∓ ω b/2) / r``, unsaturated.

    Parameters
    ----------
    v : (N,) array, m/s
        Forward speed of the axle centre.
    omega : (N,) array, rad/s
        Yaw rate.
    wheel_radius_m : float
        ``r`` > 0, m.
    axle_m : float
        Wheel separation ``b`` > 0, m.

    Returns
    -------
    (N, 2) array, rad/s
        ``[left, right]``.

    Examples
    --------
    >>> unicycle_to_wheels(np.array([0.1]), np.array([0.0]), 0.05, 0.1).tolist()
    [[2.0, 2.0]]
    >>> unicycle_to_wheels(np.array([0.0]), np.array([1.0]), 0.05, 0.1).tolist()
    [[-1.0, 1.0]]
    """
    v, omega = _speeds(v, omega)
    r = _positive("wheel_radius_m", wheel_radius_m)
    return _mix(v, omega, r, 0.5 * _positive("axle_m", axle_m))


def _mix(v: np.ndarray, omega: np.ndarray, r: float, half_b: float) -> np.ndarray:
    """Kernel of :func:`unicycle_to_wheels` on checked inputs."""
    out = np.empty((v.shape[0], 2))
    turn = omega * half_b
    np.subtract(v, turn, out=out[:, 0])
    np.add(v, turn, out=out[:, 1])
    out /= r
    return out


def wheels_to_unicycle(
    wheel_speeds: np.ndarray, wheel_radius_m: float, axle_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Forward speed and yaw rate from wheel speeds, the inverse of :func:`unicycle_to_wheels`.

    Parameters
    ----------
    wheel_speeds : (N, 2) array, rad/s
        ``[left, right]``.
    wheel_radius_m : float
        ``r`` > 0, m.
    axle_m : float
        Wheel separation ``b`` > 0, m.

    Returns
    -------
    v : (N,) array, m/s
        ``r (ω_L + ω_R) / 2``.
    omega : (N,) array, rad/s
        ``r (ω_R − ω_L) / b``.
    """
    w = _wheel_array(wheel_speeds)
    r = _positive("wheel_radius_m", wheel_radius_m)
    b = _positive("axle_m", axle_m)
    return 0.5 * r * (w[:, 0] + w[:, 1]), r * (w[:, 1] - w[:, 0]) / b


def saturate_wheels(wheel_speeds: np.ndarray, max_wheel_speed_radps: float) -> np.ndarray:
    """Scale both wheels of each robot so neither exceeds ``ω_max``.

    Robots within the limit are unchanged; the others are divided by
    ``max(|ω_L|, |ω_R|) / ω_max``, which keeps ``ω_L / ω_R``.

    Parameters
    ----------
    wheel_speeds : (N, 2) array, rad/s
        ``[left, right]``.
    max_wheel_speed_radps : float
        ``ω_max`` > 0, rad/s.

    Returns
    -------
    (N, 2) array, rad/s
        A new array; the input is not modified.

    Examples
    --------
    >>> saturate_wheels(np.array([[20.0, 40.0], [1.0, -2.0]]), 10.0).tolist()
    [[5.0, 10.0], [1.0, -2.0]]
    """
    w = _wheel_array(wheel_speeds)
    return _saturate(w.copy(), _positive("max_wheel_speed_radps", max_wheel_speed_radps))


def _saturate(w: np.ndarray, w_max: float) -> np.ndarray:
    """Kernel of :func:`saturate_wheels`; scales ``w`` in place and returns it."""
    peak = np.abs(w).max(axis=1)
    if peak.size and peak.max() > w_max:
        w /= np.maximum(peak / w_max, 1.0)[:, None]
    return w


@dataclass(frozen=True, kw_only=True)
class WheelMixer:
    """Unicycle → saturated wheel speeds for one robot type.

    Parameters
    ----------
    wheel_radius_m : float
        ``r`` > 0, m.
    axle_m : float
        Wheel separation ``b`` > 0, m.
    max_wheel_speed_radps : float
        ``ω_max`` > 0, rad/s.

    Examples
    --------
    >>> mixer = WheelMixer(wheel_radius_m=0.05, axle_m=0.1, max_wheel_speed_radps=10.0)
    >>> mixer(np.array([1.0]), np.array([0.0])).tolist()
    [[10.0, 10.0]]
    >>> round(mixer.max_forward_speed_mps, 12)
    0.5
    """

    wheel_radius_m: float
    axle_m: float
    max_wheel_speed_radps: float

    def __post_init__(self) -> None:
        _positive("wheel_radius_m", self.wheel_radius_m)
        _positive("axle_m", self.axle_m)
        _positive("max_wheel_speed_radps", self.max_wheel_speed_radps)

    @property
    def max_forward_speed_mps(self) -> float:
        """Top straight-line speed ``r ω_max``, m/s."""
        return float(self.wheel_radius_m * self.max_wheel_speed_radps)

    def __call__(self, v: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Saturated wheel speeds.

        Parameters
        ----------
        v : (N,) array, m/s
        omega : (N,) array, rad/s

        Returns
        -------
        (N, 2) array, rad/s
            ``[left, right]``, each ``|ω| ≤ ω_max``.
        """
        v, omega = _speeds(v, omega)
        raw = _mix(v, omega, self.wheel_radius_m, 0.5 * self.axle_m)
        return _saturate(raw, self.max_wheel_speed_radps)
