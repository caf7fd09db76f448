"""Event density φ (paper eq. 57) and the sensing function f (eq. 2)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["GaussianMixture", "Sensing", "paper_density"]


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """φ(q) = scale · Σ_m w_m g_m(q), a mixture of 2-D Gaussians.

    With ``normalized=True``, g_m is the normal pdf N(μ_m, Σ_m); otherwise the unnormalised
    kernel exp(-½ dᵀΣ_m⁻¹d). The paper's density (eq. 57) read as printed integrates to 0.1436
    over [0, 2]²; its stated mass 0.64 is the unnormalised mixture with scale = 1/|A|.

    Parameters
    ----------
    weights : (M,)
        Mixture weights w_m > 0.
    means : (M, 2) m
    covariances : (M, 2, 2) m², symmetric positive definite.
    scale : float
        Overall factor, > 0.
    normalized : bool

    Examples
    --------
    A single unnormalised kernel with huge covariance is nearly constant 1:

    >>> g = GaussianMixture([1.0], [[0.0, 0.0]], [[[1e12, 0], [0, 1e12]]])
    >>> round(float(g(np.array([[1.0, 1.0]]))[0]), 9)
    1.0
    """

    weights: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    scale: float = 1.0
    normalized: bool = False
    precisions: np.ndarray = field(init=False, repr=False)
    amplitudes: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w = np.atleast_1d(np.array(self.weights, dtype=float))
        mu = np.array(self.means, dtype=float).reshape(-1, 2) if np.size(self.means) else None
        cov = np.array(self.covariances, dtype=float)
        if w.ndim != 1 or w.size == 0:
            raise ValueError(f"density.weights must be a non-empty list, got {self.weights!r}")
        if np.any(~np.isfinite(w)) or np.any(w <= 0):
            raise ValueError(f"density.weights must be positive, got {w.tolist()}")
        if mu is None or mu.shape != (w.size, 2) or np.array(self.means).shape != (w.size, 2):
            raise ValueError(
                f"density.means must be ({w.size}, 2) to match weights, "
                f"got shape {np.shape(self.means)}"
            )
        if cov.shape != (w.size, 2, 2):
            raise ValueError(f"density.covariances must be ({w.size}, 2, 2), got shape {cov.shape}")
        for m, c in enumerate(cov):
            if not np.allclose(c, c.T) or np.any(np.linalg.eigvalsh(0.5 * (c + c.T)) <= 0):
                raise ValueError(
                    f"density.covariances[{m}] must be symmetric positive definite, "
                    f"got {c.tolist()}"
                )
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"density.scale must be positive, got {self.scale}")
        prec = np.linalg.inv(cov)
        prec = 0.5 * (prec + np.transpose(prec, (0, 2, 1)))
        amp = float(self.scale) * w
        if self.normalized:
            amp = amp / (2.0 * np.pi * np.sqrt(np.linalg.det(cov)))
        for name, arr in (
            ("weights", w),
            ("means", mu),
            ("covariances", cov),
            ("precisions", prec),
            ("amplitudes", amp),
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "scale", float(self.scale))
        object.__setattr__(self, "normalized", bool(self.normalized))

    @property
    def n_components(self) -> int:
        return int(self.weights.size)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """φ at (..., 2) points, same leading shape."""
        q = np.asarray(points, dtype=float)
        d = q[..., None, :] - self.means  # (..., M, 2)
        quad = np.einsum("...mi,mij,...mj->...m", d, self.precisions, d)
        return np.exp(-0.5 * quad) @ self.amplitudes


@dataclass(frozen=True)
class Sensing:
    """Sensing quality f(x, q) = exp(-‖q − x‖² / width²) (eq. 2; the paper has width = 1)."""

    width_m: float = 1.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.width_m) and self.width_m > 0):
            raise ValueError(f"sensing.width_m must be positive, got {self.width_m}")

    def __call__(self, x: np.ndarray, q: np.ndarray) -> np.ndarray:
        d = np.asarray(q, dtype=float) - np.asarray(x, dtype=float)
        return np.exp(-np.sum(d * d, axis=-1) / self.width_m**2)


def paper_density(area_m2: float = 4.0) -> GaussianMixture:
    """The density of eq. 57 in the unnormalised reading, ∫_A φ = 0.644 on [0, 2]²."""
    return GaussianMixture(
        weights=[0.5, 0.5],
        means=[[2.0, 2.0], [0.1, 0.1]],
        covariances=[[[2.0, 0.0], [0.0, 2.0]], [[2.0, 0.0], [0.0, 9.0]]],
        scale=1.0 / area_m2,
        normalized=False,
    )
