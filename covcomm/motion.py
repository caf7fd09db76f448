"""The per-robot motion QP (paper eq. 22–24) and its damped BFGS curvature model.

Each robot i that may move solves, in its step δ = x_i(t_{k+1}) − x_i(t_k),

    maximise    ∇_{x_i}Hᵀ δ − ½ δᵀ M_i δ                         (eq. 24, M_i = −H^k ≻ 0)
    subject to  c_i + ∇_{x_i}c_iᵀ δ ≥ 0                          (eq. 23, linearised c_i)
                u_kᵀ δ ≤ σ cos(π/P),  k = 1..P                   (trust region ‖δ‖ ≤ σ as the
                                                                  inscribed regular P-gon)
                n_eᵀ (x_i + δ) ≤ b_e                             (x_i + δ ∈ F_i, eq. 20–21)
                ‖x_i + δ − a_k‖ ≥ R_ap  (tangent halfspace)      (AP keep-out, beyond the paper)
                c_j + ∇_{x_i}c_jᵀ δ ≥ 0 for neighbours j         (optional: protect neighbours)

with PIQP's dense interface. An infeasible or failed QP leaves the robot still and is counted;
it never raises and never returns NaN. The polygon is inscribed, so ‖δ‖ ≤ σ holds exactly
whatever the solver's tolerance.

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


class MotionStatus(enum.IntEnum):
    """Outcome of a robot's motion step."""

    STATIONARY = 0  # Algorithm 1: c_i < 0 (or below the resume threshold), stays still
    MOVED = 1  # QP solved, step applied
    INFEASIBLE = 2  # QP infeasible: stays still
    FAILED = 3  # solver failure or non-finite result: stays still
    RECOVERY = 4  # outside its safe set, stepped back toward it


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
    """

    trust_region_m: float
    safety_margin_m: float
    ap_keepout_m: float
    protect_neighbours: bool = False
    recovery: bool = False
    polygon_sides: int = 16
    tolerance_m: float = 1e-9

    def __post_init__(self) -> None:
        if not self.trust_region_m > 0:
            raise ValueError(f"trust_region_m must be positive, got {self.trust_region_m}")
        if self.polygon_sides < 3:
            raise ValueError(f"polygon_sides must be >= 3, got {self.polygon_sides}")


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
        return (self.status == MotionStatus.MOVED) | (self.status == MotionStatus.RECOVERY)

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
    """Symmetric (N, 2, 2) matrices with their eigenvalues clipped to [lo, hi]."""
    w, v = np.linalg.eigh(0.5 * (m + np.transpose(m, (0, 2, 1))))
    w = np.clip(w, lo, hi)
    return np.einsum("nij,nj,nkj->nik", v, w, v)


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
    s = step
    y = -grad_change
    ms = np.einsum("nij,nj->ni", m, s)
    sms = np.einsum("ni,ni->n", s, ms)
    sy = np.einsum("ni,ni->n", s, y)
    update = np.linalg.norm(s, axis=1) > min_step_m
    update &= sms > 0
    # Powell damping keeps sᵀr ≥ 0.2 sᵀMs, hence the update positive definite.
    damp = update & (sy < 0.2 * sms)  # here sms − sy ≥ 0.8 sms > 0
    theta = np.ones_like(sms)
    theta[damp] = 0.8 * sms[damp] / (sms[damp] - sy[damp])
    r = theta[:, None] * y + (1.0 - theta)[:, None] * ms
    sr = np.einsum("ni,ni->n", s, r)
    safe_sms = np.where(update, sms, 1.0)
    safe_sr = np.where(update & (sr > 0), sr, 1.0)
    new = (
        m
        - np.einsum("ni,nj->nij", ms, ms) / safe_sms[:, None, None]
        + np.einsum("ni,nj->nij", r, r) / safe_sr[:, None, None]
    )
    new = np.where((update & (sr > 0))[:, None, None], new, m)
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

    status = np.full(n, MotionStatus.STATIONARY, dtype=np.int8)
    steps = np.zeros((n, 2))
    nb_robot = neighbours.robot if neighbours is not None else np.zeros(0, dtype=int)
    active = np.flatnonzero(allowed | recovering)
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
