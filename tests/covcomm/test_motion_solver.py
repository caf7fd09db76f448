"""The exact vectorised motion-QP solver (``MotionOptions(solver="exact")``) against PIQP and
against the QP's optimality conditions; the closed-form eigenvalue clamp and BFGS update
against their eigendecomposition / textbook forms."""

import dataclasses
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls
from test_motion import random_spd

from covcomm.arena import Arena
from covcomm.geometry import safe_cells, voronoi
from covcomm.motion import (
    MotionOptions,
    MotionStatus,
    NeighbourConstraints,
    bfgs_update,
    clamp_eigenvalues,
    plan_steps,
    trust_polygon,
)

SEEDS = st.integers(0, 2**32 - 1)


def problem(seed, *, protect=True, recovery=False, sides=16, outside=False):
    """Robots on a jittered grid 2ρ + a few σ apart (cell faces within reach), APs between
    some of them with the keep-out within reach, gradients of many magnitudes, c_i near 0;
    with ``outside``, a third of the robots are then pushed up to 2σ out of their F_i."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 5))
    sigma = float(np.exp(rng.uniform(np.log(1e-4), np.log(1e-2))))
    rho = 0.05
    spacing = 2 * rho + sigma * rng.uniform(0.5, 3.0)
    edge = rho + sigma * rng.uniform(0.5, 3.0)
    g = edge + spacing * np.arange(k)
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = x + rng.uniform(-0.2, 0.2, x.shape) * sigma
    n = len(x)
    arena = Arena.square(2 * edge + (k - 1) * spacing)
    ap = (x[:-1] + 0.5 * spacing)[rng.random(n - 1) < 0.3]
    keepout = 0.1
    if ap.size:
        keepout = np.linalg.norm(x[:, None] - ap[None], axis=2).min() - sigma * rng.uniform(0.2, 2)
    tess = voronoi(x, arena)
    safe = safe_cells(tess, arena, rho)
    if outside:
        x = x.copy()
        for i in np.flatnonzero(rng.random(n) < 0.33):
            e = int(rng.integers(safe.cell_start[i], safe.cell_start[i + 1]))
            slack = safe.offset[e] - safe.normal[e] @ x[i]
            x[i] += safe.normal[e] * (slack + sigma * rng.uniform(0.1, 2.0))
    kw = dict(
        positions=x,
        grad_coverage=rng.normal(size=(n, 2)) * np.exp(rng.uniform(-7, 1, (n, 1))),
        curvature=random_spd(rng, n),
        constraint=rng.normal(size=n) * sigma,
        grad_constraint=rng.normal(size=(n, 2)),
        safe=safe,
        access_points=ap.reshape(-1, 2),
        options=MotionOptions(
            trust_region_m=sigma,
            safety_margin_m=rho,
            ap_keepout_m=keepout,
            recovery=recovery,
            polygon_sides=sides,
            protect_neighbours=protect,
        ),
    )
    kw["allowed"] = kw["constraint"] >= 0
    if protect:
        p = tess.neighbour_pairs
        both = np.concatenate([p, p[:, ::-1]])
        kw["neighbours"] = NeighbourConstraints(
            robot=both[:, 0],
            value=rng.normal(size=len(both)) * sigma * 0.3,
            gradient=rng.normal(size=(len(both), 2)),
        )
    return kw


def rows(kw, i):
    """(G, h) of robot i's QP as plan_steps builds them (no recovery), polygon first."""
    from covcomm.motion import _safety_rhs

    x, safe, o = kw["positions"], kw["safe"], kw["options"]
    sigma = o.trust_region_m
    u, h = trust_polygon(sigma, o.polygon_sides)
    sl = slice(safe.cell_start[i], safe.cell_start[i + 1])
    slack = safe.offset[sl] - safe.normal[sl] @ x[i]
    g_rows = [u, safe.normal[sl]]
    h_rows = [h, _safety_rhs(slack, np.zeros(slack.size), o.tolerance_m, False, sigma)]
    ap = kw["access_points"]
    if ap.size:
        d = x[i] - ap
        dist = np.linalg.norm(d, axis=1)
        near = dist < o.ap_keepout_m + 4 * sigma
        g_rows.append(-d[near] / dist[near, None])
        h_rows.append(
            _safety_rhs(
                dist[near] - o.ap_keepout_m, np.zeros(near.sum()), o.tolerance_m, False, sigma
            )
        )
    g_rows.append(-kw["grad_constraint"][i][None])
    h_rows.append([max(kw["constraint"][i], 0.0)])
    nb = kw.get("neighbours")
    if nb is not None:
        mine = nb.robot == i
        g_rows.append(-nb.gradient[mine])
        h_rows.append(np.maximum(nb.value[mine], 0.0))
    return np.vstack(g_rows), np.concatenate([np.asarray(r, dtype=float) for r in h_rows])


