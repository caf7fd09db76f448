"""Motion QP (eq. 22–24) and the damped BFGS model: the inscribed trust polygon, the trust
region and safety of every step, purity, Algorithm 1's stationary robots, infeasibility and
recovery, neighbour protection, and the BFGS update's invariants."""

import dataclasses
import warnings

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from qpsolvers import Problem, solve_problem

import covcomm.motion as motion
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


# ----------------------------------------------------------------------------- instances


def random_spd(rng, n, lo=1e-2, hi=1e2):
    """(n, 2, 2) symmetric matrices with log-uniform eigenvalues in [lo, hi]."""
    th = rng.uniform(0, np.pi, n)
    v = np.stack([np.cos(th), np.sin(th), -np.sin(th), np.cos(th)], axis=1).reshape(n, 2, 2)
    w = np.exp(rng.uniform(np.log(lo), np.log(hi), (n, 2)))
    m = np.einsum("nij,nj,nkj->nik", v, w, v)
    return 0.5 * (m + np.transpose(m, (0, 2, 1)))


def instance(seed, *, protect=False, pull=True):
    """A tight random motion problem: robots on a jittered grid whose spacing is 2ρ plus a
    fraction of a few σ (so F_i faces, walls and AP keep-outs are within reach of a step),
    APs in some grid squares, random gradients of many magnitudes (a third pointing at the
    nearest AP unless ``pull`` is false), random c_i and ∇c_i.

    Every robot starts inside its F_i and outside every keep-out."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 5))
    sigma = float(np.exp(rng.uniform(np.log(1e-4), np.log(5e-2))))
    rho = float(rng.uniform(0.02, 0.1))
    spacing = 2 * rho + sigma * rng.uniform(0.3, 3.0)
    edge = rho + sigma * rng.uniform(0.3, 3.0)
    side = 2 * edge + (k - 1) * spacing
    g = edge + spacing * np.arange(k)
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    x = x + rng.uniform(-0.1, 0.1, x.shape) * sigma
    n = x.shape[0]
    arena = Arena.square(side)
    # APs at the centres of some grid squares; keep-out just short of the nearest robot.
    centres = x[:-1] + 0.5 * spacing
    centres = centres[np.all(centres < side - edge, axis=1)]
    ap = centres[rng.random(len(centres)) < 0.5]
    if ap.size:
        dmin = np.linalg.norm(x[:, None] - ap[None], axis=2).min()
        keepout = dmin - rng.uniform(0.1, 1.2) * (spacing - 2 * rho) / np.sqrt(2)
    else:
        keepout = 0.1
    tess = voronoi(x, arena)
    safe = safe_cells(tess, arena, rho)
    assert np.all(safe.slack(x) > 0)
    if ap.size:
        assert np.linalg.norm(x[:, None] - ap[None], axis=2).min() > keepout
    scale = np.exp(rng.uniform(np.log(1e-3), np.log(1e3), (n, 1)))
    grad_h = rng.normal(size=(n, 2)) * scale
    if pull and ap.size:  # a third of the robots are drawn toward their nearest AP
        rel = ap[None] - x[:, None]
        near = rel[np.arange(n), np.argmin(np.linalg.norm(rel, axis=2), axis=1)]
        drawn = rng.random(n) < 0.33
        toward = near[drawn] / np.linalg.norm(near[drawn], axis=1, keepdims=True)
        grad_h[drawn] = toward * scale[drawn]
    c = rng.normal(size=n) * sigma
    grad_c = rng.normal(size=(n, 2)) * rng.uniform(0, 2, (n, 1))
    kw = dict(
        positions=x,
        grad_coverage=grad_h,
        curvature=random_spd(rng, n),
        constraint=c,
        grad_constraint=grad_c,
        allowed=c >= 0,
        safe=safe,
        access_points=ap.reshape(-1, 2),
        options=MotionOptions(
            trust_region_m=sigma,
            safety_margin_m=rho,
            ap_keepout_m=keepout,
            protect_neighbours=protect,
            polygon_sides=int(rng.choice([4, 8, 16, 32])),
        ),
    )
    if protect:
        pairs = tess.neighbour_pairs
        both = np.concatenate([pairs, pairs[:, ::-1]])
        kw["neighbours"] = NeighbourConstraints(
            robot=both[:, 0],
            value=np.abs(rng.normal(size=len(both))) * sigma * rng.uniform(0, 1),
            gradient=rng.normal(size=(len(both), 2)),
        )
    return kw


def ap_distance_after(kw, steps):
    ap = kw["access_points"]
    if not ap.size:
        return np.full(len(steps), np.inf)
    y = kw["positions"] + steps
    return np.linalg.norm(y[:, None] - ap[None], axis=2).min(axis=1)


# ------------------------------------------------------------------------ trust polygon


@pytest.mark.parametrize("sides", [3, 4, 5, 8, 16, 33])
@pytest.mark.parametrize("radius", [1e-4, 1e-3, 0.7])
def test_trust_polygon_is_inscribed(sides, radius):
    u, h = trust_polygon(radius, sides)
    assert u.shape == (sides, 2) and h.shape == (sides,)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(h, radius * np.cos(np.pi / sides), rtol=1e-15)
    # Vertices: intersections of consecutive faces, all on the circle of the radius, and
    # inside every face.
    un = np.roll(u, -1, axis=0)
    a = np.stack([u, un], axis=1)
    vert = np.linalg.solve(a, np.stack([h, np.roll(h, -1)], axis=1)[..., None])[..., 0]
    np.testing.assert_allclose(np.linalg.norm(vert, axis=1), radius, rtol=1e-13)
    assert np.all(vert @ u.T <= h[None, :] * (1 + 1e-13))
    # The face normals are equally spaced (a regular polygon).
    ang = np.mod(np.diff(np.unwrap(np.arctan2(u[:, 1], u[:, 0]))), 2 * np.pi)
    np.testing.assert_allclose(ang, 2 * np.pi / sides, rtol=1e-12)


# ------------------------------------------------------------------- safety of the steps


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, protect=st.booleans())
def test_moved_robots_stay_in_safe_cell_and_out_of_keepouts(seed, protect):
    kw = instance(seed, protect=protect)
    plan = plan_steps(**kw)
    assert np.all(np.isfinite(plan.steps))
    moved = np.flatnonzero(plan.status == MotionStatus.MOVED)
    y = kw["positions"] + plan.steps
    slack = kw["safe"].slack(y)
    assert np.all(slack[moved] >= -1e-12), slack[moved].min()
    dist = ap_distance_after(kw, plan.steps)
    assert np.all(dist[moved] >= kw["options"].ap_keepout_m - 1e-12)
    # The own linearised constraint (eq. 23) holds for every moved robot.
    lin = kw["constraint"] + np.einsum("ij,ij->i", kw["grad_constraint"], plan.steps)
    assert np.all(lin[moved] >= -1e-9), lin[moved].min()
    # Only MOVED/RECOVERY robots have a non-zero step.
    assert np.all(plan.steps[~plan.moving] == 0.0)


@settings(max_examples=80, deadline=None)
@given(seed=SEEDS, protect=st.booleans())
def test_every_step_is_within_the_trust_region_exactly(seed, protect):
    kw = instance(seed, protect=protect)
    plan = plan_steps(**kw)
    sigma = kw["options"].trust_region_m
    norm = np.linalg.norm(plan.steps, axis=1)
    assert np.all(norm <= sigma * (1 + 1e-15)), (norm / sigma - 1).max()


def test_step_at_a_polygon_vertex_is_within_the_trust_region():
    """A strong gradient toward a vertex of the 8-gon: the solution sits on the vertex, where
    solver residue alone would put it outside the circle (found: ‖δ‖ = σ(1 + 1.1e-10))."""
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0]])
    a = np.deg2rad(165.0)
    sigma = 1e-3
    plan = plan_steps(
        positions=x,
        grad_coverage=10.0 * np.array([[np.cos(a), np.sin(a)]]),
        curvature=np.array([[[1.54, 10.27], [10.27, 70.35]]]),
        constraint=np.ones(1),
        grad_constraint=np.zeros((1, 2)),
        allowed=np.ones(1, dtype=bool),
        safe=safe_cells(voronoi(x, arena), arena, 0.08),
        access_points=np.zeros((0, 2)),
        options=MotionOptions(
            trust_region_m=sigma, safety_margin_m=0.08, ap_keepout_m=0.105, polygon_sides=8
        ),
    )
    assert plan.status[0] == MotionStatus.MOVED
    vertex = sigma * np.array([np.cos(np.deg2rad(157.5)), np.sin(np.deg2rad(157.5))])
    np.testing.assert_allclose(plan.steps[0], vertex, rtol=0, atol=1e-8 * sigma)
    assert np.linalg.norm(plan.steps[0]) <= sigma * (1 + 1e-15)


@pytest.mark.parametrize("seed", range(8))
def test_plan_steps_is_pure_whatever_was_solved_before(seed):
    kw = instance(seed)
    first = plan_steps(**kw).steps
    plan_steps(**instance(seed + 100))  # other problems in between
    again = plan_steps(**kw).steps
    np.testing.assert_array_equal(again, first)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_protect_neighbour_rows_are_respected(seed):
    kw = instance(seed, protect=True)
    plan = plan_steps(**kw)
    nb = kw["neighbours"]
    moved = plan.status[nb.robot] == MotionStatus.MOVED
    lin = nb.value + np.einsum("ij,ij->i", nb.gradient, plan.steps[nb.robot])
    rows = moved & (nb.value >= 0)
    assert np.all(lin[rows] >= -1e-9), lin[rows].min()


# ---------------------------------------------------------------- Algorithm 1, failures


@settings(max_examples=30, deadline=None)
@given(seed=SEEDS, recovery=st.booleans())
def test_robots_with_negative_constraint_stay_exactly_still(seed, recovery):
    kw = instance(seed)
    kw["options"] = MotionOptions(
        trust_region_m=kw["options"].trust_region_m,
        safety_margin_m=kw["options"].safety_margin_m,
        ap_keepout_m=kw["options"].ap_keepout_m,
        recovery=recovery,  # everybody starts inside F_i, so recovery never triggers
    )
    plan = plan_steps(**kw)
    still = kw["constraint"] < 0
    assert np.all(plan.status[still] == MotionStatus.STATIONARY)
    assert np.all(plan.steps[still] == 0.0)
    assert np.all(plan.status[~still] != MotionStatus.STATIONARY)


@pytest.mark.parametrize("recovery", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_nobody_allowed_plans_exactly_what_the_reference_solver_does(seed, recovery):
    """With c_i < 0 for all and nobody outside F_i the exact path skips every QP; the PIQP
    path, which builds and checks every row, must agree: all still, zero steps."""
    kw = instance(seed)
    kw["constraint"] = -np.abs(kw["constraint"]) - 1e-6
    kw["allowed"] = np.zeros(kw["constraint"].size, dtype=bool)
    base = kw["options"]
    plans = []
    for solver in ("exact", "piqp"):
        kw["options"] = dataclasses.replace(base, recovery=recovery, solver=solver)
        plans.append(plan_steps(**kw))
    for plan in plans:
        assert plan.steps.shape == kw["positions"].shape and plan.steps.dtype == np.float64
        assert np.all(plan.steps == 0.0)
        assert np.all(plan.status == MotionStatus.STATIONARY)
        assert plan.status.dtype == np.int8 and not plan.moving.any()


def two_robots(gap_m, *, sigma=1e-3, rho=0.08, recovery=False, aps=None, keepout=0.105):
    """Robots at (1 ∓ gap/2, 1) in the 2 m square, pushed toward each other by ∇H."""
    arena = Arena.square(2.0)
    x = np.array([[1.0 - 0.5 * gap_m, 1.0], [1.0 + 0.5 * gap_m, 1.0]])
    safe = safe_cells(voronoi(x, arena), arena, rho)
    return dict(
        positions=x,
        grad_coverage=np.array([[1.0, 0.3], [-1.0, 0.2]]),
        curvature=np.repeat(np.eye(2)[None], 2, axis=0),
        constraint=np.array([0.01, 0.01]),
        grad_constraint=np.zeros((2, 2)),
        allowed=np.array([True, True]),
        safe=safe,
        access_points=np.zeros((0, 2)) if aps is None else np.asarray(aps, dtype=float),
        options=MotionOptions(
            trust_region_m=sigma, safety_margin_m=rho, ap_keepout_m=keepout, recovery=recovery
        ),
    )


def test_outside_safe_cell_without_recovery_is_infeasible_not_nan():
    sigma, rho = 1e-3, 0.08
    kw = two_robots(2 * rho - 4 * sigma, sigma=sigma, rho=rho)  # each 2σ outside F_i
    assert np.allclose(kw["safe"].slack(kw["positions"]), -2 * sigma)
    plan = plan_steps(**kw)
    assert plan.status.tolist() == [MotionStatus.INFEASIBLE] * 2
    assert np.all(plan.steps == 0.0) and not np.isnan(plan.steps).any()
    assert plan.n_infeasible == 2 and plan.n_failed == 0
    assert not plan.moving.any()


def test_inside_ap_keepout_without_recovery_is_infeasible():
    sigma = 1e-3
    kw = two_robots(1.0, sigma=sigma, aps=[[0.5 + 0.105 - 2 * sigma, 1.0]])
    plan = plan_steps(**kw)
    assert plan.status[0] == MotionStatus.INFEASIBLE and np.all(plan.steps[0] == 0.0)
    assert plan.status[1] == MotionStatus.MOVED


@pytest.mark.parametrize("allowed", [True, False], ids=["c>=0", "c<0"])
def test_recovery_steps_back_into_safe_cell(allowed):
    sigma, rho = 1e-3, 0.08
    kw = two_robots(2 * rho - 4 * sigma, sigma=sigma, rho=rho, recovery=True)
    if not allowed:
        kw["constraint"] = np.array([-0.01, -0.01])
        kw["allowed"] = np.array([False, False])
        # ∇c_i with a component along the retreat: recovery must not make c_i worse.
        kw["grad_constraint"] = np.array([[-0.5, 1.0], [0.5, 1.0]])
    before = kw["safe"].slack(kw["positions"])
    plan = plan_steps(**kw)
    assert plan.status.tolist() == [MotionStatus.RECOVERY] * 2
    assert plan.moving.all()
    assert np.all(np.linalg.norm(plan.steps, axis=1) <= sigma * (1 + 1e-9))
    after = kw["safe"].slack(kw["positions"] + plan.steps)
    # Each violated row's right-hand side is raised to −σ/2: the violation drops by σ/2.
    assert np.all(after >= before + 0.5 * sigma - 1e-12), (before, after)
    if not allowed:
        dc = np.einsum("ij,ij->i", kw["grad_constraint"], plan.steps)
        assert np.all(dc >= -1e-12)


def test_recovery_steps_out_of_ap_keepout():
    sigma, keepout = 1e-3, 0.105
    ap = np.array([[0.5 + keepout - 2 * sigma, 1.0]])
    kw = two_robots(1.0, sigma=sigma, aps=ap, keepout=keepout, recovery=True)
    before = ap_distance_after(kw, np.zeros((2, 2)))
    plan = plan_steps(**kw)
    assert plan.status[0] == MotionStatus.RECOVERY
    after = ap_distance_after(kw, plan.steps)
    assert after[0] >= before[0] + 0.5 * sigma - 1e-12


# ---------------------------------------------------------------------------- BFGS model

LO, HI = 1e-2, 1e2
VEC = st.tuples(st.floats(-1.0, 1.0, allow_nan=False), st.floats(-1.0, 1.0, allow_nan=False)).map(
    np.array
)


@settings(max_examples=200, deadline=None)
@given(seed=SEEDS, s=VEC, y=VEC, s_scale=st.floats(-12, -1), y_scale=st.floats(-8, 2))
def test_bfgs_keeps_spd_within_clamp(seed, s, y, s_scale, y_scale):
    m = random_spd(np.random.default_rng(seed), 1, LO, HI)
    step = (s * 10.0**s_scale)[None]
    new = bfgs_update(m, step, (y * 10.0**y_scale)[None], lo=LO, hi=HI)
    assert np.all(np.isfinite(new))
    np.testing.assert_allclose(new, np.transpose(new, (0, 2, 1)), rtol=0, atol=1e-12 * HI)
    w = np.linalg.eigvalsh(new)
    assert np.all(w >= LO * (1 - 1e-12)) and np.all(w <= HI * (1 + 1e-12)), w


@settings(max_examples=200, deadline=None)
@given(seed=SEEDS, s=VEC, y=VEC)
def test_bfgs_secant_equation_with_powell_damping(seed, s, y):
    rng = np.random.default_rng(seed)
    m = random_spd(rng, 1, 1e-2, 1e2)[0]
    assume(np.linalg.norm(s) > 1e-3 and np.linalg.norm(y) > 1e-3)
    grad_change = -y  # y = −Δ∇H for the minimised −H
    ms = m @ s
    sms, sy = s @ ms, s @ y
    theta = 1.0 if sy >= 0.2 * sms else 0.8 * sms / (sms - sy)
    r = theta * y + (1 - theta) * ms
    # Unclamped: a clamp range far outside the update's eigenvalues.
    new = bfgs_update(m[None], s[None], grad_change[None], lo=1e-300, hi=1e300)[0]
    w = np.linalg.eigvalsh(new)
    assume(w.min() > 1e-6 * w.max())  # keep the secant check well conditioned
    np.testing.assert_allclose(new @ s, r, rtol=1e-9, atol=1e-9 * np.linalg.norm(r))
    assert s @ r >= 0.2 * sms * (1 - 1e-12)
    if sy > 0.2 * sms:
        np.testing.assert_allclose(new @ s, y, rtol=1e-9, atol=1e-9 * np.linalg.norm(y))


def test_bfgs_zero_or_tiny_step_keeps_matrix():
    rng = np.random.default_rng(3)
    m = random_spd(rng, 4, LO, HI)
    step = np.array([[0.0, 0.0], [1e-13, 0.0], [0.0, -5e-13], [0.0, 0.0]])
    y = rng.normal(size=(4, 2))
    new = bfgs_update(m, step, y, lo=LO, hi=HI)
    np.testing.assert_array_equal(new, m)  # bit for bit: a still robot keeps its model
    # And a real step does change it (so the comparison above is not vacuous).
    moved = bfgs_update(m, np.ones((4, 2)) * 1e-3, y * 1e-3, lo=LO, hi=HI)
    assert np.all(np.abs(moved - m).max(axis=(1, 2)) > 1e-6)
    # Mixed: the still robots keep theirs bit for bit, the others get exactly their update.
    mixed = step.copy()
    mixed[1:3] = 1e-3
    both = bfgs_update(m, mixed, y * 1e-3, lo=LO, hi=HI)
    np.testing.assert_array_equal(both[[0, 3]], m[[0, 3]])
    alone = bfgs_update(m[1:3], mixed[1:3], y[1:3] * 1e-3, lo=LO, hi=HI)
    np.testing.assert_array_equal(both[1:3], alone)
    assert np.all(np.abs(both[1:3] - m[1:3]).max(axis=(1, 2)) > 1e-6)


@pytest.mark.parametrize("seed", range(6))
def test_bfgs_converges_to_quadratic_hessian(seed):
    """H(x) = −½ xᵀ A x + bᵀ x: ∇H = −A x + b, so the model of −∇²H must reach A when the
    steps alternate between two independent directions (here orthogonal, of varying length)."""
    rng = np.random.default_rng(seed)
    a = random_spd(rng, 1, 0.1, 10.0)[0]
    b = rng.normal(size=2)
    th = rng.uniform(0, np.pi)
    dirs = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    m = np.eye(2)[None]
    x = rng.normal(size=2)
    for k in range(100):
        s = 1e-3 * dirs[k % 2] * (1 + 0.5 * np.sin(k))
        grad_change = (-a @ (x + s) + b) - (-a @ x + b)
        m = bfgs_update(m, s[None], grad_change[None], lo=LO, hi=HI)
        x = x + s
    np.testing.assert_allclose(m[0], a, rtol=0, atol=1e-8 * np.abs(a).max())


def test_clamp_eigenvalues_examples():
    m = np.array([[[1e-5, 0.0], [0.0, 1e5]], [[2.0, 1.0], [1.0, 2.0]]])
    out = clamp_eigenvalues(m, LO, HI)
    np.testing.assert_allclose(out[0], np.diag([LO, HI]), rtol=1e-14)
    np.testing.assert_allclose(out[1], m[1], rtol=1e-14)


def test_options_reject_bad_values():
    with pytest.raises(ValueError, match="trust_region_m must be positive, got 0"):
        MotionOptions(trust_region_m=0.0, safety_margin_m=0.08, ap_keepout_m=0.1)
    with pytest.raises(ValueError, match="polygon_sides must be >= 3, got 2"):
        MotionOptions(trust_region_m=1e-3, safety_margin_m=0.08, ap_keepout_m=0.1, polygon_sides=2)


# --- against an independent solver (Clarabel through qpsolvers) -----------------------


def safety_rows(kw, i):
    """(G, h) of x_i + δ ∈ F_i and the AP tangent halfspaces, without any tightening."""
    x, safe, opts = kw["positions"], kw["safe"], kw["options"]
    sl = slice(safe.cell_start[i], safe.cell_start[i + 1])
    g = [safe.normal[sl]]
    h = [safe.offset[sl] - safe.normal[sl] @ x[i]]
    ap = kw["access_points"]
    if ap.size:
        d = x[i] - ap
        dist = np.linalg.norm(d, axis=1)
        near = dist < opts.ap_keepout_m + 4 * opts.trust_region_m
        g.append(-d[near] / dist[near, None])
        h.append(dist[near] - opts.ap_keepout_m)
    return np.vstack(g), np.concatenate(h)


def reference_step(kw, i):
    """Robot i's QP solved independently by Clarabel (interior point, other code base)."""
    opts = kw["options"]
    sigma, tol = opts.trust_region_m, opts.tolerance_m
    u, h = trust_polygon(sigma, opts.polygon_sides)
    gs, hs = safety_rows(kw, i)
    g_rows = [u, gs, -kw["grad_constraint"][i][None]]
    h_rows = [h, hs - tol, [kw["constraint"][i]]]
    nb = kw.get("neighbours")
    if nb is not None:
        mine = nb.robot == i
        g_rows.append(-nb.gradient[mine])
        h_rows.append(nb.value[mine])
    prob = Problem(
        sp.csc_matrix(kw["curvature"][i]),
        -kw["grad_coverage"][i],
        sp.csc_matrix(np.vstack(g_rows)),
        np.concatenate([np.asarray(r, dtype=float) for r in h_rows]),
    )
    sol = solve_problem(
        prob, solver="clarabel", tol_gap_abs=1e-14, tol_gap_rel=1e-14, tol_feas=1e-14, max_iter=500
    )
    return sol


