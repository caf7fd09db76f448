"""Distributed routing by dual decomposition (paper section 3, eq. 6–18).

For a fixed configuration the routing part of problem (10) is the strictly concave QP

    maximise  −w Σ_ij T_ij²
    s.t.      c_i = Σ_j T_ij R_ij − Σ_{j robot} T_ji R_ji − r_i ≥ m     (eq. 8, margin m ≥ 0)
              Σ_j T_ij ≤ 1,  0 ≤ T_ij ≤ 1,

over the directed links i → j with R_ij > 0 (``covcomm.channel.Links``; T is an (L,) array
aligned with them, never an N × (N+K) matrix). Its Lagrangian (eq. 11) splits into local
Lagrangians (eq. 15); one primal–dual iteration (eq. 17–18) is

* **primal** (eq. 16–17, `primal`): robot i maximises Σ_j [−w T_ij² + T_ij R_ij g_ij],
  g_ij = λ_i − λ_j (robot j) or λ_i (AP j), over Σ_j T_ij ≤ 1, T ≥ 0. The bound T ≤ 1 is
  implied, so the maximiser is T_ij = max(0, (R_ij g_ij − ν_i)/(2w)) with ν_i ≥ 0 the
  water level of the simplex projection: ν_i = 0 if Σ_j max(0, R_ij g_ij) ≤ 2w, else found by
  sorting robot i's gains (exact, no iteration, no QP solver);
* **constraint** (eq. 8/14, `constraint`): c_i, the dual gradient;
* **dual** (eq. 18, `dual_update`): λ_i ← max(0, λ_i − ε (c_i − m)) ("fixed", the paper), or
  λ_i ← max(0, λ_i − η (c_i − m)/h_i) ("scaled"), h_i = (Σ_j R_ij² + Σ_{j robot} R_ji²)/(2w),
  which is ∂c_i/∂λ_i when robot i's and its neighbours' flows are interior — a Jacobi
  (diagonal Newton) step that robot i can compute from its own links.

Every operation is a per-link gather or a per-robot segment reduction (``np.bincount``; a
row-wise sort of each robot's gains, only when some robot's Σ_j T_ij ≤ 1 binds), so robot i's T_i·
depends only on λ_i, its neighbours' λ_j and its own links, and its c_i and λ_i only on its
own links and the T_ji its neighbours send (`tests/covcomm/test_routing.py` checks this
bitwise). `constraint_gradient` and `neighbour_constraint_gradient` give the link parts of
∇_{x_i} c_i and ∇_{x_i} c_j that the motion QP (eq. 23) needs; `solve_reference` solves the QP
above centrally with PIQP and names the robots that make it infeasible.

Choice of the default step rule (measured, ``python benchmarks/bench_routing.py``; λ₀ = 0,
w = 1, m = 0, iterations until max|T − T*| ≤ 1e-4 and min c_i ≥ −1e-5 hold, T* from
`solve_reference`):

    case (N, h_i range)            fixed ε: 0.1  0.25   0.5   1.0 | scaled η: 0.5  1.0  1.5  2.0
    paper start (14, 5.7–6.4)             162    63     —     — |          192   95   62   46
    half-spread (14, 1.6–2.8)             409   162    79     — |          159   78   51   38
    spread, coverage optimum (14, 0.03–0.6) —     —  2667  1332 |          181   89   58 1530
    random 14, 5 seeds (0.35–8.2)     326–724 128–288 68–115/— — |     182–396 89–196 59–130 45–97
    random 50, 5 seeds (0.13–9.4)     479–774 190–308   —     — |     285–676 141–337 93–224 —/340

("—": not within 5 000 iterations; "68–115/—": converged on three seeds, not on two.) A fixed
ε cannot serve both ends: the dense start needs ε h_i < 2 (h_i ≈ 6, so ε ≤ 0.25; ε = 0.5
oscillates for ever) while the spread network (h_i down to 0.03) then takes thousands of
iterations; no ε reaches 500 on every case. The scaled step adapts: η = 1 converges on
all 13 cases in at most 337 iterations (median 141). Larger η is faster on these cases
(1.5: at most 224), but η = 2 does not converge on 4 of the 13 and needs 340 and 1 530 on two
more. Only η ≤ 1 is safe in general: near the optimum (fixed active set) the dual Hessian
J = ∂c/∂λ is a weighted graph Laplacian grounded at the APs, whose diagonal and whose
off-diagonal row sums are both ≤ h_i (a binding Σ_j T_ij ≤ 1 only lowers J in the PSD
order), so by Gershgorin the eigenvalues of diag(h)⁻¹ J lie in [0, 2] and the Jacobi step
λ ← λ − η diag(h)⁻¹ (c − m) contracts for every configuration when η ≤ 1 (strictly where a
path to an AP grounds the Laplacian). Default: "scaled", η = 1.

On an infeasible network (robot 14 out of range of everybody) both rules stay finite over
10 000 iterations; the stuck robot's λ grows linearly (scaled, with h_14 = 0 floored at
``curvature_floor`` = 1e-3: 7.8e5 after 10 000 iterations; fixed ε = 0.25: 195) and the
other 14 robots keep c_i ≥ −1e-16.

Timings: ``benchmarks/bench_routing.py`` (``docs/performance.md``).

Examples
--------
One robot with one link to an AP of reliability 1 routes its rate r at λ = 2wr:

>>> import numpy as np
>>> from covcomm.channel import Channel, links
>>> lk = links(np.array([[0.0, 0.0]]), np.array([[0.1, 0.0]]), Channel())
>>> primal(lk, np.array([0.2])).tolist()
[0.1]
>>> constraint(lk, np.array([0.1]), np.array([0.1])).tolist()
[0.0]
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from covcomm.channel import Channel, Links
from covcomm.channel import links as make_links

__all__ = [
    "DualRouter",
    "ReferenceSolution",
    "REFERENCE_SOLVERS",
    "ReferenceStatus",
    "RoutingResult",
    "RoutingStatus",
    "StepRule",
    "check_gradients",
    "constraint",
    "constraint_gradient",
    "curvature",
    "dense",
    "dual_update",
    "neighbour_constraint_gradient",
    "primal",
    "reverse_links",
    "solve_reference",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


class StepRule(enum.StrEnum):
    """Dual step rule (eq. 18): a fixed ε, or η / h_i with the local curvature h_i."""

    FIXED = "fixed"
    SCALED = "scaled"


class RoutingStatus(enum.Enum):
    """Whether the routes returned by `DualRouter.step` satisfy every c_i ≥ 0 (eq. 8)."""

    FEASIBLE = "feasible"
    VIOLATED = "violated"


class ReferenceStatus(enum.Enum):
    """Outcome of the centralised reference QP."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"  # the solver stopped without a certificate either way


