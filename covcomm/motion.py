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
those rows must bind (otherwise the polygon-only answer would be optimal): each row alone,
each pair of rows, each row with each polygon face. ``"piqp"`` solves each robot's QP with a
fresh PIQP dense solver and is the reference. Recovering robots get the same staged attempts
from both. Measured (``python benchmarks/bench_step.py``: recorded guarded-slow states,
N = 14; ``tests/covcomm/test_motion_solver.py``): "exact" plans all robots in a fraction of
the time "piqp" needs (numbers in ``benchmarks/results/step.json``), agrees with it in status
and to ~1e-7 σ in the step where both certify an optimum (where they differ, "exact" has the
lower cost or PIQP violates a row), and finds the optimum of degenerate but feasible QPs
(δ = 0 on the boundary of several rows) that PIQP's interior point cannot certify. It is also
stateless and deterministic. Hence the default.

*Recovery* (option): a robot found outside F_i or an AP keep-out (possible under real
dynamics, never in the kinematic world) may step back: each violated row's right-hand side is
raised to −σ/2 at most, so the QP asks for an improvement of up to half a trust region per step
instead of the impossible full return, and the robot moves even when c_i < 0 (then only with
∇c_iᵀ δ ≥ 0, i.e. without making its own constraint worse).

The curvature model M_i is a Powell-damped BFGS update of the negated Hessian of H in x_i,
with its eigenvalues clamped to [hessian_min, hessian_max]: raw BFGS on steps of ≤ σ, whose
gradient change includes the neighbours' motion, reaches condition numbers of 1e5 and breaks the
QP (SPEC §2).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import piqp

from covcomm.geometry import SafeCells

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
    protect_neighbours : keep the neighbours' linearised constraints too (SPEC §2 remedy)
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

    @property
    def moving(self) -> np.ndarray:
        return (self.status == _MOVED) | (self.status == _RECOVERY)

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

    Closed form for 2 × 2: with S = ½(M + Mᵀ) = [[a, b], [b, c]], eigenvalues w± = ā ± r
    (ā = (a + c)/2, d = (a − c)/2, r = √(d² + b²)), the result is
    w₋' I + (w₊' − w₋')/(2r) (S − w₋ I), which is stable as r → 0 (the factor lies in [0, 1]).
    """
    a, c = m[:, 0, 0], m[:, 1, 1]
    b = 0.5 * (m[:, 0, 1] + m[:, 1, 0])
    mean, d = 0.5 * (a + c), 0.5 * (a - c)
    r = np.hypot(d, b)
    w_lo = np.clip(mean - r, lo, hi)
    q = np.divide(np.clip(mean + r, lo, hi) - w_lo, 2.0 * r, out=np.zeros_like(r), where=r > 0)
    # a − w₋ = r + d and c − w₋ = r − d, each without cancellation (r ± d = b²/(r ∓ d)).
    b2 = b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        rpd = np.where(d >= 0, r + d, b2 / (r - d))
        rmd = np.where(d <= 0, r - d, b2 / (r + d))
    out = np.empty((a.size, 2, 2))
    out[:, 0, 0] = w_lo + q * rpd
    out[:, 1, 1] = w_lo + q * rmd
    out[:, 0, 1] = out[:, 1, 0] = q * b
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

    Robots whose step is below ``min_step_m`` keep their matrix.
    """
    sx, sy = step[:, 0], step[:, 1]
    yx, yy = -grad_change[:, 0], -grad_change[:, 1]
    m00, m01, m10, m11 = m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1]
    msx, msy = m00 * sx + m01 * sy, m10 * sx + m11 * sy
    sms = sx * msx + sy * msy
    s_y = sx * yx + sy * yy
    update = (np.hypot(sx, sy) > min_step_m) & (sms > 0)
    # Powell damping keeps sᵀr ≥ 0.2 sᵀMs, hence the update positive definite.
    full = s_y >= 0.2 * sms
    theta = np.where(full, 1.0, 0.8 * sms / np.where(update & ~full, sms - s_y, 1.0))
    rx = theta * yx + (1.0 - theta) * msx
    ry = theta * yy + (1.0 - theta) * msy
    sr = sx * rx + sy * ry
    ok = update & (sr > 0)
    inv_sms = 1.0 / np.where(update, sms, 1.0)
    inv_sr = 1.0 / np.where(ok, sr, 1.0)
    new = np.empty_like(m, dtype=float)
    new[:, 0, 0] = np.where(ok, m00 - msx * msx * inv_sms + rx * rx * inv_sr, m00)
    new[:, 0, 1] = np.where(ok, m01 - msx * msy * inv_sms + rx * ry * inv_sr, m01)
    new[:, 1, 0] = np.where(ok, m10 - msy * msx * inv_sms + ry * rx * inv_sr, m10)
    new[:, 1, 1] = np.where(ok, m11 - msy * msy * inv_sms + ry * ry * inv_sr, m11)
    return clamp_eigenvalues(new, lo, hi)