@settings(max_examples=50, deadline=None)
@given(seed=SEEDS, protect=st.booleans())
def test_qp_matches_independent_solver(seed, protect):
    kw = instance(seed, protect=protect, pull=False)
    plan = plan_steps(**kw)
    sigma = kw["options"].trust_region_m
    for i in np.flatnonzero(kw["allowed"]):
        sol = reference_step(kw, i)
        # Clarabel at 1e-14 tolerances sometimes stops at "AlmostSolved": then only its
        # objective value serves as a reference (PIQP's was lower in every such case seen).
        almost = str(sol.extras.get("status")) == "AlmostSolved"
        found = sol.found or almost
        if plan.status[i] == MotionStatus.MOVED:
            assert found, (i, sol.extras)
            m, g = kw["curvature"][i], kw["grad_coverage"][i]

            def f(d, m=m, g=g):
                return 0.5 * d @ m @ d - g @ d

            # PIQP's step is feasible (rows tightened by tolerance_m, so ≤ the true rows) ...
            gs, hs = safety_rows(kw, i)
            assert np.all(gs @ plan.steps[i] <= hs + 1e-15)
            # ... and optimal in value: |Δf| ≤ |∇H|·|Δδ|, so a 1e-6 σ step accuracy allows
            # 1e-6 |∇H|σ ...
            scale = np.linalg.norm(g) * sigma
            assert f(plan.steps[i]) <= f(sol.x) + 1e-6 * scale
            # ... and in argmin, as sharply as the model's weakest curvature (1e-2) allows.
            # The reference is optimal in value only to its duality gap (1e-14): by strong
            # convexity its argmin may then sit sqrt(2·gap/λ_min) from the true one.
            if not almost:
                lam_min = np.linalg.eigvalsh(m)[0]
                ref_error = np.sqrt(2 * 1e-14 / lam_min)
                assert np.linalg.norm(plan.steps[i] - sol.x) <= 1e-5 * sigma + ref_error, (
                    i,
                    plan.steps[i],
                    sol.x,
                )
        else:
            assert plan.status[i] == MotionStatus.INFEASIBLE
            assert not found


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, protect=st.booleans())
def test_every_step_within_trust_region_exactly_random(seed, protect):
    kw = instance(seed, protect=protect, pull=False)
    plan = plan_steps(**kw)
    sigma = kw["options"].trust_region_m
    norm = np.linalg.norm(plan.steps, axis=1)
    assert np.all(norm <= sigma * (1 + 1e-15)), (norm / sigma - 1).max()