# --------------------------------------------------------------------------- validation


def _check_links(lk: Links) -> None:
    if not isinstance(lk, Links):
        raise TypeError(f"links must be covcomm.channel.Links, got {type(lk).__name__}")


def _check_vector(name: str, value: np.ndarray, n: int) -> FloatArray:
    v = np.asarray(value, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"{name} must be ({n},), got shape {v.shape}")
    return v


def _check_finite(name: str, v: FloatArray) -> None:
    if not np.isfinite(v).all():
        bad = np.flatnonzero(~np.isfinite(v))
        raise ValueError(f"{name} must be finite, got non-finite values at robots {bad.tolist()}")


def _check_weight(weight: float) -> float:
    w = float(weight)
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"routing.weight must be positive, got {weight}")
    return w


# ------------------------------------------------------------------------ the iteration


def primal(links: Links, lam: FloatArray, *, weight: float = 1.0) -> FloatArray:
    """Lagrangian maximisers T_ij(λ) of every robot (eq. 16–17), exact.

    Parameters
    ----------
    links : Links
        L directed links, sorted by (src, dst).
    lam : (N,)
        Multipliers λ ≥ 0 of the constraints c_i (eq. 11).
    weight : float
        w in V_ij = −w T_ij².

    Returns
    -------
    (L,) T_ij, with T ≥ 0 and Σ_j T_ij ≤ 1 for every robot i.
    """
    _check_links(links)
    lam = _check_vector("lam", lam, links.n_robots)
    return _primal(links, lam, 2.0 * _check_weight(weight))


def _gains(links: Links, lam: FloatArray) -> FloatArray:
    lam_nodes = np.zeros(links.n_robots + links.n_aps)
    lam_nodes[: links.n_robots] = lam
    return links.reliability * (lam[links.src] - lam_nodes[links.dst])


def _primal(links: Links, lam: FloatArray, two_w: float) -> FloatArray:
    n, src = links.n_robots, links.src
    a = _gains(links, lam)
    pos = np.maximum(a, 0.0)
    need = np.bincount(src, weights=pos, minlength=n) > two_w
    if not need.any():  # every Σ_j T_ij ≤ 1 slack: ν = 0 (the common case)
        return pos / two_w
    nu = _water_levels(src, pos, n, two_w)
    return np.maximum(a - np.where(need, nu, 0.0)[src], 0.0) / two_w