def _solve_qp(
    p: np.ndarray, c: np.ndarray, g: np.ndarray, h: np.ndarray, sigma: float
) -> tuple[piqp.Status, np.ndarray]:
    """min ½ δᵀPδ + cᵀδ s.t. Gδ ≤ h with a fresh PIQP dense solver.

    The problem is solved in units of the trust region (δ = σ z) with the objective divided
    by |c|σ, so PIQP's absolute tolerances act relative to the problem's own scale: in metres
    the whole objective is only |∇H|σ ~ 1e-7 and the default tolerances would stop far from
    the optimum.

    A fresh set-up costs ~5 µs more than updating a reused one, but a reused solver carries
    state (scaling, warm start) from the previous robot's problem, and Algorithm 1's c_i ≥ 0
    test turns round-off differences into different trajectories: a fresh solver makes runs
    bitwise reproducible.
    """
    f_scale = max(float(np.linalg.norm(c)) * sigma, 1e-300)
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
    """The trust polygon of (σ, P) in the forms the exact solver uses (cached)."""

    u: np.ndarray  # (P, 2) face normals
    h: np.ndarray  # (P,) face offsets σ cos(π/P)
    start: np.ndarray  # (P, 2) vertex at the start of face k (counter-clockwise)
    end: np.ndarray  # (P, 2) vertex at its end
    # Columns of the products with (g_x, g_y, M00, M01 + M10, M11) per robot: rows 0..P−1
    # f(a_k), P..2P−1 dᵀ(g − M a_k), 2P..3P−1 dᵀ M d, for d = b_k − a_k.
    basis: np.ndarray  # (5, 3P)


_polygons: dict[tuple[float, int], _Polygon] = {}