@pytest.mark.parametrize("seed", range(5))
def test_plan_steps_repeats_bitwise(seed):
    kw = instance(seed)
    first = plan_steps(**kw).steps
    for _ in range(3):
        assert np.array_equal(plan_steps(**kw).steps, first)


@settings(max_examples=60, deadline=None)
@given(seed=SEEDS, protect=st.booleans(), braking=st.booleans())
def test_ap_rows_from_k_d_trees_equal_the_full_table_bit_for_bit(seed, protect, braking):
    """Large teams take their AP keep-out rows from k-d trees instead of the (N, K) table:
    the same rows in the same order, hence the same plan to the last bit."""
    kw = instance(seed, protect=protect)
    if braking:
        n = kw["positions"].shape[0]
        rng = np.random.default_rng(seed)
        kw["extra_margin_m"] = rng.uniform(0, 3, n) * kw["options"].trust_region_m
    plans = []
    for dense_max in (10**9, 0):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(motion, "_DENSE_AP_MAX", dense_max)
            plans.append(plan_steps(**kw))
    assert np.array_equal(plans[0].steps, plans[1].steps)
    assert np.array_equal(plans[0].status, plans[1].status)


def test_bfgs_exact_model_emits_no_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = np.array([[1e-3, 0.0]])
        bfgs_update(np.eye(2)[None], s, -s, lo=1e-2, hi=1e2)