def solve(kw, solver):
    return plan_steps(**dict(kw, options=dataclasses.replace(kw["options"], solver=solver)))


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, protect=st.booleans(), sides=st.sampled_from([4, 8, 16, 32]))
def test_exact_solution_satisfies_the_kkt_conditions(seed, protect, sides):
    """Feasible, and −∇f(δ) is a non-negative combination of the active rows' normals."""
    kw = problem(seed, protect=protect, sides=sides)
    plan = solve(kw, "exact")
    sigma = kw["options"].trust_region_m
    for i in np.flatnonzero(plan.status == MotionStatus.MOVED):
        g_mat, h_vec = rows(kw, i)
        d = plan.steps[i]
        scale = sigma * np.linalg.norm(g_mat, axis=1) + np.abs(h_vec)
        resid = g_mat @ d - h_vec
        assert np.all(resid <= 1e-11 * scale), resid.max()
        grad_f = kw["curvature"][i] @ d - kw["grad_coverage"][i]
        active = resid >= -1e-9 * scale
        if not active.any():
            np.testing.assert_allclose(
                grad_f, 0.0, atol=1e-9 * np.linalg.norm(kw["grad_coverage"][i])
            )
            continue
        lam, res = nnls(g_mat[active].T, -grad_f)
        assert res <= 1e-6 * np.linalg.norm(kw["grad_coverage"][i]) + 1e-15, (res, i)


@settings(max_examples=80, deadline=None)
@given(seed=SEEDS, protect=st.booleans(), recovery=st.booleans(), outside=st.booleans())
def test_exact_agrees_with_piqp(seed, protect, recovery, outside):
    """Same statuses (also INFEASIBLE and the staged RECOVERY); where both moved, the exact
    step costs no more than PIQP's (up to rounding) and the two agree unless PIQP's answer is
    infeasible or worse."""
    kw = problem(seed, protect=protect, recovery=recovery, outside=outside)
    ex, pq = solve(kw, "exact"), solve(kw, "piqp")
    np.testing.assert_array_equal(ex.status, pq.status)
    sigma = kw["options"].trust_region_m
    for i in np.flatnonzero(ex.moving):
        m, g = kw["curvature"][i], kw["grad_coverage"][i]

        def f(d, m=m, g=g):
            return 0.5 * d @ m @ d - g @ d

        unit = np.linalg.norm(g) * sigma
        assert f(ex.steps[i]) <= f(pq.steps[i]) + 1e-9 * unit
        close = np.linalg.norm(ex.steps[i] - pq.steps[i]) <= 1e-6 * sigma
        better = f(ex.steps[i]) < f(pq.steps[i]) - 1e-14 * unit
        pq_infeasible = False
        if ex.status[i] == MotionStatus.MOVED:
            g_mat, h_vec = rows(kw, i)
            pq_infeasible = np.max(g_mat @ pq.steps[i] - h_vec) > 0
        assert close or better or pq_infeasible, (i, ex.steps[i], pq.steps[i])