def _polygon(sigma: float, sides: int) -> _Polygon:
    poly = _polygons.get((sigma, sides))
    if poly is None:
        u, h = trust_polygon(sigma, sides)
        ang = np.pi * (2.0 * np.arange(sides) + np.array([[-1.0], [1.0]])) / sides
        a = sigma * np.stack([np.cos(ang[0]), np.sin(ang[0])], axis=1)
        b = sigma * np.stack([np.cos(ang[1]), np.sin(ang[1])], axis=1)
        d = b - a
        ax, ay, dx, dy = a[:, 0], a[:, 1], d[:, 0], d[:, 1]
        zero = np.zeros(sides)
        basis = np.concatenate(
            [
                # f(a) = ½ aᵀ M a − gᵀ a
                np.stack([-ax, -ay, 0.5 * ax * ax, 0.5 * ax * ay, 0.5 * ay * ay]),
                # dᵀ g − dᵀ M a (M symmetric: M01 multiplies ax dy + ay dx, halved per entry)
                np.stack([dx, dy, -ax * dx, -0.5 * (ax * dy + ay * dx), -ay * dy]),
                # dᵀ M d
                np.stack([zero, zero, dx * dx, dx * dy, dy * dy]),
            ],
            axis=1,
        )
        if len(_polygons) > 16:
            _polygons.clear()
        poly = _polygons[(sigma, sides)] = _Polygon(u=u, h=h, start=a, end=b, basis=basis)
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
    extra = np.zeros(n) if extra_margin_m is None else np.asarray(extra_margin_m, dtype=float)
    tol = options.tolerance_m
    allowed = np.asarray(allowed, dtype=bool)

    # Safety rows n·δ ≤ rhs: F_i halfspaces (slack = b − n·x) and AP tangent halfspaces.
    cell = safe.cell
    xc = x[cell]
    f_slack = safe.offset - (safe.normal[:, 0] * xc[:, 0] + safe.normal[:, 1] * xc[:, 1])
    ap = np.asarray(access_points, dtype=float).reshape(-1, 2)
    diff = x[:, None, :] - ap[None, :, :]
    dist = np.sqrt(diff[..., 0] ** 2 + diff[..., 1] ** 2)
    near_i, near_k = np.nonzero(dist < options.ap_keepout_m + extra[:, None] + 4.0 * sigma)
    near_d = dist[near_i, near_k]
    ap_dir = diff[near_i, near_k] / np.maximum(near_d, 1e-12)[:, None]
    ap_slack = near_d - options.ap_keepout_m
    rhs_f = _safety_rhs(f_slack, extra[cell], tol, options.recovery, sigma)
    rhs_ap = _safety_rhs(ap_slack, extra[near_i], tol, options.recovery, sigma)

    outside = np.zeros(n, dtype=bool)
    outside[cell[f_slack < 0]] = True
    outside[near_i[ap_slack < 0]] = True
    recovering = outside & options.recovery
    active = np.flatnonzero(allowed | recovering)
    grad_coverage = np.asarray(grad_coverage, dtype=float)
    curvature = np.asarray(curvature, dtype=float)
    grad_constraint = np.asarray(grad_constraint, dtype=float)
    if options.solver == "piqp":
        return _plan_piqp(
            active,
            grad_coverage,
            curvature,
            constraint,
            grad_constraint,
            allowed,
            safe,
            options,
            neighbours,
            f_slack,
            near_i,
            ap_dir,
            ap_slack,
            rhs_f,
            rhs_ap,
            recovering,
        )

    # Every row but the polygon's, flat: robot, g, h with g·δ ≤ h. Safety rows first.
    safety_rob = np.concatenate([cell, near_i])
    safety_g = np.concatenate([safe.normal, -ap_dir])
    safety_h = np.concatenate([rhs_f, rhs_ap])
    # Allowed: keep c_i + ∇c_iᵀδ ≥ 0. Recovering with c_i < 0: do not make c_i worse.
    own = np.where(allowed[active], np.maximum(np.asarray(constraint, float)[active], 0.0), 0.0)
    comm_rob, comm_g, comm_h = [active], [-grad_constraint[active]], [own]
    if neighbours is not None and neighbours.robot.size:
        comm_rob.append(np.asarray(neighbours.robot))
        comm_g.append(-np.asarray(neighbours.gradient, dtype=float))
        comm_h.append(np.maximum(np.asarray(neighbours.value, dtype=float), 0.0))
    poly = _polygon(sigma, options.polygon_sides)
    run = np.zeros(n, dtype=bool)
    run[active] = True
    steps, status = _solve_exact(
        run,
        np.concatenate([safety_rob, *comm_rob]),
        np.concatenate([safety_g, *comm_g]),
        np.concatenate([safety_h, *comm_h]),
        grad_coverage,
        curvature,
        poly,
        sigma,
    )
    # Recovering robots whose QP failed: safety first — without the communication rows, then
    # asking less of each row (as the PIQP path).
    retry = recovering & (status != _MOVED)
    for rhs in (safety_h, np.maximum(np.concatenate([f_slack, ap_slack]), -0.25 * sigma) - tol):
        if not retry.any():
            break
        s2, st2 = _solve_exact(
            retry, safety_rob, safety_g, rhs, grad_coverage, curvature, poly, sigma
        )
        steps[retry], status[retry] = s2[retry], st2[retry]
        retry &= status != _MOVED
    status[(status == _MOVED) & recovering] = MotionStatus.RECOVERY
    return MotionPlan(steps=steps, status=status)


#: Rows are satisfied within this fraction of σ‖g‖ + |h| (rounding only: the safety rows are
#: tightened by ``tolerance_m`` already).
_ROW_TOL = 1e-12