# --------------------------------------------------------- the full extra (braking) margin


def margin_rows(kw, steps):
    """Per safety row (F_i faces, then every (robot, AP) pair): the robot, the slack before
    and after the step (m), and the row's approach n·δ (m)."""
    safe, x = kw["safe"], kw["positions"]
    before = safe.offset - np.einsum("ej,ej->e", safe.normal, x[safe.cell])
    approach = np.einsum("ej,ej->e", safe.normal, steps[safe.cell])
    rob = [safe.cell]
    slack0, slack1, appr = [before], [before - approach], [approach]
    ap, keep = kw["access_points"], kw["options"].ap_keepout_m
    if ap.size:
        n, k = x.shape[0], ap.shape[0]
        rel = x[:, None] - ap[None]
        d0 = np.linalg.norm(rel, axis=2)
        d1 = np.linalg.norm(x[:, None] + steps[:, None] - ap[None], axis=2)
        outward = np.einsum("nkj,nj->nk", rel / d0[..., None], steps)
        rob.append(np.repeat(np.arange(n), k))
        slack0 += [(d0 - keep).ravel()]
        slack1 += [(d1 - keep).ravel()]
        appr += [-outward.ravel()]
    return tuple(np.concatenate(a) for a in (rob, slack0, slack1, appr))