def test_degenerate_feasible_qp_is_solved():
    """δ = 0 on the boundary of several rows whose feasible cone excludes the gradient's
    direction: interior-point solvers struggle to certify it; the answer is δ ≈ 0, MOVED."""
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0], [1.5, 1.0]])
    sigma = 1e-3
    kw = dict(
        positions=x,
        grad_coverage=np.array([[1e-3, 0.0], [0.0, 0.0]]),
        curvature=np.repeat(np.eye(2)[None], 2, axis=0),
        constraint=np.array([0.0, 1.0]),
        grad_constraint=np.array([[-1.0, 0.5], [0.0, 0.0]]),  # c_0 row: δ_x ≤ 0.5 δ_y
        allowed=np.array([True, False]),
        safe=safe_cells(voronoi(x, arena), arena, 0.08),
        access_points=np.zeros((0, 2)),
        options=MotionOptions(trust_region_m=sigma, safety_margin_m=0.08, ap_keepout_m=0.1),
        neighbours=NeighbourConstraints(
            robot=np.array([0]), value=np.array([0.0]), gradient=np.array([[-1.0, -0.5]])
        ),  # δ_x ≤ −0.5 δ_y: with the own row, only δ_x ≤ −0.5|δ_y| remains
    )
    plan = solve(kw, "exact")
    assert plan.status[0] == MotionStatus.MOVED
    d = plan.steps[0]
    assert d[0] <= 0.5 * d[1] + 1e-18 and d[0] <= -0.5 * d[1] + 1e-18
    np.testing.assert_allclose(d, 0.0, atol=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_exact_is_pure_and_bitwise_repeatable(seed):
    kw = problem(seed)
    first = solve(kw, "exact")
    solve(problem(seed + 50), "exact")
    again = solve(kw, "exact")
    np.testing.assert_array_equal(again.steps, first.steps)
    np.testing.assert_array_equal(again.status, first.status)


def test_unknown_solver_is_rejected():
    with pytest.raises(ValueError, match=r"solver must be one of \['exact', 'piqp'\], got 'osqp'"):
        MotionOptions(trust_region_m=1e-3, safety_margin_m=0.08, ap_keepout_m=0.1, solver="osqp")


def test_non_finite_gradient_fails_without_nan():
    kw = problem(3, protect=False)
    kw["grad_coverage"] = kw["grad_coverage"].copy()
    kw["grad_coverage"][0] = np.nan
    kw["allowed"] = np.ones(len(kw["allowed"]), dtype=bool)
    kw["constraint"] = np.abs(kw["constraint"])
    plan = solve(kw, "exact")
    assert plan.status[0] == MotionStatus.FAILED
    assert np.all(np.isfinite(plan.steps)) and np.all(plan.steps[0] == 0.0)


# ----------------------------------------------------------------- closed-form 2 × 2 algebra


@settings(max_examples=100, deadline=None)
@given(seed=SEEDS, gap=st.floats(-15, 0), lo=st.floats(-3, 0), width=st.floats(0, 4))
def test_clamp_matches_eigendecomposition(seed, gap, lo, width):
    """Including nearly equal eigenvalues (gap down to 1e-15 relative) and either side of
    the clamp."""
    rng = np.random.default_rng(seed)
    m = random_spd(rng, 8, 1e-4, 1e4)
    w, v = np.linalg.eigh(m)
    w[:, 1] = w[:, 0] * (1 + 10.0**gap)
    m = np.einsum("nij,nj,nkj->nik", v, w, v)
    lo_v, hi_v = 10.0**lo, 10.0 ** (lo + width)
    ref_w, ref_v = np.linalg.eigh(0.5 * (m + np.transpose(m, (0, 2, 1))))
    ref = np.einsum("nij,nj,nkj->nik", ref_v, np.clip(ref_w, lo_v, hi_v), ref_v)
    got = clamp_eigenvalues(m, lo_v, hi_v)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-13 * scale.max())
    np.testing.assert_array_equal(got, np.transpose(got, (0, 2, 1)))


def test_bfgs_matches_textbook_update():
    rng = np.random.default_rng(7)
    m = random_spd(rng, 50, 1e-1, 1e1)
    s = rng.normal(size=(50, 2)) * 1e-3
    dg = rng.normal(size=(50, 2)) * 1e-3
    got = bfgs_update(m, s, dg, lo=1e-300, hi=1e300)
    for i in range(50):
        y = -dg[i]
        ms = m[i] @ s[i]
        sms, sy = s[i] @ ms, s[i] @ y
        theta = 1.0 if sy >= 0.2 * sms else 0.8 * sms / (sms - sy)
        r = theta * y + (1 - theta) * ms
        ref = m[i] - np.outer(ms, ms) / sms + np.outer(r, r) / (s[i] @ r)
        np.testing.assert_allclose(got[i], ref, rtol=1e-12, atol=1e-14)


# ------------------------------------------------------------ helpers against brute force


@pytest.mark.parametrize("rows", [1, 693, 694, 695, 2 * 694 + 5])
def test_rows_product_in_blocks_equals_the_whole_product(rows):
    """Above 200 000 / (6 · 48) = 694 rows (16 faces) the product is taken in row blocks."""
    from covcomm.motion import _polygon, _rows_product

    rng = np.random.default_rng(rows)
    basis = _polygon(1e-3, 16).basis
    a = rng.normal(size=(rows, 6))
    got = _rows_product(a, basis)
    assert got.shape == (rows, 48)
    np.testing.assert_allclose(got, a @ basis, rtol=1e-13, atol=1e-13 * np.abs(basis).max())