def _water_levels(src: IntArray, pos: FloatArray, n: int, two_w: float) -> FloatArray:
    """ν_i solving Σ_j max(0, a_ij − ν_i) = 2w, (N,); meaningful where Σ_j a_ij⁺ > 2w.

    Robot i's gains ``pos`` = a⁺ ≥ 0 fill row i of an (N, max degree) array (links are sorted
    by src, so its links are one run), sorted descending; the water level of the simplex
    projection is ν_i = max_k (Σ_{m≤k} a_(m) − 2w)/k (the maximum is attained at the support
    size, and zero padding cannot exceed it). Rows are independent, so ν_i depends on robot
    i's gains only, bit for bit.
    """
    counts = np.bincount(src, minlength=n)
    first = np.cumsum(counts) - counts
    gains = np.zeros((n, int(counts.max())))
    gains[src, np.arange(src.size) - first[src]] = pos
    gains.sort(axis=1)
    csum = np.cumsum(gains[:, ::-1], axis=1)  # prefix sums of the gains in descending order
    csum -= two_w
    csum /= np.arange(1, gains.shape[1] + 1)
    return csum.max(axis=1)


def constraint(links: Links, T: FloatArray, rates: FloatArray) -> FloatArray:
    """c_i = Σ_j T_ij R_ij − Σ_{j robot} T_ji R_ji − r_i (eq. 8), (N,).

    Parameters
    ----------
    links : Links
    T : (L,) routing fractions on ``links``.
    rates : (N,) information rates r_i (eq. 5), computed by the coverage layer.
    """
    _check_links(links)
    T = _check_vector("T", T, links.n_links)
    rates = _check_vector("rates", rates, links.n_robots)
    return _constraint(links, T, rates)


def _constraint(links: Links, T: FloatArray, rates: FloatArray) -> FloatArray:
    n = links.n_robots
    flow = T * links.reliability
    out = np.bincount(links.src, weights=flow, minlength=n)
    inflow = np.bincount(links.dst, weights=flow, minlength=n + links.n_aps)[:n]
    return out - inflow - rates


def curvature(links: Links, *, weight: float = 1.0) -> FloatArray:
    """h_i = (Σ_j R_ij² + Σ_{j robot} R_ji²)/(2w), (N,); 0 for a robot without links."""
    _check_links(links)
    return _curvature(links, 2.0 * _check_weight(weight))


def _curvature(links: Links, two_w: float) -> FloatArray:
    n = links.n_robots
    r2 = links.reliability * links.reliability
    out = np.bincount(links.src, weights=r2, minlength=n)
    inn = np.bincount(links.dst, weights=r2, minlength=n + links.n_aps)[:n]
    return (out + inn) / two_w


def dual_update(
    lam: FloatArray,
    c: FloatArray,
    *,
    rule: StepRule | str = StepRule.SCALED,
    step_size: float,
    margin: float = 0.0,
    curvature: FloatArray | None = None,
    curvature_floor: float = 1e-3,
) -> FloatArray:
    """Projected dual step (eq. 18) on c_i − m, (N,).

    ``rule="fixed"``: λ ← max(0, λ − ε (c − m)); ``rule="scaled"``: λ ← max(0, λ − η (c − m)/h),
    with h = max(curvature, curvature_floor) (a robot without links has h_i = 0).
    """
    rule = StepRule(rule)
    lam = np.asarray(lam, dtype=float)
    c = _check_vector("c", c, lam.size)
    if rule is StepRule.SCALED:
        if curvature is None:
            raise ValueError("rule='scaled' needs the curvature h (see `curvature`)")
        h = _check_vector("curvature", curvature, lam.size)
        return np.maximum(lam - step_size * (c - margin) / np.maximum(h, curvature_floor), 0.0)
    return np.maximum(lam - step_size * (c - margin), 0.0)


# ------------------------------------------------------------------------ the router


@dataclass(frozen=True, eq=False)
class RoutingResult:
    """Result of `DualRouter.step`.

    Attributes
    ----------
    T : (L,) routes T(λ_k) of the last primal step, aligned with the links passed in.
    lam : (N,) multipliers λ_{k+1} after the last dual step (feed back next call).
    c : (N,) constraint values c_i(T) of the returned T (eq. 8; margin not subtracted).
    status : FEASIBLE when every c_i ≥ 0, else VIOLATED.
    iterations : primal–dual iterations run.
    """

    T: FloatArray
    lam: FloatArray
    c: FloatArray
    status: RoutingStatus
    iterations: int

    @property
    def feasible(self) -> NDArray[np.bool_]:
        """(N,) bool, c_i ≥ 0."""
        return self.c >= 0.0


