"""The per-robot motion QP (paper eq. 22–24) and its damped BFGS curvature model.

Each robot i that may move solves, in its step δ = x_i(t_{k+1}) − x_i(t_k),

    maximise    ∇_{x_i}Hᵀ δ − ½ δᵀ M_i δ                         (eq. 24, M_i = −H^k ≻ 0)
    subject to  c_i + ∇_{x_i}c_iᵀ δ ≥ 0                          (eq. 23, linearised c_i)
                u_kᵀ δ ≤ σ cos(π/P),  k = 1..P                   (trust region ‖δ‖ ≤ σ as the
                                                                  inscribed regular P-gon)
                n_eᵀ (x_i + δ) ≤ b_e                             (x_i + δ ∈ F_i, eq. 20–21)
                ‖x_i + δ − a_k‖ ≥ R_ap  (tangent halfspace)      (AP keep-out, beyond the paper)
                c_j + ∇_{x_i}c_jᵀ δ ≥ 0 for neighbours j         (optional: protect neighbours)

An infeasible or failed QP leaves the robot still and is counted; it never raises and never
returns NaN. The polygon is inscribed, so ‖δ‖ ≤ σ holds exactly whatever the solver's
tolerance.

*Solvers* (``MotionOptions.solver``). ``"exact"`` (default) solves every robot's QP at once,
vectorised, from the finite characterisation of a strictly convex QP in two variables: its
minimiser is the unconstrained one, or the minimiser on one constraint line, or the
intersection of two constraint lines, and the feasible candidate of least cost is the solution
(exact up to rounding). Rows that cannot bind inside the trust polygon (``h_r ≥ σ‖g_r‖``: the
polygon lies in the disc of radius σ) are dropped, which is exact. The polygon-only problem is
solved first for every robot — the M-metric projection of the unconstrained step onto the
regular polygon: the step itself if inside, else the best of the P clamped edge projections —
and only robots whose other rows that answer violates go on to the enumeration, where one of
those rows must bind (otherwise the polygon-only answer would be optimal): for each row, the
minimiser along its line clipped to the chord the polygon cuts from it (one row binding, with
or without a face), and each pair of rows' intersection (two rows binding). ``"piqp"``
solves each robot's QP with a fresh PIQP dense solver and is the reference. Recovering robots
get the same staged attempts from both. "exact" is about an order of magnitude faster for the
paper's team (``docs/performance.md``); the statuses agree, and so do the steps, to ~1e-7 σ
on random ill-conditioned instances
(``tests/covcomm/test_motion_solver.py``; where they differ
"exact" has the lower cost, or PIQP's answer violates a row). "exact" also solves degenerate
but feasible QPs (δ = 0 on the boundary of several rows) that an interior point struggles to
certify, and it is stateless and deterministic. Hence the default.

*Recovery* (option): a robot found outside F_i or an AP keep-out (possible under real
dynamics, never in the kinematic world) may step back: each violated row's right-hand side is
raised to −σ/2 at most, so the QP asks for an improvement of up to half a trust region per step
instead of the impossible full return, and the robot moves even when c_i < 0 (then only with
∇c_iᵀ δ ≥ 0, i.e. without making its own constraint worse).

The curvature model M_i is a Powell-damped BFGS update of the negated Hessian of H in x_i,
with its eigenvalues clamped to [hessian_min, hessian_max]: raw BFGS on steps of ≤ σ, whose
gradient change includes the neighbours' motion, reaches condition numbers of 1e5 and breaks the
QP.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from covcomm import proximity
from covcomm.geometry import SafeCells
from covcomm.numeric import as_complex

__all__ = [
    "MotionOptions",
    "MotionStatus",
    "MotionPlan",
    "NeighbourConstraints",
    "plan_steps",
    "bfgs_update",
    "clamp_eigenvalues",
    "trust_polygon",
]


_SOLVERS = ("exact", "piqp")


class MotionStatus(enum.IntEnum):
    """Outcome of a robot's motion step."""

    STATIONARY = 0  # Algorithm 1: c_i < 0 (or below the resume threshold), stays still
    MOVED = 1  # QP solved, step applied
    INFEASIBLE = 2  # QP infeasible: stays still
    FAILED = 3  # solver failure or non-finite result: stays still
    RECOVERY = 4  # outside its safe set, stepped back toward it


# The statuses as plain ints for the vectorised paths (enum attribute access is slow).
_STATIONARY, _MOVED, _INFEASIBLE, _FAILED, _RECOVERY = (int(s) for s in MotionStatus)


