"""Look-ahead (near-identity) mapping between a unicycle and a point ahead of its axle.

A unicycle at centre ``c`` with heading ``θ`` has the controlled point

    p = c + d (cos θ, sin θ),

``d > 0`` ahead of the axle. With forward speed ``v`` and yaw rate ``ω``,
``ṗ = v e + d ω e⊥`` where ``e = (cos θ, sin θ)`` and ``e⊥ = (−sin θ, cos θ)``, so the point
follows any planar velocity ``u`` exactly with

    v = cos θ uₓ + sin θ u_y,        ω = (−sin θ uₓ + cos θ u_y) / d.

This turns the paper's single integrator ``ẋ_i = u_i`` (eq. 1) into wheel commands; the
controlled point *is* the robot position the coverage algorithm sees. Optionally a proportional
term pulls ``p`` back to a reference point: ``u + K (p_ref − p)``.

All arrays are stacked over robots, robot index first: velocities and points ``(N, 2)``,
headings and speeds ``(N,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "LookaheadMapping",
    "centre_from_point",
    "lookahead_point",
    "point_velocity_to_unicycle",
    "unicycle_to_point_velocity",
]


def _planar(name: str, a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must be (N, 2), got shape {a.shape}")
    return a


def _per_robot(name: str, a: np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must be ({n},) to match the other inputs, got shape {a.shape}")
    return a


def _positive(name: str, x: float) -> float:
    x = float(x)
    if not (np.isfinite(x) and x > 0.0):
        raise ValueError(f"{name}={x} must be finite and > 0")
    return x


def lookahead_point(centres: np.ndarray, headings: np.ndarray, distance_m: float) -> np.ndarray:
    """Controlled points ``p = c + d (cos θ, sin θ)``.

    Parameters
    ----------
    centres : (N, 2) array, m
        Axle centres ``c``.
    headings : (N,) array, rad
        Headings ``θ``.
    distance_m : float
        Look-ahead distance ``d`` > 0, m.

    Returns
    -------
    (N, 2) array, m

    Examples
    --------
    >>> lookahead_point(np.array([[1.0, 2.0]]), np.array([np.pi / 2]), 0.5).round(12).tolist()
    [[1.0, 2.5]]
    """
    c = _planar("centres", centres)
    th = _per_robot("headings", headings, c.shape[0])
    d = _positive("distance_m", distance_m)
    return c + d * np.column_stack([np.cos(th), np.sin(th)])


def centre_from_point(points: np.ndarray, headings: np.ndarray, distance_m: float) -> np.ndarray:
    """Axle centres ``c = p − d (cos θ, sin θ)``, the inverse of :func:`lookahead_point`.

    Parameters
    ----------
    points : (N, 2) array, m
    headings : (N,) array, rad
    distance_m : float
        Look-ahead distance ``d`` > 0, m.

    Returns
    -------
    (N, 2) array, m
    """
    p = _planar("points", points)
    th = _per_robot("headings", headings, p.shape[0])
    d = _positive("distance_m", distance_m)
    return p - d * np.column_stack([np.cos(th), np.sin(th)])


def point_velocity_to_unicycle(
    velocities: np.ndarray, headings: np.ndarray, distance_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Unicycle commands that move the look-ahead point with the given velocity.

    Parameters
    ----------
    velocities : (N, 2) array, m/s
        Desired point velocities ``u``.
    headings : (N,) array, rad
    distance_m : float
        Look-ahead distance ``d`` > 0, m.

    Returns
    -------
    v : (N,) array, m/s
        Forward speed ``cos θ uₓ + sin θ u_y``.
    omega : (N,) array, rad/s
        Yaw rate ``(−sin θ uₓ + cos θ u_y) / d``.

    Examples
    --------
    A sideways command at θ = 0 only turns the robot:

    >>> v, w = point_velocity_to_unicycle(np.array([[0.0, 0.1]]), np.zeros(1), 0.05)
    >>> float(v[0]), round(float(w[0]), 12)
    (0.0, 2.0)
    """
    u = _planar("velocities", velocities)
    th = _per_robot("headings", headings, u.shape[0])
    return _to_unicycle(u, th, _positive("distance_m", distance_m))