@pytest.mark.parametrize("solver", ["exact", "piqp"])
@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_moved_robots_keep_the_full_extra_margin(solver, seed):
    """With an extra margin e_i (braking, latency, localisation), every robot that moved ends
    at least e_i inside each safety row (F_i face, AP keep-out) it had room for, and does not
    approach a row it was already within e_i of."""
    kw = instance(seed)
    kw["options"] = dataclasses.replace(kw["options"], solver=solver)
    n = kw["positions"].shape[0]
    rng = np.random.default_rng(seed)
    sigma = kw["options"].trust_region_m
    extra = rng.uniform(0, 3, n) * sigma
    plan = plan_steps(**kw, extra_margin_m=extra)
    moved = plan.status == MotionStatus.MOVED
    rob, slack0, slack1, approach = margin_rows(kw, plan.steps)
    e, mv = extra[rob], moved[rob]
    tol = kw["options"].tolerance_m
    room = mv & (slack0 >= e + tol)
    assert np.all(slack1[room] >= e[room] - 1e-12 * (1 + e[room])), (slack1 - e)[room].min()
    close = mv & (slack0 < e + tol)
    assert np.all(approach[close] <= 1e-12), approach[close].max()


def closed_form_case(slack_m, extra_m, solver):
    """Two robots in the unit square at y = 0.5 and x = 0.5 ∓ (0.1 + ``slack_m``), ρ = 0.1,
    σ = 0.01; robot 0 is pulled hard in +x toward its F_0 face x ≤ 0.4 (the bisector x = 0.5 moved
    in by ρ), with the extra margin ``extra_m``."""
    x = np.array([[0.4 - slack_m, 0.5], [0.6 + slack_m, 0.5]])
    arena = Arena.square(1.0)
    safe = safe_cells(voronoi(x, arena), arena, 0.1)
    kw = dict(
        positions=x,
        grad_coverage=np.array([[1e3, 0.0], [0.0, 0.0]]),
        curvature=np.stack([np.eye(2), np.eye(2)]),
        constraint=np.zeros(2),
        grad_constraint=np.zeros((2, 2)),
        allowed=np.array([True, False]),
        safe=safe,
        access_points=np.zeros((0, 2)),
        options=MotionOptions(
            trust_region_m=0.01, safety_margin_m=0.1, ap_keepout_m=0.05, solver=solver
        ),
        extra_margin_m=np.array([extra_m, 0.0]),
    )
    return plan_steps(**kw)


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_step_toward_a_face_stops_exactly_the_extra_margin_short(solver):
    """Slack 0.025 m, extra 0.02 m: the step in x is 0.025 − 0.02 − tol = 0.005 m (less than σ;
    half the margin would allow the whole σ = 0.01). Within the margin (slack 0.015) the
    robot does not approach the face."""
    plan = closed_form_case(0.025, 0.02, solver)
    assert plan.status[0] == MotionStatus.MOVED
    np.testing.assert_allclose(plan.steps[0], [0.005 - 1e-9, 0.0], rtol=0, atol=1e-8)
    inside = closed_form_case(0.015, 0.02, solver)
    assert inside.steps[0, 0] <= 1e-12
    free = closed_form_case(0.025, 0.0, solver)  # no margin: a full trust-region step
    assert free.steps[0, 0] > 0.0095