@dataclass(frozen=True, kw_only=True)
class DualRouter:
    """Distributed primal–dual routing (eq. 17–18), configured once, pure when called.

    Parameters
    ----------
    weight : float
        w in the routing cost V_ij = −w T_ij², > 0.
    rule : StepRule or {"fixed", "scaled"}
        Dual step rule; see the module docstring for why "scaled" is the default.
    step_size : float
        ε for "fixed", η for "scaled", > 0.
    iterations : int
        Primal–dual iterations per call (per control step), ≥ 1.
    margin : float
        m ≥ 0: the dual drives c_i towards m, so routes carry r_i + m.
    curvature_floor : float
        Lower bound on h_i in the scaled rule (a robot without links has h_i = 0), > 0.

    Examples
    --------
    >>> import numpy as np
    >>> from covcomm.channel import Channel, links
    >>> lk = links(np.array([[0.0, 0.0]]), np.array([[0.1, 0.0]]), Channel())
    >>> res = DualRouter().step(lk, np.array([0.1]), np.array([0.2]))
    >>> res.T.tolist(), res.c.tolist(), res.lam.tolist(), res.status.value
    ([0.1], [0.0], [0.2], 'feasible')
    """

    weight: float = 1.0
    rule: StepRule | str = StepRule.SCALED
    step_size: float = 1.0
    iterations: int = 1
    margin: float = 0.0
    curvature_floor: float = 1e-3
    _two_w: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        _check_weight(self.weight)
        try:
            rule = StepRule(self.rule)
        except ValueError:
            raise ValueError(
                f"routing.rule must be one of {[r.value for r in StepRule]}, got {self.rule!r}"
            ) from None
        object.__setattr__(self, "rule", rule)
        if not (np.isfinite(self.step_size) and self.step_size > 0):
            raise ValueError(f"routing.step_size must be positive, got {self.step_size}")
        if isinstance(self.iterations, bool) or int(self.iterations) != self.iterations:
            raise ValueError(f"routing.iterations must be an integer, got {self.iterations!r}")
        if self.iterations < 1:
            raise ValueError(f"routing.iterations must be >= 1, got {self.iterations}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise ValueError(f"routing.margin must be >= 0, got {self.margin}")
        if not (np.isfinite(self.curvature_floor) and self.curvature_floor > 0):
            raise ValueError(
                f"routing.curvature_floor must be positive, got {self.curvature_floor}"
            )
        object.__setattr__(self, "iterations", int(self.iterations))
        object.__setattr__(self, "_two_w", 2.0 * float(self.weight))

    def step(
        self, links: Links, rates: FloatArray, lam: FloatArray, *, check: bool = True
    ) -> RoutingResult:
        """Run ``iterations`` primal–dual iterations from λ (inputs are not modified).

        Parameters
        ----------
        links : Links
            The links of the current configuration x(t_k).
        rates : (N,) r_i(x(t_k)), finite.
        lam : (N,) λ(t_k) ≥ 0, finite.
        check : bool
            Validate the inputs. False is the fast path for callers whose inputs come from
            the channel and coverage layers and their own previous step
            (:meth:`covcomm.network.Network.perceive`), where the checks would cost more
            than the iteration itself at small N.
        """
        if not check:
            return self._iterate(links, rates, lam)
        _check_links(links)
        n = links.n_robots
        rates = _check_vector("rates", rates, n)
        lam = _check_vector("lam", lam, n)
        _check_finite("rates", rates)
        _check_finite("lam", lam)
        if (lam < 0).any():
            raise ValueError(
                f"lam must be >= 0, got negative values at robots "
                f"{np.flatnonzero(lam < 0).tolist()}"
            )
        return self._iterate(links, rates, lam)

    def _iterate(self, links: Links, rates: FloatArray, lam: FloatArray) -> RoutingResult:
        """`step` without validating its inputs."""
        two_w, eps = self._two_w, self.step_size
        target = rates + self.margin  # c_i − m = flows − (r_i + m)
        if self.rule is StepRule.SCALED:
            eps = eps / np.maximum(_curvature(links, two_w), self.curvature_floor)
        for _ in range(self.iterations):
            T = _primal(links, lam, two_w)
            g = _constraint(links, T, target)
            lam = np.maximum(lam - eps * g, 0.0)
        c = g + self.margin
        status = RoutingStatus.FEASIBLE if (c >= 0.0).all() else RoutingStatus.VIOLATED
        return RoutingResult(T=T, lam=lam, c=c, status=status, iterations=self.iterations)


# ------------------------------------------------------------------------ gradients


def reverse_links(links: Links) -> IntArray:
    """(L,) index of link j → i for each link i → j between robots, −1 for robot → AP links."""
    _check_links(links)
    return _reverse_links(links)


def _reverse_links(links: Links) -> IntArray:
    m = links.n_robots + links.n_aps
    key = links.src.astype(np.int64) * m + links.dst
    rev = np.full(links.n_links, -1, dtype=np.intp)
    rr = np.flatnonzero(links.dst < links.n_robots)
    rev[rr] = np.searchsorted(key, links.dst[rr].astype(np.int64) * m + links.src[rr])
    return rev


def constraint_gradient(links: Links, T: FloatArray, *, check: bool = True) -> FloatArray:
    """Link part of ∇_{x_i} c_i = Σ_j (T_ij − T_ji) R'(d_ij)(x_i − x_j)/d_ij, (N, 2).

    The sum runs over robots and APs j (T_ji = 0 for an AP). The full gradient used by the
    motion QP (eq. 23) is this minus ∇_{x_i} r_i, which the caller subtracts. ``check=False``
    skips the input checks (T from :meth:`DualRouter.step` on the same links).
    """
    if not check:
        return _constraint_gradient(links, T)
    _check_links(links)
    return _constraint_gradient(links, _check_vector("T", T, links.n_links))


def _constraint_gradient(links: Links, T: FloatArray) -> FloatArray:
    n, m = links.n_robots, links.n_robots + links.n_aps
    # Link i → j adds T_ij R' u to robot i (u = (x_i − x_j)/d) and, through −T_ij R_ij in
    # c_j, −T_ij R' ∂d/∂x_j = T_ij R' u to robot j.
    wgt = T * links.derivative
    gx, gy = wgt * links.unit[:, 0], wgt * links.unit[:, 1]
    out = np.empty((n, 2))
    out[:, 0] = np.bincount(links.src, gx, n) + np.bincount(links.dst, gx, m)[:n]
    out[:, 1] = np.bincount(links.src, gy, n) + np.bincount(links.dst, gy, m)[:n]
    return out


def neighbour_constraint_gradient(links: Links, T: FloatArray, *, check: bool = True) -> FloatArray:
    """Link part of ∇_{x_i} c_j = (T_ji − T_ij) R'(d_ij)(x_i − x_j)/d_ij per link i → j, (L, 2).

    Rows of robot → AP links are zero. The full ∇_{x_i} c_j also has −∂r_j/∂x_i, from the
    coverage layer. ``check=False`` skips the input checks.
    """
    if not check:
        return _neighbour_constraint_gradient(links, T)
    _check_links(links)
    return _neighbour_constraint_gradient(links, _check_vector("T", T, links.n_links))


def _neighbour_constraint_gradient(links: Links, T: FloatArray) -> FloatArray:
    rev = _reverse_links(links)
    rr = rev >= 0
    wgt = np.zeros(links.n_links)
    wgt[rr] = (T[rev[rr]] - T[rr]) * links.derivative[rr]
    return wgt[:, None] * links.unit


def dense(links: Links, T: FloatArray) -> FloatArray:
    """T as an (N, N+K) matrix (columns: robots, then APs), for output only."""
    _check_links(links)
    T = _check_vector("T", T, links.n_links)
    out = np.zeros((links.n_robots, links.n_robots + links.n_aps))
    out[links.src, links.dst] = T
    return out


def check_gradients(
    positions: FloatArray,
    access_points: FloatArray,
    channel: Channel,
    T: FloatArray,
    *,
    step_m: float = 1e-6,
) -> tuple[float, float]:
    """Compare the link gradients with central differences of c at fixed T (and fixed r).

    Parameters
    ----------
    positions : (N, 2) m
    access_points : (K, 2) m
    channel : Channel
    T : (L,) on ``links(positions, access_points, channel)``; held fixed, as are the links.
    step_m : float
        Finite-difference step, m.

    Returns
    -------
    (max |error| of `constraint_gradient`, max |error| of `neighbour_constraint_gradient`).
    """
    x = np.array(positions, dtype=float)
    ap = np.asarray(access_points, dtype=float).reshape(-1, 2)
    lk = make_links(x, ap, channel)
    T = _check_vector("T", T, lk.n_links)
    n = lk.n_robots
    zero = np.zeros(n)

    def c_at(xp: FloatArray) -> FloatArray:
        nodes = np.concatenate([xp, ap])
        d = np.linalg.norm(nodes[lk.src] - nodes[lk.dst], axis=1)
        moved = Links(
            lk.src, lk.dst, d, channel.reliability(d), lk.derivative, lk.unit, n, lk.n_aps
        )
        return _constraint(moved, T, zero)

    jac = np.empty((n, n, 2))  # jac[i, j] = ∂c_j/∂x_i
    for i in range(n):  # a checker, not a hot path
        for a in range(2):
            xp, xm = x.copy(), x.copy()
            xp[i, a] += step_m
            xm[i, a] -= step_m
            jac[i, :, a] = (c_at(xp) - c_at(xm)) / (2.0 * step_m)
    own = np.abs(constraint_gradient(lk, T) - jac[np.arange(n), np.arange(n)]).max(initial=0.0)
    rr = lk.dst < n
    cross = neighbour_constraint_gradient(lk, T)
    err_cross = np.abs(cross[rr] - jac[lk.src[rr], lk.dst[rr]]).max(initial=0.0)
    return float(own), float(err_cross)


# ------------------------------------------------------------------------ reference


@dataclass(frozen=True, eq=False)
class ReferenceSolution:
    """Centralised optimum of the routing QP (10) at a fixed configuration.

    Attributes
    ----------
    status : ReferenceStatus
    T : (L,) optimal routes T* (OPTIMAL); for INFEASIBLE, the routes of the least-shortfall
        problem (c_i + s_i ≥ m, Σ s minimal); NaN for FAILED.
    lam : (N,) multipliers λ* of the constraints c_i ≥ m, ≥ 0, the sign of the dual iteration
        (OPTIMAL only; NaN otherwise).
    c : (N,) c_i(T) (eq. 8).
    objective : float
        −w Σ T*² (OPTIMAL), NaN otherwise.
    unreachable : tuple of int
        Robots with r_i + m > 0 and no path to any AP in the link graph.
    unroutable : tuple of int
        Robots whose constraint cannot be met: the unreachable ones plus those with a
        shortfall s_i > ``tol`` in the least-shortfall problem. (Where several robots share a
        bottleneck the split of the shortfall among them is not unique; the problem is
        regularised, so the split is deterministic.)
    shortfall : (N,) s_i of the least-shortfall problem (zeros when OPTIMAL).
    kkt_residual : float
        max |T* − T(λ*)| with T(λ) the closed-form primal (`primal`): the accuracy of the
        solver's primal–dual pair (OPTIMAL; NaN otherwise).
    message : str
        One line naming the robots by index.
    """

    status: ReferenceStatus
    T: FloatArray
    lam: FloatArray
    c: FloatArray
    objective: float
    unreachable: tuple[int, ...]
    unroutable: tuple[int, ...]
    shortfall: FloatArray
    kkt_residual: float
    message: str

    def raise_if_infeasible(self) -> None:
        """ValueError with ``message`` unless OPTIMAL."""
        if self.status is not ReferenceStatus.OPTIMAL:
            raise ValueError(self.message)


_PIQP = {
    "eps_abs": 1e-10,
    "eps_rel": 1e-10,
    "eps_duality_gap_abs": 1e-14,
    "eps_duality_gap_rel": 1e-12,
    "max_iter": 500,
}


def _incidence(links: Links) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """A (N × L) with c = A T − r, and B (N × L) with (B T)_i = Σ_j T_ij."""
    n, nl = links.n_robots, links.n_links
    cols = np.arange(nl)
    rr = np.flatnonzero(links.dst < n)
    A = sp.csc_matrix(
        (
            np.r_[links.reliability, -links.reliability[rr]],
            (np.r_[links.src, links.dst[rr]], np.r_[cols, rr]),
        ),
        shape=(n, nl),
    )
    B = sp.csc_matrix((np.ones(nl), (links.src, cols)), shape=(n, nl))
    return A, B


#: The duality gap at which cvxopt's answer to the least-shortfall QP is kept. It is nearly
#: an LP (Σ s, regularised by 10⁻⁶): cvxopt ends it at a singular KKT matrix, primal
#: feasible, with gaps of 1e-8–2e-7 (measured on 194 random infeasible teams of 5–30 robots:
#: 189 ended so; the Σ s of the answer within 3e-8 of PIQP's). The gap bounds the error of
#: the objective — Σ s, the restoration's progress measure, whose steps are 1e-4 — not the
#: split of a shared bottleneck, which is the solver's to choose either way.
_SHORTFALL_GAP = 1e-6

#: The solvers of :func:`solve_reference`: PIQP (the reference, through qpsolvers) and
#: cvxopt (the path an exported Robotarium submission may use: qpsolvers and PIQP are not on
#: the Robotarium's library list).
REFERENCE_SOLVERS = ("piqp", "cvxopt")


@dataclass(frozen=True, kw_only=True)
class _QPResult:
    """What :func:`solve_reference` reads of a solver's answer."""

    found: bool
    x: FloatArray
    z: FloatArray  # multipliers of the rows G x ≤ h
    status: str


def _solve(
    P: sp.csc_matrix,
    q: FloatArray,
    G: sp.csc_matrix,
    h: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    solver: str = "piqp",
    gap: float = 1e-10,
) -> _QPResult:
    """min ½xᵀPx + qᵀx s.t. Gx ≤ h, lb ≤ x ≤ ub with PIQP's sparse backend or cvxopt
    (``gap``: the duality gap at which cvxopt's answer short of its tolerances is kept)."""
    if solver == "cvxopt":
        return _solve_cvxopt(P, q, G, h, lb, ub, gap=gap)
    from qpsolvers import Problem, solve_problem  # imported on first use: keeps import light

    sol = solve_problem(Problem(P, q, G, h, lb=lb, ub=ub), solver="piqp", **_PIQP)
    return _QPResult(found=bool(sol.found), x=sol.x, z=sol.z, status=str(sol.extras["info"].status))


def _solve_cvxopt(
    P: sp.csc_matrix,
    q: FloatArray,
    G: sp.csc_matrix,
    h: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    *,
    gap: float = 1e-10,
) -> _QPResult:
    """The same QP with cvxopt's interior point (sparse, the bounds as rows).

    The status reads as PIQP's would: ``"SOLVED"`` when optimal, ``"PRIMAL_INFEASIBLE"`` when
    cvxopt certifies it or stops at a point that violates the rows, ``"UNKNOWN"`` when it
    stops at a feasible point without closing the duality gap to ``gap``.
    """
    import cvxopt
    from cvxopt import solvers

    def sparse(m: sp.spmatrix) -> cvxopt.spmatrix:
        c = sp.coo_matrix(m)
        return cvxopt.spmatrix(c.data.tolist(), c.row.tolist(), c.col.tolist(), c.shape)

    nx = q.shape[0]
    eye = sp.identity(nx, format="csc")
    g_all = sp.vstack([G, -eye, eye], format="csc")
    h_all = np.r_[h, -lb, ub]
    opts = {"show_progress": False, "abstol": 1e-12, "reltol": 1e-11, "feastol": 1e-11}
    opts["maxiters"] = 200
    res = solvers.qp(
        sparse(P), cvxopt.matrix(np.asarray(q, dtype=float)), sparse(g_all),
        cvxopt.matrix(h_all), options=opts,
    )  # fmt: skip
    x = np.array(res["x"]).reshape(-1)
    z = np.array(res["z"]).reshape(-1)[: G.shape[0]]
    status = str(res["status"])
    if status == "optimal":
        return _QPResult(found=True, x=x, z=z, status="SOLVED")
    if status == "unknown":
        # cvxopt stops short of its tolerances without a certificate. A point that meets the
        # rows to 1e-9 with a duality gap ≤ ``gap`` is kept (the gap bounds the objective's
        # error: with the routing QP's 1e-10 and P = 2w I, ‖T − T*‖ ≤ √(gap/w) ≤ 1e-5/√w); one
        # that violates the rows is read as infeasible (the least-shortfall QP then tells); a
        # feasible point with an open gap is no answer.
        viol = float(np.max(g_all @ x - h_all, initial=0.0))
        if not (np.all(np.isfinite(x)) and viol <= 1e-9):
            return _QPResult(found=False, x=x, z=z, status="PRIMAL_INFEASIBLE")
        left = res["gap"]
        if left is not None and abs(float(left)) <= gap:
            return _QPResult(found=True, x=x, z=z, status="SOLVED")
        return _QPResult(found=False, x=x, z=z, status="UNKNOWN")
    return _QPResult(found=False, x=x, z=z, status="PRIMAL_INFEASIBLE")


def _unreachable(links: Links, need: NDArray[np.bool_]) -> tuple[int, ...]:
    n, m = links.n_robots, links.n_robots + links.n_aps
    # Robot–robot links come in both directions, so reachability of an AP is connectivity;
    # join all APs into one component with a virtual hub.
    hub = m
    rows = np.r_[links.src, np.arange(n, m)]
    cols = np.r_[links.dst, np.full(links.n_aps, hub)]
    graph = sp.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(m + 1, m + 1))
    _, label = connected_components(graph, directed=False)
    dead = label[:n] != label[hub]
    return tuple(int(i) for i in np.flatnonzero(dead & need))