def _to_unicycle(u: np.ndarray, th: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Kernel of :func:`point_velocity_to_unicycle` on checked inputs."""
    cos, sin = np.cos(th), np.sin(th)
    ux, uy = u[:, 0], u[:, 1]
    return cos * ux + sin * uy, (cos * uy - sin * ux) / d


def unicycle_to_point_velocity(
    v: np.ndarray, omega: np.ndarray, headings: np.ndarray, distance_m: float
) -> np.ndarray:
    """Velocity of the look-ahead point, ``ṗ = v e + d ω e⊥``.

    The inverse of :func:`point_velocity_to_unicycle`.

    Parameters
    ----------
    v : (N,) array, m/s
    omega : (N,) array, rad/s
    headings : (N,) array, rad
    distance_m : float
        Look-ahead distance ``d`` > 0, m.

    Returns
    -------
    (N, 2) array, m/s
    """
    v = np.asarray(v, dtype=float)
    if v.ndim != 1:
        raise ValueError(f"v must be (N,), got shape {v.shape}")
    n = v.shape[0]
    omega = _per_robot("omega", omega, n)
    th = _per_robot("headings", headings, n)
    d = _positive("distance_m", distance_m)
    cos, sin = np.cos(th), np.sin(th)
    dw = d * omega
    return np.column_stack([cos * v - sin * dw, sin * v + cos * dw])


@dataclass(frozen=True, kw_only=True)
class LookaheadMapping:
    """The look-ahead mapping with optional proportional feedback on the reference point.

    Parameters
    ----------
    distance_m : float
        Look-ahead distance ``d`` > 0, m.
    gain_per_s : float
        Reference feedback gain ``K`` ≥ 0, 1/s. With ``K > 0`` the commanded point velocity
        is ``u + K (p_ref − p)``; with ``K = 0`` (default) the mapping is open loop and
        ``points``/``references`` are ignored.

    Examples
    --------
    >>> mapping = LookaheadMapping(distance_m=0.05)
    >>> v, w = mapping(np.array([[0.1, 0.0]]), np.zeros(1))
    >>> float(v[0]), float(w[0])
    (0.1, 0.0)
    """

    distance_m: float
    gain_per_s: float = 0.0

    def __post_init__(self) -> None:
        _positive("distance_m", self.distance_m)
        k = float(self.gain_per_s)
        if not (np.isfinite(k) and k >= 0.0):
            raise ValueError(f"gain_per_s={self.gain_per_s} must be finite and >= 0")

    def __call__(
        self,
        velocities: np.ndarray,
        headings: np.ndarray,
        *,
        points: np.ndarray | None = None,
        references: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Forward speed and yaw rate for the commanded point velocities.

        Parameters
        ----------
        velocities : (N, 2) array, m/s
            Commanded point velocities ``u``.
        headings : (N,) array, rad
        points : (N, 2) array, m, optional
            Current controlled points ``p``; required when ``gain_per_s > 0``.
        references : (N, 2) array, m, optional
            Reference points ``p_ref``; required when ``gain_per_s > 0``.

        Returns
        -------
        v : (N,) array, m/s
        omega : (N,) array, rad/s
        """
        u = _planar("velocities", velocities)
        th = _per_robot("headings", headings, u.shape[0])
        if self.gain_per_s > 0.0:
            if points is None or references is None:
                raise ValueError(
                    f"gain_per_s={self.gain_per_s} > 0 needs points and references, "
                    f"got points={'None' if points is None else 'array'}, "
                    f"references={'None' if references is None else 'array'}"
                )
            p = _planar("points", points)
            ref = _planar("references", references)
            if p.shape != u.shape or ref.shape != u.shape:
                raise ValueError(
                    f"points {p.shape} and references {ref.shape} must match velocities {u.shape}"
                )
            u = u + self.gain_per_s * (ref - p)
        return _to_unicycle(u, th, self.distance_m)