@pytest.mark.parametrize("dense", [True, False], ids=["table", "k-d trees"])
@pytest.mark.parametrize("extra", ["none", "random", "negative", "nan"])
def test_near_access_points_against_brute_force(dense, extra):
    """The (robot, AP) pairs closer than reach (+ extra_i), in row-major order, with their
    offsets x_i − a_k and lengths; a non-finite extra takes the table whatever the size."""
    import covcomm.motion as motion

    rng = np.random.default_rng(5)
    x = rng.uniform(0, 10, (300, 2))
    ap = rng.uniform(0, 10, (60, 2))
    reach = 0.9
    e = {
        "none": None,
        "random": rng.uniform(0, 1.5, 300),
        "negative": rng.uniform(-0.5, 1.5, 300),
        "nan": np.where(np.arange(300) == 7, np.nan, rng.uniform(0, 1.5, 300)),
    }[extra]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(motion, "_DENSE_AP_MAX", 10**9 if dense else 0)
        i, rel, dist = motion._near_access_points(x, ap, reach, e)
    d = x[:, None] - ap[None]
    norm = np.abs(d[..., 0] + 1j * d[..., 1])  # |x_i − a_k| as the module rounds it
    limit = reach if e is None else reach + e[:, None]
    ri, rk = np.nonzero(norm < limit)  # row-major
    assert ri.size > 50
    np.testing.assert_array_equal(i, ri)
    np.testing.assert_array_equal(rel, d[ri, rk, 0] + 1j * d[ri, rk, 1])
    np.testing.assert_array_equal(dist, norm[ri, rk])


def single_robot(grad, curvature, *, sigma=1e-3, solver="exact", sides=16, **options):
    """One robot at the centre of the 2 m square (F_0 far beyond the trust region)."""
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0]])
    return plan_steps(
        positions=x,
        grad_coverage=np.asarray(grad, dtype=float)[None],
        curvature=np.asarray(curvature, dtype=float)[None],
        constraint=np.ones(1),
        grad_constraint=np.zeros((1, 2)),
        allowed=np.ones(1, dtype=bool),
        safe=safe_cells(voronoi(x, arena), arena, 0.08),
        access_points=np.zeros((0, 2)),
        options=MotionOptions(
            trust_region_m=sigma,
            safety_margin_m=0.08,
            ap_keepout_m=0.1,
            solver=solver,
            polygon_sides=sides,
            **options,
        ),
    )


@pytest.mark.parametrize("solver", ["exact", "piqp"])
@pytest.mark.parametrize("grad_scale", [1e-9, 1e-4, 1.0])
def test_interior_step_is_the_newton_step(solver, grad_scale):
    """Inside the trust polygon the step is δ* = M⁻¹ ∇H exactly (paper scale: ∇H ~ 1e-7 and
    δ ~ 1e-9 m included), whatever the objective's scale: the reference solver is run in
    units of σ with the objective divided by |∇H|σ."""
    m = np.array([[40.0, 12.0], [12.0, 9.0]])
    g = np.array([0.3, -0.5]) * grad_scale
    dstar = np.linalg.solve(m, g)
    sigma = 2.0 * np.linalg.norm(dstar)
    plan = single_robot(g, m, sigma=sigma, solver=solver)
    assert plan.status[0] == MotionStatus.MOVED
    np.testing.assert_allclose(plan.steps[0], dstar, rtol=0, atol=1e-7 * sigma)


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_step_onto_a_polygon_face_in_closed_form(solver):
    """M = I and ∇H along the normal of face 0 of the 8-gon, twice its reach: the step is the
    face's foot point σ cos(π/8) (1, 0)."""
    sigma = 1e-3
    plan = single_robot([2e-3, 0.0], np.eye(2), sigma=sigma, solver=solver, sides=8)
    assert plan.status[0] == MotionStatus.MOVED
    np.testing.assert_allclose(
        plan.steps[0], [sigma * np.cos(np.pi / 8), 0.0], rtol=0, atol=1e-9 * sigma
    )


