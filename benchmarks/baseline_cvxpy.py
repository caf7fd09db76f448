"""The control step written the straightforward way, with cvxpy for every QP, against ours.

Run ``python benchmarks/baseline_cvxpy.py`` (``--quick`` for a smoke run). Writes
``benchmarks/results/baseline_cvxpy.json``.

The baseline is what a user of cvxpy would write for one step of Algorithm 1, on the same
recorded guarded-slow states as ``bench_step.py`` (N = 14):

- geometry and coverage: the same functions as ours (`voronoi`, `safe_cells`, `evaluate`), and
  the same `links`;
- routing: the routing problem of (10) at the current configuration as one QP per step —
  minimise w‖T‖² subject to c_i ≥ m (eq. 8 with the scenario's margin), Σ_j T_ij ≤ 1 and
  0 ≤ T ≤ 1 over the links — built with cvxpy every step and solved with the solver cvxpy
  chooses; c, ∇c and the neighbour rows then follow from its T exactly as in
  `covcomm.network.Network.step` (a user with a QP solver would route optimally rather than
  iterate the dual);
- motion: the damped BFGS model as ours (`bfgs_update`), Algorithm 1's test c_i ≥ 0, and one
  cvxpy problem per moving robot, rebuilt every step, with exactly our rows (trust polygon,
  F_i rows and AP keep-outs with the braking/recovery right-hand sides of
  `covcomm.motion._safety_rhs`, own and neighbour communication rows) and cvxpy's default
  solver and settings, posed in trust-region units (δ = σ z, objective over |∇H|σ) as any
  careful user would (the default solver's tolerances are absolute; unscaled, its "optimal"
  steps were up to 98 % of σ off), accepting "optimal_inaccurate" answers and keeping a robot
  still when the solver stops without one.

Both variants are timed in this process on the same states, interleaved (five calls of ours,
then the baseline, per state) so that both see the same machine load; the ratio is that of
the medians.
The QPs are checked: the baseline's motion steps are compared with our exact solver's on the
baseline's own inputs, and its routes with `covcomm.routing.solve_reference`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import record_states, time_phases, write_json  # noqa: E402

from covcomm.channel import links  # noqa: E402
from covcomm.coverage import evaluate  # noqa: E402
from covcomm.geometry import safe_cells, voronoi  # noqa: E402
from covcomm.motion import _safety_rhs, bfgs_update, plan_steps, trust_polygon  # noqa: E402
from covcomm.routing import (  # noqa: E402
    RoutingResult,
    RoutingStatus,
    constraint,
    constraint_gradient,
    solve_reference,
)


def route_cvxpy(lk, rates, *, weight: float, margin: float):
    """Problem (10) in T at the current configuration, one cvxpy QP."""
    n, nl = lk.n_robots, lk.n_links
    cols = np.arange(nl)
    rr = np.flatnonzero(lk.dst < n)
    a = sp.csr_matrix(
        (
            np.r_[lk.reliability, -lk.reliability[rr]],
            (np.r_[lk.src, lk.dst[rr]], np.r_[cols, rr]),
        ),
        shape=(n, nl),
    )
    b = sp.csr_matrix((np.ones(nl), (lk.src, cols)), shape=(n, nl))
    t = cp.Variable(nl)
    flow = a @ t - rates >= margin
    prob = cp.Problem(cp.Minimize(weight * cp.sum_squares(t)), [flow, b @ t <= 1, t >= 0, t <= 1])
    prob.solve()
    if t.value is None:
        return np.zeros(nl), np.zeros(n), prob
    lam = np.maximum(np.asarray(flow.dual_value, dtype=float), 0.0)
    return np.clip(t.value, 0.0, 1.0), lam, prob


def motion_cvxpy(inputs, opts):
    """One cvxpy QP per robot that may move, with the rows of `covcomm.motion.plan_steps`."""
    x, safe, ap = inputs["positions"], inputs["safe"], inputs["access_points"]
    n = len(x)
    sigma, tol = opts.trust_region_m, opts.tolerance_m
    u, h = trust_polygon(sigma, opts.polygon_sides)
    nb = inputs["neighbours"]
    steps = np.zeros((n, 2))
    ok = np.zeros(n, dtype=bool)
    solved = failed = 0
    for i in range(n):
        sl = slice(safe.cell_start[i], safe.cell_start[i + 1])
        f_slack = safe.offset[sl] - safe.normal[sl] @ x[i]
        d = x[i] - ap
        dist = np.linalg.norm(d, axis=1)
        near = dist < opts.ap_keepout_m + 4.0 * sigma
        slack = np.r_[f_slack, dist[near] - opts.ap_keepout_m]
        recovering = opts.recovery and bool(np.any(slack < 0))
        if not (inputs["allowed"][i] or recovering):
            continue
        g_safety = np.vstack([safe.normal[sl], -d[near] / dist[near, None]])
        h_safety = _safety_rhs(slack, np.zeros(slack.size), tol, opts.recovery, sigma)
        g_comm = [-inputs["grad_constraint"][i][None]]
        h_comm = [[max(inputs["constraint"][i], 0.0) if inputs["allowed"][i] else 0.0]]
        if nb is not None:
            mine = nb.robot == i
            g_comm.append(-nb.gradient[mine])
            h_comm.append(np.maximum(nb.value[mine], 0.0))
        attempts = [(h_safety, True)]
        if recovering:
            attempts += [(h_safety, False), (np.maximum(slack, -0.25 * sigma) - tol, False)]
        # In trust-region units (δ = σ z, objective over |∇H|σ): the whole objective is only
        # ~|∇H|σ ≈ 1e-7 and cvxpy's default solver has absolute tolerances (unscaled, its
        # "optimal" steps were up to 98 % of σ off, measured).
        g = inputs["grad_coverage"][i]
        f_scale = max(float(np.linalg.norm(g)) * sigma, 1e-300)
        m = 0.5 * (inputs["curvature"][i] + inputs["curvature"][i].T) * (sigma * sigma / f_scale)
        for rhs, with_comm in attempts:
            z = cp.Variable(2)
            rows = [u @ z <= h / sigma, g_safety @ z <= rhs / sigma]
            if with_comm:
                rows.append(np.vstack(g_comm) @ z <= np.concatenate(h_comm) / sigma)
            prob = cp.Problem(
                cp.Minimize(0.5 * cp.quad_form(z, m) - (g * (sigma / f_scale)) @ z), rows
            )
            prob.solve()
            solved += 1
            if prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and z.value is not None:
                steps[i] = sigma * z.value
                ok[i] = True
                break
            failed += 1
    return steps, solved, failed, ok


def cvxpy_step(net, x, state):
    """One control step with cvxpy QPs (module docstring); returns (targets, info)."""
    tess = voronoi(x, net.arena)
    safe = safe_cells(tess, net.arena, net.motion.safety_margin_m)
    cov = evaluate(tess, net.density, net.sensing)
    lk = links(x, net.access_points, net.channel)
    T, lam, prob = route_cvxpy(lk, cov.rates, weight=net.router.weight, margin=net.router.margin)
    c = constraint(lk, T, cov.rates)
    status = RoutingStatus.FEASIBLE if np.all(c >= 0) else RoutingStatus.VIOLATED
    routing = RoutingResult(T=T, lam=lam, c=c, status=status, iterations=1)
    grad_c = constraint_gradient(lk, T) - cov.grad_rates
    curvature = state.curvature
    have = np.isfinite(state.last_position[:, 0])
    if np.any(have):
        s = np.where(have[:, None], x - state.last_position, 0.0)
        y = np.where(have[:, None], cov.grad_coverage - state.last_gradient, 0.0)
        curvature = bfgs_update(curvature, s, y, lo=net.hessian_min, hi=net.hessian_max)
    threshold = np.where(state.moving, 0.0, net.resume_threshold)
    inputs = dict(
        positions=x,
        grad_coverage=cov.grad_coverage,
        curvature=curvature,
        constraint=c,
        grad_constraint=grad_c,
        allowed=c >= threshold,
        safe=safe,
        access_points=net.access_points,
        neighbours=(
            net._neighbour_rows(tess, cov, lk, routing) if net.motion.protect_neighbours else None
        ),
    )
    steps, solved, failed, ok = motion_cvxpy(inputs, net.motion)
    return x + steps, dict(
        inputs=inputs,
        steps=steps,
        qps=solved,
        failed=failed,
        solved=ok,
        links=lk,
        rates=cov.rates,
        T=T,
        routing_solver=prob.solver_stats.solver_name if prob.solver_stats else None,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--states", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    states, rounds = (5, 1) if args.quick else (args.states, args.rounds)
    rec = record_states("guarded-slow", 0.5 if args.quick else 3.0)
    inputs = list(rec.subsample(states))
    net = rec.network

    ours = time_phases(net, inputs, rounds=max(rounds, 5))
    clock = time.perf_counter
    samples, ours_inter, qps, step_err, route_err, solvers, failed = [], [], [], [], [], set(), 0
    for k, (x, st) in enumerate(inputs * rounds):
        # Interleaved with ours on the same state, so both see the same machine load.
        for _ in range(5):
            t0 = clock()
            net.step(x, st)
            ours_inter.append(clock() - t0)
        t0 = clock()
        _, info = cvxpy_step(net, x, st)
        samples.append(clock() - t0)
        if k < len(inputs):  # check the baseline's QPs once per state
            qps.append(info["qps"])
            failed += info["failed"]
            solvers.add(info["routing_solver"])
            exact = plan_steps(**info["inputs"], options=net.motion)
            moved = exact.moving & info["solved"]
            if moved.any():
                step_err.append(
                    float(np.abs(exact.steps[moved] - info["steps"][moved]).max())
                    / net.motion.trust_region_m
                )
            ref = solve_reference(info["links"], info["rates"], margin=net.router.margin)
            route_err.append(float(np.abs(ref.T - info["T"]).max(initial=0.0)))
    baseline = float(np.median(samples))
    ours_step = float(np.median(ours_inter))
    probe = cp.Problem(cp.Minimize(cp.sum_squares(cp.Variable(2))))
    probe.solve()
    out = {
        "scenario": "guarded-slow",
        "n_robots": rec.scenario.n_robots,
        "states": len(inputs),
        "rounds": rounds,
        "ours_ms": {k: 1e3 * v for k, v in ours.items()},
        "ours_interleaved_step_ms": 1e3 * ours_step,
        "cvxpy_step_ms": 1e3 * baseline,
        "ratio": baseline / ours_step,
        "cvxpy_version": cp.__version__,
        "cvxpy_solvers": {
            "routing": sorted(s for s in solvers if s),
            "motion": probe.solver_stats.solver_name,
        },
        "motion_qps_per_step_median": float(np.median(qps)),
        "motion_qps_not_solved": failed,
        "motion_qps_checked": int(np.sum(qps)),
        # over robots both moved (the unsolved cvxpy QPs excluded)
        "max_step_difference_over_sigma": max(step_err, default=0.0),
        "median_step_difference_over_sigma": float(np.median(step_err)) if step_err else 0.0,
        "max_route_difference_vs_reference": max(route_err, default=0.0),
    }
    print(f"guarded-slow, N = {out['n_robots']}, {out['states']} states x {rounds} rounds")
    print(f"  ours (median step)      {out['ours_interleaved_step_ms']:8.3f} ms")
    print(
        f"  cvxpy (median step)     {out['cvxpy_step_ms']:8.3f} ms  "
        f"({out['motion_qps_per_step_median']:.0f} motion QPs + 1 routing QP per step; "
        f"solvers {out['cvxpy_solvers']})"
    )
    print(f"  ratio                   {out['ratio']:8.1f} x")
    print(f"  cvxpy motion QPs not solved (max iterations): {failed} of {int(np.sum(qps))}")
    worst, typical = out["max_step_difference_over_sigma"], out["median_step_difference_over_sigma"]
    print(
        f"  baseline steps vs exact solver on its inputs: max {worst:.2e} σ, median {typical:.2e} σ"
    )
    dt = out["max_route_difference_vs_reference"]
    print(f"  baseline routes vs solve_reference: max |ΔT| {dt:.2e}")
    print(f"wrote {write_json('baseline_cvxpy', out)}")


if __name__ == "__main__":
    main()
