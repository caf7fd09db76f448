"""Coverage H (eq. 4), rates r_i (eq. 5) and their gradients (Prop. 6, eq. 27; Prop. 7, eq. 29).

All integrals are exact, not quadrature. For each mixture component m the integrand
f(x_i, q) φ_m(q) is a single Gaussian in q,

    a_m exp(-½ κ_im) exp(-½ (q − c_im)ᵀ P_m (q − c_im)),
    P_m = (2/w²) I + Σ_m⁻¹,   c_im = P_m⁻¹ (2 x_i / w² + Σ_m⁻¹ μ_m),

so with the whitening z = L_mᵀ (q − c_im), P_m = L_m L_mᵀ, each cell becomes a polygon in which
the standard normal kernel g(z) = exp(−|z|²/2) is integrated edge by edge:

- mass: the signed fan of triangles (0, z_a, z_b) from the kernel's centre. A triangle with
  apex at the centre, foot distance h and signed along-edge coordinates s_a < s_b integrates to
  atan(s_b/h) − atan(s_a/h) − 2π [T(h, s_b/h) − T(h, s_a/h)], T being Owen's T function; the
  atan terms sum to 2π (centre inside) or 0 over a closed polygon and are replaced by that
  integer multiple, which avoids cancellation when the centre is far outside;
- first moment: ∫ z g = −∮ g n ds (divergence theorem), a sum of erf differences;
- the shared-edge integrals of eq. 29: ∫ (q − x_i) f φ ds along each edge, in closed form
  with the same erf and exp terms.

On a shared edge f(x_i, q) = f(x_j, q), so the same edge integral E_ij gives both the boundary
term of ∇_{x_i} r_i (eq. 29, +E_ij/‖x_j − x_i‖) and the cross-derivative
∂r_j/∂x_i = −E_ij/‖x_j − x_i‖ needed to protect neighbours (SPEC §2).

Examples
--------
Uniform density (one huge-covariance kernel) and a flat sensor: mass = area.

>>> from covcomm.arena import Arena
>>> from covcomm.density import GaussianMixture, Sensing
>>> from covcomm.geometry import voronoi
>>> flat = GaussianMixture([1.0], [[1.0, 1.0]], [[[1e14, 0], [0, 1e14]]])
>>> x = np.array([[0.5, 1.0], [1.5, 1.0]])
>>> c = evaluate(voronoi(x, Arena.square(2.0)), flat, Sensing(width_m=1e7))
>>> c.rates.round(9).tolist()
[2.0, 2.0]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf, erfc, owens_t

from covcomm.density import GaussianMixture, Sensing
from covcomm.geometry import Tessellation

__all__ = ["Coverage", "evaluate"]

_SQRT_HALF_PI = np.sqrt(0.5 * np.pi)
_INV_SQRT2 = 1.0 / np.sqrt(2.0)


@dataclass(frozen=True, eq=False)
class Coverage:
    """Coverage quantities of one configuration.

    Attributes
    ----------
    coverage : float
        H(x) = Σ_i r_i (eq. 4 with the Voronoi partition).
    rates : (N,)
        r_i = ∫_{V_i} f(x_i, q) φ(q) dq (eq. 5, R_0 = 1).
    grad_coverage : (N, 2) 1/m
        ∇_{x_i} H (Prop. 6, eq. 27).
    grad_rates : (N, 2) 1/m
        ∇_{x_i} r_i (Prop. 7, eq. 29).
    edge_cross : (E, 2) 1/m
        Per tessellation edge e of cell i shared with robot j: ∂r_j/∂x_i; zero on arena edges.
    """

    coverage: float
    rates: np.ndarray
    grad_coverage: np.ndarray
    grad_rates: np.ndarray
    edge_cross: np.ndarray


def _erf_diff(a0: np.ndarray, a1: np.ndarray) -> np.ndarray:
    """erf(a1) − erf(a0) without cancellation in the tails."""
    out = erf(a1) - erf(a0)
    hi = a0 > 0.5
    lo = a1 < -0.5
    out[hi] = erfc(a0[hi]) - erfc(a1[hi])
    out[lo] = erfc(-a1[lo]) - erfc(-a0[lo])
    return out


#: Cells whose closed-form mass is below this fraction of its summed terms are re-integrated.
_CANCELLATION = 1e-6
_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
# Collapsed (Duffy) product rule on the triangle (0, e0, e1): q = u e0 + u v (e1 − e0).
_FAN_U = np.repeat(0.5 * (_GL_X + 1.0), _GL_X.size)
_FAN_V = np.tile(0.5 * (_GL_X + 1.0), _GL_X.size)
_FAN_W = 0.25 * np.outer(_GL_W, _GL_W).ravel() * _FAN_U


def _fan_quadrature(
    tess: Tessellation,
    zc: np.ndarray,
    z0: np.ndarray,
    z1: np.ndarray,
    bad_m: np.ndarray,
    bad_i: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Mass and first moment of g over the flagged whitened cells, by Gauss quadrature on
    the fan of triangles from each cell's robot (used where the closed form cancels: kernels
    much wider than the cell, or cells deep in a kernel's tail)."""
    counts = tess.cell_start[bad_i + 1] - tess.cell_start[bad_i]
    owner = np.repeat(np.arange(bad_m.size), counts)  # flagged pair of each gathered edge
    offsets = np.arange(owner.size) - np.repeat(np.cumsum(counts) - counts, counts)
    edge = tess.cell_start[bad_i][owner] + offsets
    comp = bad_m[owner]
    apex = zc[comp, bad_i[owner]]
    e0 = z0[comp, edge] - apex
    e1 = z1[comp, edge] - apex
    jac = np.abs(e0[:, 0] * e1[:, 1] - e0[:, 1] * e1[:, 0])
    pts = (
        apex[:, None, :]
        + _FAN_U[None, :, None] * e0[:, None, :]
        + (_FAN_U * _FAN_V)[None, :, None] * (e1 - e0)[:, None, :]
    )
    g = np.exp(-0.5 * np.einsum("tpi,tpi->tp", pts, pts)) * (_FAN_W[None, :] * jac[:, None])
    mass = np.bincount(owner, weights=g.sum(axis=1), minlength=bad_m.size)
    fm = np.einsum("tp,tpi->ti", g, pts)
    first = np.stack(
        [
            np.bincount(owner, weights=fm[:, 0], minlength=bad_m.size),
            np.bincount(owner, weights=fm[:, 1], minlength=bad_m.size),
        ],
        axis=1,
    )
    return mass, first