@pytest.mark.parametrize(
    "curvature",
    [[[0.0, 0.0], [0.0, 1.0]], [[1.0, 2.0], [2.0, 1.0]], [[-1.0, 0.0], [0.0, 2.0]]],
    ids=["singular", "indefinite", "negative"],
)
def test_a_curvature_that_is_not_positive_definite_fails(curvature):
    """The exact solver's precondition M ≻ 0 (the BFGS model's clamp keeps it) is checked."""
    plan = single_robot([1e-3, 0.0], curvature)
    assert plan.status.tolist() == [MotionStatus.FAILED]
    np.testing.assert_array_equal(plan.steps, 0.0)


def test_a_singular_curvature_with_positive_diagonal_fails():
    plan = single_robot([1e-3, 0.0], [[1.0, 1.0], [1.0, 1.0]])
    assert plan.status.tolist() == [MotionStatus.FAILED]


@pytest.mark.parametrize("seed", range(6))
def test_only_the_symmetric_part_of_the_curvature_counts(seed):
    """δᵀMδ = δᵀ ½(M + Mᵀ) δ: a skew part added to every M_i changes no step."""
    kw = problem(seed)
    m = kw["curvature"]
    skew = np.random.default_rng(seed).normal(size=(len(m), 1, 1)) * np.array([[0, 1], [-1, 0]])
    a, b = solve(kw, "exact"), solve(dict(kw, curvature=m + skew), "exact")
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_allclose(a.steps, b.steps, rtol=0, atol=1e-12 * kw["options"].trust_region_m)


@pytest.mark.parametrize("seed", range(6))
def test_plans_raise_no_floating_point_warning(seed):
    """The padded tables, lines parallel to a face, and robots whose QP fails (here robot 0:
    a singular M, and a NaN gradient on robot 1) all meet inf and NaN by design; none of it
    may surface as a warning."""
    kw = problem(seed, protect=True, outside=seed % 2 == 1, recovery=seed % 3 == 0)
    m = kw["curvature"].copy()
    m[0] = [[1.0, 1.0], [1.0, 1.0]]
    g = kw["grad_coverage"].copy()
    g[1] = np.nan
    kw = dict(kw, curvature=m, grad_coverage=g, allowed=np.ones(len(m), dtype=bool))
    kw["constraint"] = np.abs(kw["constraint"])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plan = solve(kw, "exact")
    assert plan.status[0] == MotionStatus.FAILED and plan.status[1] == MotionStatus.FAILED
    assert plan.status.dtype == np.int8
    assert np.isin(plan.status[2:], [MotionStatus.MOVED, MotionStatus.INFEASIBLE, 4]).all()


@pytest.mark.parametrize("bad", ["nan gradient", "inf gradient", "nan value"])
def test_a_non_finite_neighbour_row_fails_only_its_robot(bad):
    """NaN or infinite rows make their robot FAILED (still, no warning); the other robots
    plan exactly as without the bad row."""
    kw = problem(2, protect=True)
    n = len(kw["positions"])
    kw["allowed"] = np.ones(n, dtype=bool)
    kw["constraint"] = np.abs(kw["constraint"])
    nb = kw["neighbours"]
    first = int(nb.robot[0])
    value, grad = nb.value.copy(), nb.gradient.copy()
    if bad == "nan value":
        value[0] = np.nan
    else:
        grad[0] = [np.nan if bad == "nan gradient" else np.inf, 0.0]
    clean = solve(kw, "exact")
    kw["neighbours"] = NeighbourConstraints(robot=nb.robot, value=value, gradient=grad)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plan = solve(kw, "exact")
    assert plan.status[first] == MotionStatus.FAILED
    assert np.all(plan.steps[first] == 0.0)
    others = np.arange(n) != first
    assert clean.status[others].tolist() == plan.status[others].tolist()
    np.testing.assert_array_equal(plan.steps[others], clean.steps[others])


@pytest.mark.parametrize("scale", [1.0, 1e-3])
def test_a_row_violated_by_1e_7_sigma_is_still_enforced(scale):
    """The Newton step violates the own row ‖∇c‖ δ_x ≤ c by 1e-7 σ ‖∇c‖: the row binds
    (δ_x = c/‖∇c‖ to rounding), whatever the scale of ∇c — the rows are checked within
    2e-12 σ ‖g‖, not an absolute or inverted tolerance."""
    sigma = 1e-3
    m = np.eye(2)
    g = np.array([0.3, 0.2]) * sigma  # δ* = (0.3σ, 0.2σ), inside the polygon
    c = scale * (0.3 * sigma - 1e-7 * sigma)
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0]])
    plan = plan_steps(
        positions=x,
        grad_coverage=g[None],
        curvature=m[None],
        constraint=np.array([c]),
        grad_constraint=np.array([[-scale, 0.0]]),
        allowed=np.ones(1, dtype=bool),
        safe=safe_cells(voronoi(x, arena), arena, 0.08),
        access_points=np.zeros((0, 2)),
        options=MotionOptions(trust_region_m=sigma, safety_margin_m=0.08, ap_keepout_m=0.1),
    )
    assert plan.status[0] == MotionStatus.MOVED
    assert scale * plan.steps[0, 0] <= c + 1e-15 * sigma * scale
    np.testing.assert_allclose(plan.steps[0], [c / scale, 0.2 * sigma], rtol=0, atol=1e-15)