# ------------------------------------------------- exact boundaries and closed-form rows


def on_the_face(*, extra=None, recovery=False, solver="exact", slack=0.0, grad=(1.0, 0.3)):
    """Robots at (0.75 − slack, 1) and (1.25 + slack, 1) in the 2 m square with ρ = 0.25:
    robot 0's F_0 face x ≤ 0.75 (the bisector x = 1 moved in by ρ) has exactly ``slack``
    (0.0 in binary arithmetic when ``slack`` is 0), and ∇H pulls robot 0 across it."""
    arena = Arena.square(2.0)
    x = np.array([[0.75 - slack, 1.0], [1.25 + slack, 1.0]])
    safe = safe_cells(voronoi(x, arena), arena, 0.25)
    return plan_steps(
        positions=x,
        grad_coverage=np.array([grad, [0.0, 0.0]]),
        curvature=np.repeat(np.eye(2)[None], 2, axis=0),
        constraint=np.array([0.01, 0.01]),
        grad_constraint=np.zeros((2, 2)),
        allowed=np.array([True, False]),
        safe=safe,
        access_points=np.zeros((0, 2)),
        options=MotionOptions(
            trust_region_m=1e-3,
            safety_margin_m=0.25,
            ap_keepout_m=0.1,
            recovery=recovery,
            solver=solver,
        ),
        extra_margin_m=extra,
    )