def _solve_exact(
    run: np.ndarray,
    rob: np.ndarray,
    g_rows: np.ndarray,
    h_rows: np.ndarray,
    grad: np.ndarray,
    curv: np.ndarray,
    poly: _Polygon,
    sigma: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact minimisers of ½δᵀMδ − ∇Hᵀδ over the trust polygon and the rows, for robots
    with ``run`` (module docstring). Returns (steps (N, 2), status (N,))."""
    n = run.size
    status = np.full(n, _STATIONARY, dtype=np.int8)
    steps = np.zeros((n, 2))
    # Rows of robots that run; those that cannot bind inside the polygon are redundant.
    gn = np.hypot(g_rows[:, 0], g_rows[:, 1])
    finite = np.isfinite(gn) & ~np.isnan(h_rows)
    broken = np.zeros(n, dtype=bool)
    broken[rob[~finite]] = True
    keep = run[rob] & finite & (h_rows < sigma * gn)
    rob, g_rows, h_rows, gn = rob[keep], g_rows[keep], h_rows[keep], gn[keep]

    a, c = curv[:, 0, 0], curv[:, 1, 1]
    b = 0.5 * (curv[:, 0, 1] + curv[:, 1, 0])
    det = a * c - b * b
    gx, gy = grad[:, 0], grad[:, 1]
    ok = run & ~broken & (a > 0) & (det > 0) & np.isfinite(det) & np.isfinite(gx + gy)
    status[run & ~ok] = _FAILED
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return steps, status
    a, b, c, det, gx, gy = a[idx], b[idx], c[idx], det[idx], gx[idx], gy[idx]
    # Unconstrained minimiser δ* = M⁻¹ ∇H.
    ux = (c * gx - b * gy) / det
    uy = (a * gy - b * gx) / det
    tol_poly = _ROW_TOL * sigma
    inside = (poly.u @ np.stack([ux, uy])).max(axis=0) <= poly.h[0] + tol_poly
    # Else the best M-metric projection onto a polygon edge a_k + τ (b_k − a_k), τ ∈ [0, 1].
    prod = np.column_stack([gx, gy, a, 2.0 * b, c]) @ poly.basis
    sides = poly.u.shape[0]
    fa, num, dmd = prod[:, :sides], prod[:, sides : 2 * sides], prod[:, 2 * sides :]
    tau = np.clip(num / dmd, 0.0, 1.0)
    k = np.argmin(fa - tau * (num - 0.5 * tau * dmd), axis=1)
    tk = tau[np.arange(idx.size), k][:, None]
    proj = (1.0 - tk) * poly.start[k] + tk * poly.end[k]
    dx = np.where(inside, ux, proj[:, 0])
    dy = np.where(inside, uy, proj[:, 1])

    # Robots whose remaining rows that step violates: enumerate (at least one row binds).
    pos = np.full(n, -1)
    pos[idx] = np.arange(idx.size)
    rp = pos[rob]
    mine = rp >= 0
    rob, g_rows, h_rows, gn, rp = rob[mine], g_rows[mine], h_rows[mine], gn[mine], rp[mine]
    row_tol = _ROW_TOL * (sigma * gn + np.abs(h_rows))
    viol = g_rows[:, 0] * dx[rp] + g_rows[:, 1] * dy[rp] - h_rows > row_tol
    solved = np.ones(idx.size, dtype=bool)
    if viol.any():
        hard = np.unique(rp[viol])
        ex, ey, found = _enumerate(
            hard, rp, g_rows, h_rows, row_tol, gx, gy, a, b, c, ux, uy, poly, tol_poly
        )
        dx[hard], dy[hard] = ex, ey
        solved[hard] = found
    # The polygon rows bound the step; guard against rounding residue as the PIQP path does.
    excess = (poly.u @ np.stack([dx, dy])).max(axis=0) - poly.h[0]
    shrink = np.where(excess > 0.0, poly.h[0] / (poly.h[0] + np.maximum(excess, 0.0)), 1.0)
    steps[idx[solved], 0] = (dx * shrink)[solved]
    steps[idx[solved], 1] = (dy * shrink)[solved]
    status[idx] = np.where(solved, _MOVED, _INFEASIBLE)
    return steps, status


def _enumerate(
    hard: np.ndarray,
    rp: np.ndarray,
    g_rows: np.ndarray,
    h_rows: np.ndarray,
    row_tol: np.ndarray,
    gx: np.ndarray,
    gy: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    ux: np.ndarray,
    uy: np.ndarray,
    poly: _Polygon,
    tol_poly: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidates of the robots ``hard`` (positions into the solved set) on which one of
    their rows binds: each row alone, each pair of rows, each row with each polygon face.
    Returns the best feasible step (x, y) and whether one exists."""
    sel = np.isin(rp, hard)
    rp, g_rows, h_rows, row_tol = rp[sel], g_rows[sel], h_rows[sel], row_tol[sel]
    order = np.argsort(rp, kind="stable")
    rp, g_rows, h_rows, row_tol = rp[order], g_rows[order], h_rows[order], row_tol[order]
    slot = np.searchsorted(hard, rp)
    counts = np.bincount(slot, minlength=hard.size)
    rank = np.arange(rp.size) - (np.cumsum(counts) - counts)[slot]
    width = int(counts.max())
    nh = hard.size
    # Padded tables: absent rows are 0·δ ≤ inf (always satisfied, no candidates).
    tg = np.zeros((nh, width, 2))
    th = np.full((nh, width), np.inf)
    tt = np.full((nh, width), np.inf)
    tg[slot, rank], th[slot, rank], tt[slot, rank] = g_rows, h_rows, row_tol
    ma, mb, mc = a[hard, None], b[hard, None], c[hard, None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # Row r alone: the minimiser on its line δ = p + t v, p = h g/‖g‖², v = ⊥g, at
        # t = vᵀ(∇H − M p)/(vᵀ M v) (not δ* − …, which cancels when δ* is far outside).
        rx, ry = tg[..., 0], tg[..., 1]
        foot = th / (rx * rx + ry * ry)
        fx, fy = foot * rx, foot * ry
        vx, vy = -ry, rx
        mvx, mvy = ma * vx + mb * vy, mb * vx + mc * vy
        t = (
            vx * (gx[hard, None] - ma * fx - mb * fy) + vy * (gy[hard, None] - mb * fx - mc * fy)
        ) / (vx * mvx + vy * mvy)
        cand_x = [fx + t * vx]
        cand_y = [fy + t * vy]
        # Two lines: rows r < s, and row r with polygon face k (Cramer's rule).
        ri, si = np.triu_indices(width, 1)
        px = np.concatenate([rx[:, ri], np.repeat(rx, poly.h.size, axis=1)], axis=1)
        py = np.concatenate([ry[:, ri], np.repeat(ry, poly.h.size, axis=1)], axis=1)
        ph = np.concatenate([th[:, ri], np.repeat(th, poly.h.size, axis=1)], axis=1)
        fu = np.tile(poly.u, (width, 1))
        qx = np.concatenate([rx[:, si], np.broadcast_to(fu[:, 0], (nh, fu.shape[0]))], axis=1)
        qy = np.concatenate([ry[:, si], np.broadcast_to(fu[:, 1], (nh, fu.shape[0]))], axis=1)
        qh = np.concatenate([th[:, si], np.broadcast_to(poly.h[0], (nh, fu.shape[0]))], axis=1)
        d2 = px * qy - py * qx
        cand_x.append((ph * qy - py * qh) / d2)
        cand_y.append((px * qh - ph * qx) / d2)
        cx = np.concatenate(cand_x, axis=1)  # (nh, C)
        cy = np.concatenate(cand_y, axis=1)
        feas = (
            np.einsum("kj,jhc->khc", poly.u, np.stack([cx, cy])).max(axis=0) <= poly.h[0] + tol_poly
        )
        resid = (
            cx[:, :, None] * tg[:, None, :, 0] + cy[:, :, None] * tg[:, None, :, 1] - th[:, None]
        )
        feas &= (resid <= tt[:, None]).all(axis=2)
        cost = 0.5 * (ma * cx * cx + 2.0 * mb * cx * cy + mc * cy * cy) - (
            gx[hard, None] * cx + gy[hard, None] * cy
        )
    cost = np.where(feas, cost, np.inf)
    best = np.argmin(cost, axis=1)
    rows = np.arange(nh)
    found = np.isfinite(cost[rows, best])
    return np.where(found, cx[rows, best], 0.0), np.where(found, cy[rows, best], 0.0), found


def _plan_piqp(
    active: np.ndarray,
    grad_coverage: np.ndarray,
    curvature: np.ndarray,
    constraint: np.ndarray,
    grad_constraint: np.ndarray,
    allowed: np.ndarray,
    safe: SafeCells,
    options: MotionOptions,
    neighbours: NeighbourConstraints | None,
    f_slack: np.ndarray,
    near_i: np.ndarray,
    ap_dir: np.ndarray,
    ap_slack: np.ndarray,
    rhs_f: np.ndarray,
    rhs_ap: np.ndarray,
    recovering: np.ndarray,
) -> MotionPlan:
    """One fresh PIQP solve per robot and attempt (the reference solver)."""
    n = allowed.size
    sigma = options.trust_region_m
    tol = options.tolerance_m
    u_poly, h_poly = trust_polygon(sigma, options.polygon_sides)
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