class _Components:
    """Per-component constants of f φ_m that do not depend on the robots."""

    def __init__(self, density: GaussianMixture, sensing: Sensing) -> None:
        k = 2.0 / sensing.width_m**2
        self.k = k
        self.prec_total = k * np.eye(2)[None] + density.precisions  # P_m, (M, 2, 2)
        self.cov_total = np.linalg.inv(self.prec_total)
        chol = np.linalg.cholesky(self.prec_total)  # P = L Lᵀ
        self.whiten = np.transpose(chol, (0, 2, 1))  # z = Lᵀ (q − c)
        self.unwhiten = np.linalg.inv(self.whiten)  # q − c = L⁻ᵀ z
        self.det_l = np.prod(np.diagonal(chol, axis1=1, axis2=2), axis=1)
        self.prec_mu = np.einsum("mij,mj->mi", density.precisions, density.means)
        self.density = density


_cache: dict[tuple[int, float], _Components] = {}


def _components(density: GaussianMixture, sensing: Sensing) -> _Components:
    key = (id(density), sensing.width_m)
    comp = _cache.get(key)
    if comp is None or comp.density is not density:
        if len(_cache) > 32:
            _cache.clear()
        comp = _cache[key] = _Components(density, sensing)
    return comp


def evaluate(tess: Tessellation, density: GaussianMixture, sensing: Sensing) -> Coverage:
    """Exact r_i, H, ∇H, ∇r_i and the neighbour cross-derivatives for a tessellation.

    One vectorised pass over all (component, edge) pairs; cost O(M E).
    """
    comp = _components(density, sensing)
    x = tess.positions
    n = x.shape[0]
    cell = tess.edge_cell
    dens = density
    k = comp.k

    # Kernel centres c_im and log-amplitudes, (M, N, 2) and (M, N).
    rhs = k * x[None, :, :] + comp.prec_mu[:, None, :]
    centre = np.einsum("mij,mnj->mni", comp.cov_total, rhs)
    dx = x[None] - centre
    dmu = dens.means[:, None, :] - centre
    kappa = k * np.einsum("mni,mni->mn", dx, dx) + np.einsum(
        "mni,mij,mnj->mn", dmu, dens.precisions, dmu
    )
    amp = (dens.amplitudes[:, None] / comp.det_l[:, None]) * np.exp(-0.5 * kappa)  # (M, N)

    # Whitened edge end points, (M, E, 2).
    ce = centre[:, cell, :]
    z0 = np.einsum("mij,mej->mei", comp.whiten, tess.edge_start[None] - ce)
    z1 = np.einsum("mij,mej->mei", comp.whiten, tess.edge_end[None] - ce)
    d = z1 - z0
    length = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2)
    e = d / length[..., None]
    s0 = z0[..., 0] * e[..., 0] + z0[..., 1] * e[..., 1]
    s1 = z1[..., 0] * e[..., 0] + z1[..., 1] * e[..., 1]
    cr = z0[..., 0] * z1[..., 1] - z0[..., 1] * z1[..., 0]
    h = np.maximum(np.abs(cr) / length, 1e-300)
    sign = np.where(cr < 0.0, -1.0, 1.0)
    a0, a1 = s0 / h, s1 / h

    # Mass: 2π·[centre inside] − 2π Σ sign (T(h, a1) − T(h, a0)).
    turn = sign * (np.arctan(a1) - np.arctan(a0))
    t1, t0 = owens_t(h, a1), owens_t(h, a0)
    owen = sign * (t1 - t0)
    n_comp = amp.shape[0]
    flat = (np.arange(n_comp)[:, None] * n + cell[None, :]).ravel()

    def per_cell(v: np.ndarray) -> np.ndarray:
        return np.bincount(flat, weights=v.ravel(), minlength=n_comp * n).reshape(n_comp, n)

    turn_cell = per_cell(turn)
    owen_cell = per_cell(owen)
    inside = np.rint(turn_cell / (2.0 * np.pi))
    mass = 2.0 * np.pi * (inside - owen_cell)  # (M, N), whitened units
    # Scale of the terms that were summed: a tiny mass from large terms lost its digits.
    size = 2.0 * np.pi * (inside + per_cell(np.abs(t1) + np.abs(t0)))

    # Edge integrals of g and z g along each edge (whitened arc length).
    gh = np.exp(-0.5 * h * h)
    j0 = gh * _SQRT_HALF_PI * _erf_diff(a0 * h * _INV_SQRT2, a1 * h * _INV_SQRT2)
    j1 = gh * (np.exp(-0.5 * s0 * s0) - np.exp(-0.5 * s1 * s1))
    # First moment ∫_V z g dz = −Σ_e n_e j0_e, with outward normal n = (e_y, −e_x).
    first = np.stack([per_cell(-e[..., 1] * j0), per_cell(e[..., 0] * j0)], axis=-1)
    bad_m, bad_i = np.nonzero(np.abs(mass) < _CANCELLATION * size)
    if bad_m.size:
        zc = np.einsum("mij,mnj->mni", comp.whiten, x[None] - centre)
        mass[bad_m, bad_i], first[bad_m, bad_i] = _fan_quadrature(tess, zc, z0, z1, bad_m, bad_i)
    # ∫_V (q − x_i) f φ_m dq = amp [L⁻ᵀ Z + (c − x) M], per component; sum over m.
    moment = amp[..., None] * (
        np.einsum("mij,mnj->mni", comp.unwhiten, first) - dx * mass[..., None]
    )
    rates_m = amp * mass
    rates = rates_m.sum(axis=0)
    grad_h = k * moment.sum(axis=0)

    # Shared-edge integrals E_e = ∫_edge (q − x_i) f φ ds (q-space arc length).
    shared = tess.shared
    q_len = np.linalg.norm(tess.edge_end - tess.edge_start, axis=1)
    foot = z0 - s0[..., None] * e
    zg = foot * j0[..., None] + e * j1[..., None]
    # amp carries 1/det L for area elements; a line element scales by q_len / length instead.
    line_amp = amp[:, cell] * comp.det_l[:, None] * (q_len[None, :] / length)
    edge_int = line_amp[..., None] * (
        np.einsum("mij,mej->mei", comp.unwhiten, zg) - dx[:, cell, :] * j0[..., None]
    )
    edge_int = edge_int.sum(axis=0)  # (E, 2)
    inv_dist = np.zeros(cell.size)
    dij = x[tess.edge_other[shared]] - x[cell[shared]]
    inv_dist[shared] = 1.0 / np.sqrt(dij[:, 0] ** 2 + dij[:, 1] ** 2)
    boundary = edge_int * inv_dist[:, None]
    grad_r = grad_h + np.stack(
        [
            np.bincount(cell, weights=boundary[:, 0], minlength=n),
            np.bincount(cell, weights=boundary[:, 1], minlength=n),
        ],
        axis=1,
    )
    return Coverage(
        coverage=float(rates.sum()),
        rates=rates,
        grad_coverage=grad_h,
        grad_rates=grad_r,
        edge_cross=-boundary,
    )