@pytest.mark.parametrize("solver", ["exact", "piqp"])
@pytest.mark.parametrize("recovery", [False, True])
@pytest.mark.parametrize("extra", [None, 2e-4])
def test_robot_exactly_on_its_face_is_inside_and_does_not_cross(solver, recovery, extra):
    """Slack exactly 0: inside F_i (MOVED, not RECOVERY, and no σ/2 asked back), within any
    braking margin, so the step neither approaches the face nor is pushed off it."""
    e = None if extra is None else np.array([extra, 0.0])
    plan = on_the_face(extra=e, recovery=recovery, solver=solver)
    assert plan.status[0] == MotionStatus.MOVED
    assert abs(plan.steps[0, 0]) <= 1e-15, plan.steps[0]
    assert plan.steps[0, 1] > 0.2e-3  # it slides along the face


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_outside_without_recovery_the_faithful_row_lands_tolerance_inside(solver):
    """Without recovery a robot σ/4 outside F_i keeps the faithful row n·δ ≤ slack − tol, which
    the trust region can meet: it moves and ends exactly tol inside."""
    sigma, tol = 1e-3, 1e-9
    plan = on_the_face(slack=-0.25 * sigma, solver=solver)
    assert plan.status[0] == MotionStatus.MOVED
    np.testing.assert_allclose(plan.steps[0, 0], -0.25 * sigma - tol, rtol=0, atol=1e-13)


def triangle_corner(*, solver, allowed=True):
    """One robot on the bisector of the 60° corner of an equilateral triangle (side 2 m),
    σ = 1e-3 outside both walls' F_0 lines (ρ = 0.1), no coverage pull. Asking σ/2 back from
    both is infeasible inside the trust region (the two rows meet at distance σ); σ/4 is not.
    The own constraint row (c = 0, ∇c pointing out of the corner) conflicts with any retreat."""
    arena = Arena(np.array([[0.0, 0.0], [2.0, 0.0], [1.0, np.sqrt(3.0)]]))
    sigma, rho = 1e-3, 0.1
    r = 2.0 * (rho - sigma)  # distance ρ − σ from both walls
    x = np.array([[r * np.cos(np.pi / 6), r * np.sin(np.pi / 6)]])
    out = -np.array([[np.cos(np.pi / 6), np.sin(np.pi / 6)]])  # out of the corner
    return arena, plan_steps(
        positions=x,
        grad_coverage=np.zeros((1, 2)),
        curvature=np.eye(2)[None],
        constraint=np.zeros(1),
        grad_constraint=out,
        allowed=np.array([allowed]),
        safe=safe_cells(voronoi(x, arena), arena, rho),
        access_points=np.zeros((0, 2)),
        options=MotionOptions(
            trust_region_m=sigma,
            safety_margin_m=rho,
            ap_keepout_m=0.1,
            recovery=True,
            solver=solver,
        ),
    )


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_recovery_falls_back_to_a_quarter_trust_region_per_row(solver):
    """The staged attempts: with the communication row (infeasible), without it at σ/2 per
    row (infeasible), then σ/4 − tol per row: both rows bind, so each wall distance grows by
    exactly σ/4 + tol and the step is their intersection, (σ/2 + 2 tol) along the bisector."""
    sigma, tol = 1e-3, 1e-9
    arena, plan = triangle_corner(solver=solver)
    assert plan.status.tolist() == [MotionStatus.RECOVERY]
    bisector = np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)])
    np.testing.assert_allclose(plan.steps[0], (0.5 * sigma + 2 * tol) * bisector, atol=1e-12)


def pulled_at_an_ap(slack_m, extra_m, solver):
    """One robot at (1, 1) in the 2 m square pulled hard toward an AP straight ahead in +x,
    ``slack_m`` beyond the keep-out (0.1 m), with the extra margin ``extra_m``."""
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0]])
    return plan_steps(
        positions=x,
        grad_coverage=np.array([[1e3, 0.0]]),
        curvature=np.eye(2)[None],
        constraint=np.ones(1),
        grad_constraint=np.zeros((1, 2)),
        allowed=np.ones(1, dtype=bool),
        safe=safe_cells(voronoi(x, arena), arena, 0.08),
        access_points=np.array([[1.1 + slack_m, 1.0]]),
        options=MotionOptions(
            trust_region_m=1e-3, safety_margin_m=0.08, ap_keepout_m=0.1, solver=solver
        ),
        extra_margin_m=np.array([extra_m]),
    )