@dataclass(frozen=True, kw_only=True)
class MotionOptions:
    """Configuration of the motion layer (see the scenario's ``[motion]`` section).

    Attributes
    ----------
    trust_region_m : σ, m
    safety_margin_m : ρ, m
    ap_keepout_m : radius the controlled point keeps from every AP centre, m
    protect_neighbours : keep the neighbours' linearised constraints too (a remedy beyond the paper)
    recovery : step back into F_i / out of a keep-out when found outside
    polygon_sides : P, sides of the inscribed trust-region polygon
    tolerance_m : every safety row is tightened by this, so solver tolerance never lets a
        robot end outside its cell
    solver : "exact" (vectorised enumeration, the default) or "piqp" (one PIQP solve per
        robot); see the module docstring
    """

    trust_region_m: float
    safety_margin_m: float
    ap_keepout_m: float
    protect_neighbours: bool = False
    recovery: bool = False
    polygon_sides: int = 16
    tolerance_m: float = 1e-9
    solver: str = "exact"

    def __post_init__(self) -> None:
        if not self.trust_region_m > 0:
            raise ValueError(f"trust_region_m must be positive, got {self.trust_region_m}")
        if self.polygon_sides < 3:
            raise ValueError(f"polygon_sides must be >= 3, got {self.polygon_sides}")
        if self.solver not in _SOLVERS:
            raise ValueError(f"solver must be one of {list(_SOLVERS)}, got {self.solver!r}")


@dataclass(frozen=True, eq=False)
class NeighbourConstraints:
    """Linearised constraints of neighbours j that robot i keeps: c_j + g · δ_i ≥ 0.

    Attributes
    ----------
    robot : (P,) int, the robot i whose QP gets the row
    value : (P,) c_j
    gradient : (P, 2) ∇_{x_i} c_j
    """

    robot: np.ndarray
    value: np.ndarray
    gradient: np.ndarray


@dataclass(frozen=True, eq=False)
class MotionPlan:
    """Steps of all robots for one control period.

    Attributes
    ----------
    steps : (N, 2) m, δ_i (zero for robots that stay)
    status : (N,) MotionStatus codes
    """

    steps: np.ndarray
    status: np.ndarray

    @cached_property
    def moving(self) -> np.ndarray:
        """(N,) bool: the robot takes a step (moved or recovering); computed once per plan
        (the loop asks for it several times per step), hence read-only."""
        moving = (self.status == _MOVED) | (self.status == _RECOVERY)
        moving.flags.writeable = False
        return moving

    @property
    def n_infeasible(self) -> int:
        return int(np.count_nonzero(self.status == MotionStatus.INFEASIBLE))

    @property
    def n_failed(self) -> int:
        return int(np.count_nonzero(self.status == MotionStatus.FAILED))


def trust_polygon(radius_m: float, sides: int) -> tuple[np.ndarray, np.ndarray]:
    """Halfspaces (U, h) of the regular ``sides``-gon inscribed in the circle of ``radius_m``.

    Examples
    --------
    >>> u, h = trust_polygon(1.0, 4)
    >>> np.round(h, 12).tolist() == [round(np.sqrt(0.5), 12)] * 4
    True
    """
    th = 2.0 * np.pi * np.arange(sides) / sides
    u = np.column_stack([np.cos(th), np.sin(th)])
    return u, np.full(sides, radius_m * np.cos(np.pi / sides))