def _failed_reference(
    n: int, n_links: int, unreachable: tuple[int, ...], message: str
) -> ReferenceSolution:
    """A `solve_reference` answer when PIQP itself failed: every number NaN."""
    nan_n = np.full(n, np.nan)
    return ReferenceSolution(
        status=ReferenceStatus.FAILED,
        T=np.full(n_links, np.nan),
        lam=nan_n,
        c=nan_n,
        objective=float("nan"),
        unreachable=unreachable,
        unroutable=unreachable,
        shortfall=nan_n,
        kkt_residual=float("nan"),
        message=message,
    )


def solve_reference(
    links: Links,
    rates: FloatArray,
    *,
    weight: float = 1.0,
    margin: float = 0.0,
    tol: float = 1e-7,
    solver: str = "piqp",
) -> ReferenceSolution:
    """Solve the routing QP of problem (10) centrally with PIQP (sparse, through qpsolvers),
    or with cvxopt.

    Parameters
    ----------
    links : Links
    rates : (N,) r_i, finite.
    weight : float
        w > 0.
    margin : float
        m ≥ 0; the constraints are c_i ≥ m.
    tol : float
        Shortfall above which a robot is named unroutable.
    solver : {"piqp", "cvxopt"}
        PIQP (the reference) or cvxopt (numpy and cvxopt only, as on the Robotarium); both
        answer the same QPs within their tolerances (``tests/covcomm/test_routing.py``).

    Returns
    -------
    ReferenceSolution
    """
    _check_links(links)
    if solver not in REFERENCE_SOLVERS:
        raise ValueError(f"solver={solver!r} must be one of {list(REFERENCE_SOLVERS)}")
    w = _check_weight(weight)
    n, nl = links.n_robots, links.n_links
    rates = _check_vector("rates", rates, n)
    _check_finite("rates", rates)
    if not (np.isfinite(margin) and margin >= 0):
        raise ValueError(f"routing.margin must be >= 0, got {margin}")
    need = rates + margin
    unreachable = _unreachable(links, need > 0)
    A, B = _incidence(links)
    nan_n = np.full(n, np.nan)
    if not unreachable:
        sol = _solve(
            2.0 * w * sp.identity(nl, format="csc"),
            np.zeros(nl),
            sp.vstack([-A, B], format="csc"),
            np.r_[-need, np.ones(n)],
            np.zeros(nl),
            np.ones(nl),
            solver,
        )
        status = sol.status
        if sol.found:
            T = np.clip(sol.x, 0.0, 1.0)
            lam = np.maximum(sol.z[:n], 0.0)
            return ReferenceSolution(
                status=ReferenceStatus.OPTIMAL,
                T=T,
                lam=lam,
                c=_constraint(links, T, rates),
                objective=float(-w * T @ T),
                unreachable=(),
                unroutable=(),
                shortfall=np.zeros(n),
                kkt_residual=float(np.abs(T - _primal(links, lam, 2.0 * w)).max(initial=0.0)),
                message=f"optimal: {n} robots, {nl} links",
            )
        if "PRIMAL_INFEASIBLE" not in str(status):
            return _failed_reference(
                n, nl, (), f"{solver} failed on the routing QP ({n} robots, {nl} links): {status}"
            )
    # Least shortfall: minimise Σ s + δ/2 (‖T‖² + ‖s‖²) s.t. A T + s ≥ r + m, B T ≤ 1, bounds.
    delta = 1e-6
    eye_n = sp.identity(n, format="csc")
    sol = _solve(
        delta * sp.identity(nl + n, format="csc"),
        np.r_[np.zeros(nl), np.ones(n)],
        sp.vstack([sp.hstack([-A, -eye_n]), sp.hstack([B, sp.csc_matrix((n, n))])], format="csc"),
        np.r_[-need, np.ones(n)],
        np.zeros(nl + n),
        np.r_[np.ones(nl), np.maximum(need, 0.0) + 1.0],
        solver,
        gap=_SHORTFALL_GAP,
    )
    if not sol.found:
        no_path = f"; robots {list(unreachable)} have no path to an access point"
        return _failed_reference(
            n,
            nl,
            unreachable,
            f"{solver} failed on the shortfall QP: {sol.status}" + (no_path if unreachable else ""),
        )
    T = np.clip(sol.x[:nl], 0.0, 1.0)
    short = np.maximum(sol.x[nl:], 0.0)
    short_set = set(np.flatnonzero(short > tol).tolist())
    unroutable = tuple(sorted(short_set | set(unreachable)))
    parts = []
    if unreachable:
        parts.append(f"robots {list(unreachable)} have no path to any access point")
    others = [i for i in unroutable if i not in unreachable]
    if others:
        parts.append(
            f"robots {others} cannot route their rates (shortfall "
            + ", ".join(f"{i}: {short[i]:.3g}" for i in others)
            + ")"
        )
    if not parts:  # the solver said infeasible but the shortfall is within tol
        parts.append(f"infeasible within tol={tol}: max shortfall {short.max():.3g}")
    return ReferenceSolution(
        status=ReferenceStatus.INFEASIBLE,
        T=T,
        lam=nan_n,
        c=_constraint(links, T, rates),
        objective=float("nan"),
        unreachable=unreachable,
        unroutable=unroutable,
        shortfall=short,
        kkt_residual=float("nan"),
        message="routing infeasible: " + "; ".join(parts),
    )