@pytest.mark.parametrize("solver", ["exact", "piqp"])
@pytest.mark.parametrize(("slack", "extra"), [(3.5e-3, 3e-3), (5.5e-3, 5e-3)])
def test_step_toward_an_ap_stops_the_extra_margin_short(solver, slack, extra):
    """The keep-out row's tangent halfspace is exact along the line to the AP: the step is
    slack − extra − tol (0.5 mm, half σ), also when the AP is farther than ap_keepout + 4σ
    but within reach once the extra margin is added."""
    plan = pulled_at_an_ap(slack, extra, solver)
    assert plan.status[0] == MotionStatus.MOVED
    np.testing.assert_allclose(plan.steps[0], [slack - extra - 1e-9, 0.0], rtol=0, atol=1e-11)


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_recovering_robot_not_allowed_does_not_worsen_a_positive_constraint(solver):
    """Algorithm 1 with hysteresis: c_i > 0 but not allowed. Recovering, its own row is
    ∇c_iᵀδ ≥ 0, not c_i + ∇c_iᵀδ ≥ 0: here ∇c_i points into F_i, so the retreat is free,
    but the slide along the face that ∇H asks for is cut to none across ∇c_i."""
    sigma = 1e-3
    kw = two_robots(0.16 - 4 * sigma, sigma=sigma, recovery=True)  # each 2σ outside F_i
    kw["options"] = dataclasses.replace(kw["options"], solver=solver)
    kw["constraint"] = np.array([0.5 * sigma, 0.5 * sigma])
    kw["allowed"] = np.array([False, False])
    kw["grad_constraint"] = np.array([[-1.0, -1.0], [1.0, -1.0]])
    plan = plan_steps(**kw)
    assert plan.status.tolist() == [MotionStatus.RECOVERY] * 2
    dc = np.einsum("ij,ij->i", kw["grad_constraint"], plan.steps)
    assert np.all(dc >= -1e-15), dc


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_recovery_steps_out_of_ap_keepout_with_either_solver(solver):
    sigma, keepout = 1e-3, 0.105
    ap = np.array([[0.5 + keepout - 2 * sigma, 1.0]])
    kw = two_robots(1.0, sigma=sigma, aps=ap, keepout=keepout, recovery=True)
    kw["options"] = dataclasses.replace(kw["options"], solver=solver)
    plan = plan_steps(**kw)
    assert plan.status.tolist() == [MotionStatus.RECOVERY, MotionStatus.MOVED]
    after = ap_distance_after(kw, plan.steps)
    assert after[0] >= keepout - 2 * sigma + 0.5 * sigma - 1e-12


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_step_at_a_polygon_vertex_is_within_the_trust_region_for_both_solvers(solver):
    """As above, for the reference solver too: its residue is scaled back into the polygon."""
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0]])
    sigma = 1e-3
    for deg in (165.0, 15.0, 100.0):
        a = np.deg2rad(deg)
        plan = plan_steps(
            positions=x,
            grad_coverage=1e3 * np.array([[np.cos(a), np.sin(a)]]),
            curvature=np.eye(2)[None],
            constraint=np.ones(1),
            grad_constraint=np.zeros((1, 2)),
            allowed=np.ones(1, dtype=bool),
            safe=safe_cells(voronoi(x, arena), arena, 0.08),
            access_points=np.zeros((0, 2)),
            options=MotionOptions(
                trust_region_m=sigma,
                safety_margin_m=0.08,
                ap_keepout_m=0.105,
                polygon_sides=8,
                solver=solver,
            ),
        )
        assert plan.status[0] == MotionStatus.MOVED
        u, h = trust_polygon(sigma, 8)
        assert np.all(u @ plan.steps[0] <= h * (1 + 1e-15))
        assert np.linalg.norm(plan.steps[0]) >= sigma * (1 - 1e-6)  # on the boundary


@pytest.mark.parametrize("solver", ["exact", "piqp"])
def test_robot_exactly_on_the_ap_keepout_is_not_recovering(solver):
    """‖x − a‖ = keep-out exactly (0.125 m, binary exact): inside, so MOVED, not RECOVERY."""
    arena = Arena.square(2.0)
    x = np.array([[1.0, 1.0]])
    plan = plan_steps(
        positions=x,
        grad_coverage=np.array([[0.0, 1.0]]),
        curvature=np.eye(2)[None],
        constraint=np.ones(1),
        grad_constraint=np.zeros((1, 2)),
        allowed=np.ones(1, dtype=bool),
        safe=safe_cells(voronoi(x, arena), arena, 0.08),
        access_points=np.array([[1.125, 1.0]]),
        options=MotionOptions(
            trust_region_m=1e-3,
            safety_margin_m=0.08,
            ap_keepout_m=0.125,
            recovery=True,
            solver=solver,
        ),
    )
    assert plan.status.tolist() == [MotionStatus.MOVED]
    assert plan.steps[0, 0] <= 1e-15