def clamp_eigenvalues(m: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Symmetric (N, 2, 2) matrices with their eigenvalues clipped to [lo, hi].

    A symmetric 2 × 2 matrix [[a, b], [b, c]] acts on z = x + iy as z ↦ α z + β z̄ with
    α = (a + c)/2 and β = (a − c)/2 + i b; its eigenvalues are α ± |β| and scaling β keeps
    its eigenvectors, so clipping is α' = (w₊' + w₋')/2, β' = β (w₊' − w₋')/(w₊ − w₋).
    Used on ½(M + Mᵀ).
    """
    m = np.asarray(m, dtype=float)
    alpha = 0.5 * (m[:, 0, 0] + m[:, 1, 1])
    beta = 0.5 * (m[:, 0, 0] - m[:, 1, 1]) + 0.5j * (m[:, 0, 1] + m[:, 1, 0])
    return _clamp(alpha, beta, lo, hi)


def _clamp(alpha: np.ndarray, beta: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """`clamp_eigenvalues` of the matrices z ↦ α z + β z̄, as (N, 2, 2).

    The diagonal is α' ± Re β'; the smaller of the two is formed as the determinant
    identity (w₊' w₋' + (Im β')²) / (α' + |Re β'|), without cancellation (lo > 0).
    """
    r = np.abs(beta)
    w_hi = np.minimum(np.maximum(alpha + r, lo), hi)
    w_lo = np.minimum(np.maximum(alpha - r, lo), hi)
    beta = beta * ((w_hi - w_lo) / np.where(r > 0, r + r, 1.0))
    off = beta.imag
    big = 0.5 * (w_hi + w_lo) + np.abs(beta.real)
    small = (w_hi * w_lo + off * off) / big
    pos = beta.real >= 0
    out = np.empty((alpha.size, 2, 2))
    out[:, 0, 0] = np.where(pos, big, small)
    out[:, 1, 1] = np.where(pos, small, big)
    out[:, 0, 1] = out[:, 1, 0] = off
    return out


def bfgs_update(
    m: np.ndarray,
    step: np.ndarray,
    grad_change: np.ndarray,
    *,
    lo: float,
    hi: float,
    min_step_m: float = 1e-12,
) -> np.ndarray:
    """Powell-damped BFGS update of M ≈ −∇²H, vectorised over robots.

    Parameters
    ----------
    m : (N, 2, 2) current M_i (symmetric positive definite)
    step : (N, 2) s_i = x_i(t_k) − x_i(t_{k−1}), m
    grad_change : (N, 2) ∇H(t_k) − ∇H(t_{k−1}) in x_i; y = −grad_change for the minimised −H
    lo, hi : eigenvalue clamp of the result

    Robots whose step is below ``min_step_m`` keep their matrix bit for bit (it was clamped
    when it was made); if no robot moved, ``m`` itself is returned. Vectors are complex numbers
    and symmetric matrices the pairs (α, β) of `clamp_eigenvalues` (M is taken symmetric);
    the outer product u uᵀ is (|u|²/2, u²/2).
    """
    m = np.asarray(m, dtype=float)
    s = as_complex(step)
    moved = np.abs(s) > min_step_m
    if not np.count_nonzero(moved):
        return m
    alpha = 0.5 * (m[:, 0, 0] + m[:, 1, 1])
    beta = 0.5 * (m[:, 0, 0] - m[:, 1, 1]) + 0.5j * (m[:, 0, 1] + m[:, 1, 0])
    y = -as_complex(grad_change)
    sc = s.conjugate()
    ms = alpha * s + beta * sc
    sms = (sc * ms).real
    sy = (sc * y).real
    update = moved & (sms > 0)
    # Powell damping keeps sᵀr ≥ 0.2 sᵀMs, hence the update positive definite.
    damp = update & (sy < 0.2 * sms)  # there sms − sy ≥ 0.8 sms > 0
    theta = np.where(damp, 0.8 * sms / np.where(damp, sms - sy, 1.0), 1.0)
    r = theta * y + (1.0 - theta) * ms  # not y + (1 − θ)(Ms − y): θ may be ~1e-8
    sr = (sc * r).real
    ok = update & (sr > 0)
    # M − (Ms)(Ms)ᵀ/sᵀMs + r rᵀ/sᵀr.
    inv_sms = np.where(ok, 0.5 / np.where(ok, sms, 1.0), 0.0)
    inv_sr = np.where(ok, 0.5 / np.where(ok, sr, 1.0), 0.0)
    alpha = alpha - (ms.real**2 + ms.imag**2) * inv_sms + (r.real**2 + r.imag**2) * inv_sr
    beta = beta - ms * ms * inv_sms + r * r * inv_sr
    out = _clamp(alpha, beta, lo, hi)
    if not moved.all():
        out[~moved] = m[~moved]
    return out


def _solve_qp(
    p: np.ndarray, c: np.ndarray, g: np.ndarray, h: np.ndarray, sigma: float
) -> tuple[Any, np.ndarray]:
    """min ½ δᵀPδ + cᵀδ s.t. Gδ ≤ h with a fresh PIQP dense solver.

    The problem is solved in units of the trust region (δ = σ z) with the objective divided
    by |c|σ, so PIQP's absolute tolerances act relative to the problem's own scale: in metres
    the whole objective is only |∇H|σ ~ 1e-7 and the default tolerances would stop far from
    the optimum. The divisor is at least 1e-6 of the quadratic term's scale ‖P‖σ²: with ∇H = 0
    (a recovering robot on a plateau of H) the quotient by |c|σ alone made P 1e294 and PIQP
    called a feasible QP infeasible.

    A fresh set-up costs ~5 µs more than updating a reused one, but a reused solver carries
    state (scaling, warm start) from the previous robot's problem, and Algorithm 1's c_i ≥ 0
    test turns round-off differences into different trajectories: a fresh solver makes runs
    bitwise reproducible.

    PIQP is imported here, on first use: the default "exact" path needs numpy alone (an
    exported Robotarium submission carries this module without PIQP).
    """
    import piqp

    quad = float(np.abs(p).max()) * sigma * sigma
    f_scale = max(float(np.linalg.norm(c)) * sigma, 1e-6 * quad, 1e-300)
    solver = piqp.DenseSolver()
    solver.settings.eps_abs = 1e-10
    solver.settings.eps_rel = 1e-10
    solver.settings.eps_duality_gap_abs = 1e-12
    solver.settings.eps_duality_gap_rel = 1e-12
    solver.settings.max_iter = 200
    solver.setup(
        np.asfortranarray(p * (sigma * sigma / f_scale)),
        c * (sigma / f_scale),
        None,
        None,
        np.asfortranarray(g),
        None,
        h / sigma,
    )
    status = solver.solve()
    z = np.array(solver.result.x)
    if status == piqp.PIQP_MAX_ITER_REACHED and np.all(np.isfinite(z)):
        # Degenerate rows (a neighbour at c_j = 0 puts δ = 0 on its boundary) can keep the
        # interior point from certifying optimality; a feasible last iterate is kept.
        if np.max(g @ z - h / sigma) <= 1e-9:
            status = piqp.PIQP_SOLVED
    return status, z * sigma


def _safety_rhs(
    slack: np.ndarray, extra: np.ndarray, tol: float, recovery: bool, sigma: float
) -> np.ndarray:
    """Right-hand sides of the safety rows n·δ ≤ rhs from their slack (b − n·x, m).

    - inside with room for the braking margin ``extra``: rhs = slack − extra − tol;
    - inside but within the braking distance: rhs = 0 (do not approach the boundary);
    - outside (slack < 0): the faithful QP keeps rhs = slack (infeasible beyond one trust
      region); with recovery the row asks for at most σ/2 of improvement per step.
    """
    rhs = slack - extra - tol
    braking = (rhs < 0) & (slack >= 0)
    rhs[braking] = 0.0
    out = slack < 0
    rhs[out] = np.maximum(slack[out], -0.5 * sigma) - tol if recovery else slack[out] - tol
    return rhs


@dataclass(frozen=True, eq=False)
class _Polygon:
    """The trust polygon of (σ, P) in the forms the exact solver uses (cached).

    Points are complex numbers x + iy; a row g·δ ≤ h is Re(ḡ δ) ≤ h.
    """

    u: np.ndarray  # (P,) complex face normals
    h: float  # face offset σ cos(π/P)
    start: np.ndarray  # (P,) complex vertex at the start of face k (counter-clockwise)
    side: np.ndarray  # (P,) complex end vertex − start vertex
    # Products with (g_x, g_y, M00, M01, M10, M11) per robot give, per face k with start a
    # and side d (M taken symmetric): columns 0..P−1 f(a) = ½ aᵀMa − gᵀa, P..2P−1
    # dᵀ(g − M a), 2P..3P−1 ½ dᵀ M d.
    basis: np.ndarray  # (6, 3P)


_polygons: dict[tuple[float, int], _Polygon] = {}


def _polygon(sigma: float, sides: int) -> _Polygon:
    poly = _polygons.get((sigma, sides))
    if poly is None:
        u, h = trust_polygon(sigma, sides)
        ang = np.pi * (2.0 * np.arange(sides) - 1.0) / sides
        a = sigma * np.exp(1j * ang)
        d = sigma * np.exp(1j * (ang + 2.0 * np.pi / sides)) - a
        ax, ay, dx, dy = a.real, a.imag, d.real, d.imag
        zero = np.zeros(sides)
        half_cross = 0.5 * (dx * ay + dy * ax)
        basis = np.concatenate(
            [
                np.stack([-ax, -ay, 0.5 * ax * ax, 0.5 * ax * ay, 0.5 * ax * ay, 0.5 * ay * ay]),
                np.stack([dx, dy, -ax * dx, -half_cross, -half_cross, -ay * dy]),
                np.stack([zero, zero, 0.5 * dx * dx, 0.5 * dx * dy, 0.5 * dx * dy, 0.5 * dy * dy]),
            ],
            axis=1,
        )
        if len(_polygons) > 16:
            _polygons.clear()
        poly = _polygons[(sigma, sides)] = _Polygon(
            u=u[:, 0] + 1j * u[:, 1], h=float(h[0]), start=a, side=d, basis=basis
        )
    return poly


def plan_steps(
    *,
    positions: np.ndarray,
    grad_coverage: np.ndarray,
    curvature: np.ndarray,
    constraint: np.ndarray,
    grad_constraint: np.ndarray,
    allowed: np.ndarray,
    safe: SafeCells,
    access_points: np.ndarray,
    options: MotionOptions,
    neighbours: NeighbourConstraints | None = None,
    extra_margin_m: np.ndarray | None = None,
) -> MotionPlan:
    """Solve every robot's motion QP (eq. 22) for this control period.

    Parameters
    ----------
    positions : (N, 2) m, x_i(t_k)
    grad_coverage : (N, 2) ∇_{x_i}H
    curvature : (N, 2, 2) M_i ≻ 0, the model's negated Hessian
    constraint : (N,) c_i(x(t_k), T(t_k))
    grad_constraint : (N, 2) ∇_{x_i}c_i
    allowed : (N,) bool, Algorithm 1's test (c_i ≥ 0, with any hysteresis applied)
    safe : SafeCells of the current tessellation (ρ already applied)
    access_points : (K, 2) m
    options : MotionOptions
    neighbours : rows c_j + ∇_{x_i}c_jᵀ δ ≥ 0 to add (``protect_neighbours``)
    extra_margin_m : (N,) m, extra inward shift of every safety row of robot i (braking)

    Returns
    -------
    MotionPlan
    """
    x = np.asarray(positions, dtype=float)
    n = x.shape[0]
    sigma = options.trust_region_m
    tol = options.tolerance_m
    allowed = np.asarray(allowed, dtype=bool)
    if options.solver == "piqp":
        return _plan_piqp(
            x,
            grad_coverage,
            curvature,
            constraint,
            grad_constraint,
            allowed,
            safe,
            access_points,
            options,
            neighbours,
            extra_margin_m,
        )
    if not (options.recovery or np.count_nonzero(allowed)):
        return _stationary(n)  # Algorithm 1: no robot may move, none recovers; no QP to solve
    xz = as_complex(x)
    cell = safe.cell
    # Safety rows Re(ḡ δ) ≤ rhs: F_i halfspaces (slack = b − n·x), then the AP tangent
    # halfspaces of APs the robot could reach this step.
    normal = as_complex(safe.normal)
    f_slack = safe.offset - (normal.conjugate() * xz[cell]).real
    ap = np.asarray(access_points, dtype=float).reshape(-1, 2)
    extra = None if extra_margin_m is None else np.asarray(extra_margin_m, dtype=float)
    near_i, near_rel, near_d = _near_access_points(x, ap, options.ap_keepout_m + 4.0 * sigma, extra)
    slack = np.concatenate([f_slack, near_d - options.ap_keepout_m])
    safety_rob = np.concatenate([cell, near_i])
    outside = np.zeros(n, dtype=bool)
    neg = slack < 0
    if np.count_nonzero(neg):
        outside[safety_rob[neg]] = True
    recovering = outside & options.recovery
    run = allowed | recovering
    if not np.count_nonzero(run):
        return _stationary(n)
    safety_g = np.concatenate([normal, near_rel / -np.maximum(near_d, 1e-12)])
    extra_rows = np.zeros(slack.size) if extra_margin_m is None else extra[safety_rob]
    safety_h = _safety_rhs(slack, extra_rows, tol, options.recovery, sigma)

    # Communication rows: own (allowed: c_i + ∇c_iᵀδ ≥ 0; recovering with c_i < 0: do not
    # make c_i worse), then the neighbours' (protect_neighbours).
    own_h = np.where(allowed, np.maximum(np.asarray(constraint, dtype=float), 0.0), 0.0)
    rob = [safety_rob, np.arange(n)]
    g_rows = [safety_g, -as_complex(grad_constraint)]
    h_rows = [safety_h, own_h]
    if neighbours is not None and neighbours.robot.size:
        rob.append(np.asarray(neighbours.robot))
        g_rows.append(-as_complex(neighbours.gradient))
        h_rows.append(np.maximum(np.asarray(neighbours.value, dtype=float), 0.0))
    poly = _polygon(sigma, options.polygon_sides)
    coef = np.concatenate(
        [np.asarray(grad_coverage, dtype=float), np.asarray(curvature, dtype=float).reshape(n, 4)],
        axis=1,
    )
    steps, status = _solve_exact(
        run, np.concatenate(rob), np.concatenate(g_rows), np.concatenate(h_rows), coef, poly, sigma
    )
    if np.count_nonzero(recovering):
        # Recovering robots whose QP failed: safety first — without the communication rows,
        # then asking less of each row (as the PIQP path).
        retry = recovering & (status != _MOVED)
        for rhs in (safety_h, np.maximum(slack, -0.25 * sigma) - tol):
            if not np.count_nonzero(retry):
                break
            s2, st2 = _solve_exact(retry, safety_rob, safety_g, rhs, coef, poly, sigma)
            steps[retry], status[retry] = s2[retry], st2[retry]
            retry &= status != _MOVED
        status[(status == _MOVED) & recovering] = _RECOVERY
    return MotionPlan(steps=steps.view(np.float64).reshape(n, 2), status=status)


#: Robot–AP tables up to this many entries are computed whole; larger ones from k-d trees.
_DENSE_AP_MAX = 16384


def _near_access_points(
    x: np.ndarray, ap: np.ndarray, reach: float, extra: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (robot, AP) pairs closer than ``reach`` (+ ``extra[i]``), in row-major order: the
    robots (P,), the offsets x_i − a_k as complex numbers (P,) and their lengths (P,) m.

    Small tables are computed whole; above :data:`_DENSE_AP_MAX` entries the candidates come
    from k-d trees (:mod:`covcomm.proximity`) and get the same arithmetic: the same pairs,
    values and order, bit for bit.
    """
    xz, apz = as_complex(x), as_complex(ap)
    dense = x.shape[0] * ap.shape[0] <= _DENSE_AP_MAX or not np.isfinite(x).all()
    if not dense and extra is not None:
        dense = not np.isfinite(extra).all()
    if dense:
        rel = xz[:, None] - apz[None, :]
        dist = np.abs(rel)
        near = dist < (reach if extra is None else reach + extra[:, None])
        return near.nonzero()[0], rel[near], dist[near]
    widest = reach if extra is None or extra.size == 0 else reach + max(float(extra.max()), 0.0)
    i, k = proximity.pairs_within(x, ap, widest)
    rel = xz[i] - apz[k]
    dist = np.abs(rel)
    near = dist < (reach if extra is None else reach + extra[i])
    return i[near], rel[near], dist[near]


def _stationary(n: int) -> MotionPlan:
    """The plan of a control period in which no robot solves its QP: all stay."""
    return MotionPlan(steps=np.zeros((n, 2)), status=np.full(n, _STATIONARY, dtype=np.int8))


#: Rows are satisfied within this fraction of σ‖g‖ (rounding only: the safety rows are
#: tightened by ``tolerance_m`` already).
_ROW_TOL = 2e-12


def _solve_exact(
    run: np.ndarray,
    rob: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    coef: np.ndarray,
    poly: _Polygon,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimisers of ½δᵀMδ − ∇Hᵀδ over the trust polygon and the rows Re(ḡ δ) ≤ h of
    the robots with ``run`` (module docstring).

    ``coef`` holds (∇H_x, ∇H_y, M00, M01, M10, M11) per robot. Returns the steps as (N,)
    complex and the statuses (N,).
    """
    n = run.size
    status = np.full(n, _STATIONARY, dtype=np.int8)
    steps = np.zeros(n, dtype=np.complex128)
    gx, gy, a, c = coef[:, 0], coef[:, 1], coef[:, 2], coef[:, 5]
    b = 0.5 * (coef[:, 3] + coef[:, 4])
    det = a * c - b * b
    ok = run & (a > 0) & (det > 0) & np.isfinite(det + gx + gy)
    gn = np.abs(g)
    with np.errstate(invalid="ignore"):  # inf · 0 is the NaN looked for
        bad = np.isnan(gn * 0.0 + h)  # a NaN or infinite row normal, or a NaN right-hand side
    if np.count_nonzero(bad):
        ok[rob[bad]] = False
    status[run & ~ok] = _FAILED
    if not np.count_nonzero(ok):
        return steps, status
    # Rows that can bind inside the polygon (it lies in the disc of radius σ).
    keep = ok[rob] & (h < sigma * gn)
    rob, g, h, gn = rob[keep], g[keep], h[keep], gn[keep]
    with np.errstate(divide="ignore", invalid="ignore"):
        # Unconstrained minimiser δ* = M⁻¹ ∇H; inside the polygon it is the answer, else the
        # best M-metric projection onto a face a_k + τ d_k, τ ∈ [0, 1].
        dstar = ((c * gx - b * gy) + 1j * (a * gy - b * gx)) / det
        inside = (dstar[:, None] * poly.u.conjugate()).real.max(axis=1) <= poly.h
        sides = poly.u.size
        prod = _rows_product(coef, poly.basis)
        fa, num, hdmd = prod[:, :sides], prod[:, sides : 2 * sides], prod[:, 2 * sides :]
        tau = np.minimum(np.maximum(0.5 * num / hdmd, 0.0), 1.0)
        k = (fa - tau * (num - tau * hdmd)).argmin(axis=1)
        tk = tau.ravel()[np.arange(0, n * sides, sides) + k]
        step = np.where(inside, dstar, poly.start[k] + tk * poly.side[k])
    # Robots whose other rows that step violates: enumerate (one of those rows binds).
    viol = (g.conjugate() * step[rob]).real - h > _ROW_TOL * sigma * gn
    solved = ok.copy()
    if np.count_nonzero(viol):
        hard = np.zeros(n, dtype=bool)
        hard[rob[viol]] = True
        hard = hard.nonzero()[0]
        step[hard], found = _enumerate(hard, rob, g, h, gn, coef, a, b, c, poly, sigma)
        solved[hard] = found
    steps[solved] = step[solved]
    status[ok] = np.where(solved[ok], _MOVED, _INFEASIBLE)
    return steps, status


#: Products are split so that rows × columns × inner dimension stays below this: OpenBLAS
#: multithreads larger ones, which on a busy 2-core machine was measured to stall.
_BLAS_SINGLE = 200_000


def _rows_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b in row blocks below `_BLAS_SINGLE`."""
    inner, cols = b.shape
    block = max(1, _BLAS_SINGLE // (inner * cols))
    if a.shape[0] <= block:
        return a @ b
    out = np.empty((a.shape[0], cols))
    for k in range(0, a.shape[0], block):
        np.matmul(a[k : k + block], b, out=out[k : k + block])
    return out


def _enumerate(
    hard: np.ndarray,
    rob: np.ndarray,
    g: np.ndarray,
    h: np.ndarray,
    gn: np.ndarray,
    coef: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    poly: _Polygon,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Candidates of the robots ``hard`` on which one of their rows binds; the feasible one of
    least cost. Returns the steps (complex) and whether a feasible candidate exists.

    If row r binds and no other row does, the minimiser lies on line r inside the polygon and
    is the 1-D minimiser along the line clipped to the segment the polygon cuts from it (which
    covers a polygon face binding too); if two rows bind it is their intersection. So the
    candidates are one clipped minimiser per row and one intersection per pair of rows.
    """
    nh = hard.size
    slot_of = np.full(a.size, -1)
    slot_of[hard] = np.arange(nh)
    slot = slot_of[rob]
    mine = slot >= 0
    slot, g, h, gn = slot[mine], g[mine], h[mine], gn[mine]
    order = np.argsort(slot, kind="stable")
    slot, g, h, gn = slot[order], g[order], h[order], gn[order]
    counts = np.bincount(slot, minlength=nh)
    rank = np.arange(slot.size) - (np.cumsum(counts) - counts)[slot]
    width = int(counts.max())
    # Padded tables: absent rows are 0·δ ≤ inf (always satisfied, no candidates).
    tg = np.zeros((nh, width), dtype=np.complex128)
    th = np.full((nh, width), np.inf)
    tt = np.zeros((nh, width))
    tg[slot, rank], th[slot, rank], tt[slot, rank] = g, h, _ROW_TOL * sigma * gn
    grad = (coef[hard, 0] + 1j * coef[hard, 1])[:, None]
    alpha = (0.5 * (a[hard] + c[hard]))[:, None]  # M z = α z + β z̄ for symmetric M
    beta = (0.5 * (a[hard] - c[hard]) + 1j * b[hard])[:, None]
    u_conj = poly.u.conjugate()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # Row r alone: the minimiser on its line δ = p + t v, p = h g/‖g‖², v = i g, at
        # t = Re(v̄ (∇H − M p)) / Re(v̄ M v) (not δ* − …, which cancels when δ* is far),
        # clipped to the polygon: face k, Re(ū_k (p + t v)) ≤ h_P, bounds t by
        # (h_P − Re(ū_k p)) / Re(ū_k v) from above where Re(ū_k v) > 0, from below where < 0.
        p = (th / (tg.real**2 + tg.imag**2)) * tg
        v = 1j * tg
        vc = v.conjugate()
        t = (vc * (grad - alpha * p - beta * p.conjugate())).real / (
            vc * (alpha * v + beta * vc)
        ).real
        q = (v[:, :, None] * u_conj).real  # (nh, W, P)
        room = poly.h - (p[:, :, None] * u_conj).real
        bound = room / q
        t_hi = np.where(q > 0, bound, np.inf).min(axis=2)
        t_lo = np.where(q < 0, bound, -np.inf).max(axis=2)
        # A line parallel to a face (q = 0: an arena wall and the face at the same angle)
        # outside it misses the polygon; so does one whose segment is empty.
        miss = ((q == 0) & (room < 0)).any(axis=2) | ~(t_lo <= t_hi)
        z = p + np.minimum(np.maximum(t, t_lo), np.where(miss, np.nan, t_hi)) * v
        feas = np.isfinite(z)  # NaN: padding, or no candidate
        if width > 1:
            # Two lines Re(ḡ₁ z) = h₁, Re(ḡ₂ z) = h₂: z = i (h₂ g₁ − h₁ g₂) / Im(ḡ₁ g₂).
            ri, si = _pairs(width)
            g1, g2, h1, h2 = tg[:, ri], tg[:, si], th[:, ri], th[:, si]
            cross = 1j * (h2 * g1 - h1 * g2) / (g1.conjugate() * g2).imag
            in_poly = (cross[:, :, None] * u_conj).real.max(axis=2) <= poly.h * (1.0 + _ROW_TOL)
            z = np.concatenate([z, cross], axis=1)
            feas = np.concatenate([feas, in_poly], axis=1)
            # Every row (a single row's own candidate lies on it, to rounding).
            feas &= (
                (z[:, :, None] * tg.conjugate()[:, None, :]).real - th[:, None, :] <= tt[:, None, :]
            ).all(axis=2)
        cost = (
            0.5 * (z.conjugate() * (alpha * z + beta * z.conjugate())).real
            - (grad.conjugate() * z).real
        )
        cost = np.where(feas, cost, np.inf)
    best = cost.argmin(axis=1)
    rows = np.arange(nh)
    found = np.isfinite(cost[rows, best])
    step = np.where(found, z[rows, best], 0.0)
    # The polygon rows bound the step; guard against the rounding residue they were allowed.
    excess = (step[:, None] * u_conj).real.max(axis=1) - poly.h
    return step * (poly.h / (poly.h + np.maximum(excess, 0.0))), found


_pair_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pairs(width: int) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs r < s of ``width`` rows (cached)."""
    pairs = _pair_cache.get(width)
    if pairs is None:
        pairs = _pair_cache[width] = np.triu_indices(width, 1)
    return pairs


def _plan_piqp(
    x: np.ndarray,
    grad_coverage: np.ndarray,
    curvature: np.ndarray,
    constraint: np.ndarray,
    grad_constraint: np.ndarray,
    allowed: np.ndarray,
    safe: SafeCells,
    access_points: np.ndarray,
    options: MotionOptions,
    neighbours: NeighbourConstraints | None,
    extra_margin_m: np.ndarray | None,
) -> MotionPlan:
    """One fresh PIQP solve per robot and attempt (the reference solver)."""
    import piqp

    n = x.shape[0]
    sigma = options.trust_region_m
    u_poly, h_poly = trust_polygon(sigma, options.polygon_sides)
    extra = np.zeros(n) if extra_margin_m is None else np.asarray(extra_margin_m, dtype=float)
    tol = options.tolerance_m

    # Safety rows n·δ ≤ rhs: F_i halfspaces (slack = b − n·x) and AP tangent halfspaces.
    f_slack = safe.offset - np.einsum("ej,ej->e", safe.normal, x[safe.cell])
    ap = np.asarray(access_points, dtype=float).reshape(-1, 2)
    diff = x[:, None, :] - ap[None, :, :]
    dist = np.linalg.norm(diff, axis=2)
    near_i, near_k = np.nonzero(dist < options.ap_keepout_m + extra[:, None] + 4.0 * sigma)
    ap_dir = diff[near_i, near_k] / np.maximum(dist[near_i, near_k], 1e-12)[:, None]
    ap_slack = dist[near_i, near_k] - options.ap_keepout_m
    rhs_f = _safety_rhs(f_slack, extra[safe.cell], tol, options.recovery, sigma)
    rhs_ap = _safety_rhs(ap_slack, extra[near_i], tol, options.recovery, sigma)

    outside = np.zeros(n, dtype=bool)
    np.logical_or.at(outside, safe.cell, f_slack < 0)
    np.logical_or.at(outside, near_i, ap_slack < 0)
    recovering = outside & options.recovery

    active = np.flatnonzero(allowed | recovering)
    status = np.full(n, MotionStatus.STATIONARY, dtype=np.int8)
    steps = np.zeros((n, 2))
    nb_robot = neighbours.robot if neighbours is not None else np.zeros(0, dtype=int)
    for i in active:
        sl = slice(safe.cell_start[i], safe.cell_start[i + 1])
        sel = near_i == i
        safety_g = np.vstack([safe.normal[sl], -ap_dir[sel]])
        safety_h = np.concatenate([rhs_f[sl], rhs_ap[sel]])
        slack_i = np.concatenate([f_slack[sl], ap_slack[sel]])
        comm_g = [-grad_constraint[i][None, :]]
        # Allowed: keep c_i + ∇c_iᵀδ ≥ 0. Recovering with c_i < 0: do not make c_i worse.
        comm_h = [np.array([max(constraint[i], 0.0) if allowed[i] else 0.0])]
        if nb_robot.size:
            rows = np.flatnonzero(nb_robot == i)
            if rows.size:
                comm_g.append(-neighbours.gradient[rows])
                comm_h.append(np.maximum(neighbours.value[rows], 0.0))
        attempts = [(safety_h, True)]
        if recovering[i]:
            # Safety first: without the communication rows, then asking less of each row.
            attempts += [(safety_h, False), (np.maximum(slack_i, -0.25 * sigma) - tol, False)]
        qp_status, sol = None, None
        for rhs, with_comm in attempts:
            g_mat = np.vstack([u_poly, safety_g, *comm_g] if with_comm else [u_poly, safety_g])
            h_vec = np.concatenate([h_poly, rhs, *comm_h] if with_comm else [h_poly, rhs])
            qp_status, sol = _solve_qp(curvature[i], -grad_coverage[i], g_mat, h_vec, sigma)
            if qp_status == piqp.PIQP_SOLVED and np.all(np.isfinite(sol)):
                break
        if qp_status == piqp.PIQP_SOLVED and np.all(np.isfinite(sol)):
            # The polygon rows bound the step; guard against solver residue anyway.
            excess = np.max(u_poly @ sol - h_poly)
            if excess > 0.0:
                sol = sol * (h_poly[0] / (h_poly[0] + excess))
            steps[i] = sol
            status[i] = MotionStatus.RECOVERY if recovering[i] else MotionStatus.MOVED
        elif qp_status in (piqp.PIQP_PRIMAL_INFEASIBLE, piqp.PIQP_MAX_ITER_REACHED):
            status[i] = MotionStatus.INFEASIBLE
        else:
            status[i] = MotionStatus.FAILED
    return MotionPlan(steps=steps, status=status)