def test_allowed_given_as_integers_plans_as_booleans():
    kw = problem(4)
    as_int = kw["allowed"].astype(int)
    assert as_int.any() and not as_int.all()
    a, b = solve(kw, "exact"), solve(dict(kw, allowed=as_int), "exact")
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_array_equal(a.steps, b.steps)


def test_the_piqp_option_runs_one_reference_solve_per_robot_that_may_move():
    import covcomm.motion as motion

    kw = problem(1, protect=False)
    calls = []
    real = motion._solve_qp
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(motion, "_solve_qp", lambda *a: calls.append(1) or real(*a))
        solve(kw, "piqp")
        assert len(calls) == int(kw["allowed"].sum()) > 0
        calls.clear()
        solve(kw, "exact")
        assert calls == []


def test_a_triangle_is_the_smallest_trust_polygon():
    opts = MotionOptions(
        trust_region_m=1e-3, safety_margin_m=0.08, ap_keepout_m=0.1, polygon_sides=3
    )
    assert opts.polygon_sides == 3
    plan = single_robot([1.0, 0.0], np.eye(2), sides=3)
    np.testing.assert_allclose(plan.steps[0], [1e-3 * np.cos(np.pi / 3), 0.0], atol=1e-15)


def test_a_step_of_exactly_the_minimum_length_keeps_the_matrix():
    """``min_step_m``: a step of exactly that length counts as none (strictly longer moves)."""
    m = random_spd(np.random.default_rng(0), 2, 1e-2, 1e2)
    step = np.array([[1e-12, 0.0], [2e-12, 0.0]])
    out = bfgs_update(m, step, np.array([[1e-3, 0.0], [1e-3, 0.0]]), lo=1e-2, hi=1e2)
    np.testing.assert_array_equal(out[0], m[0])
    assert np.abs(out[1] - m[1]).max() > 0


def test_near_access_points_at_exactly_the_reach_and_with_nan_robots():
    """A pair at exactly the reach is not near (strict), and robots at NaN positions are near
    nothing, in the table and in a team large enough for the k-d trees."""
    import covcomm.motion as motion

    x = np.array([[0.0, 0.0], [np.nan, 1.0], [39.5, 40.0]])
    ap = np.array([[3.0, 4.0], [40.0, 40.0]])  # robot 0 is 5 m from AP 0, robot 2 0.5 m from AP 1
    i, rel, dist = motion._near_access_points(x, ap, 5.0, None)
    assert i.tolist() == [2] and dist.tolist() == [0.5]
    big = np.concatenate([x, np.full((20000, 2), 50.0)])
    for extra in (None, np.zeros(len(big))):
        i, rel, dist = motion._near_access_points(big, ap, 5.0, extra)
        assert i.tolist() == [2] and dist.tolist() == [0.5]
        assert rel.tolist() == [-0.5 + 0j]


@pytest.mark.parametrize("extra", [None, "zero"])
def test_tree_path_pairs_at_exactly_the_reach_and_for_one_robot(extra):
    """On the k-d tree path too, a pair at exactly the reach is not near; a single robot's
    extra margin widens the query."""
    import covcomm.motion as motion

    x = np.array([[0.0, 0.0], [39.5, 40.0]])
    ap = np.array([[3.0, 4.0], [40.0, 40.0]])
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(motion, "_DENSE_AP_MAX", 0)
        e = None if extra is None else np.zeros(2)
        i, _, dist = motion._near_access_points(x, ap, 5.0, e)
        assert i.tolist() == [1] and dist.tolist() == [0.5]
        i, _, dist = motion._near_access_points(x[:1], ap, 4.0, np.array([1.5]))
        assert i.tolist() == [0] and dist.tolist() == [5.0]
