"""Routing (eq. 8, 15–18): closed-form primal vs PIQP, convergence to the centralised optimum,
finite-difference gradients, infeasibility reports, locality."""

import re

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st
from qpsolvers import Problem, solve_problem
from scipy.sparse.csgraph import shortest_path
from scipy.spatial import cKDTree

import covcomm.routing as routing
from covcomm.channel import Channel, Links, links
from covcomm.density import paper_density
from covcomm.routing import (
    REFERENCE_SOLVERS,
    DualRouter,
    ReferenceStatus,
    RoutingStatus,
    StepRule,
    check_gradients,
    constraint,
    constraint_gradient,
    curvature,
    dense,
    dual_update,
    neighbour_constraint_gradient,
    primal,
    reverse_links,
    solve_reference,
)

CH = Channel(0.3, 0.6)
APS = np.array([[0.6, 1.0], [1.4, 1.0]])
# Tight enough that PIQP's interior point resolves weakly active bounds (gain exactly 0 or
# exactly at the water level) to ~1e-9; at the defaults it stops at x ≈ 2e-7 there.
PIQP_TIGHT = {
    "eps_abs": 1e-13,
    "eps_rel": 1e-13,
    "eps_duality_gap_abs": 1e-16,
    "eps_duality_gap_rel": 1e-14,
    "max_iter": 1000,
}


# ------------------------------------------------------------------ configurations, rates


def grid_rates(x, side=2.0, cells=200):
    """r_i ≈ ∫_{V_i} exp(−‖q − x_i‖²) φ(q) dq by a midpoint grid with nearest-robot cells."""
    h = side / cells
    g = (np.arange(cells) + 0.5) * h
    q = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    _, owner = cKDTree(x).query(q)
    f = np.exp(-np.sum((q - x[owner]) ** 2, axis=1)) * paper_density()(q) * h * h
    return np.bincount(owner, weights=f, minlength=len(x))


def paper_start():
    ang = 2.0 * np.pi * np.arange(7) / 7
    ring = 0.2 * np.stack([np.cos(ang), np.sin(ang)], axis=1)
    return np.concatenate([APS[0] + ring, APS[1] + ring])


# The unconstrained coverage optimum (Lloyd fixed point of eq. 27 from the paper start, to
# 3 decimals): still feasible, with links down to R = 0.004 — the slow end for a fixed step.
SPREAD = np.array(
    [
        [0.770, 1.026],
        [0.773, 1.666],
        [0.274, 1.766],
        [0.279, 1.267],
        [0.282, 0.746],
        [0.263, 0.241],
        [0.755, 0.364],
        [1.750, 1.039],
        [1.757, 1.680],
        [1.262, 1.785],
        [1.258, 1.295],
        [1.250, 0.754],
        [1.240, 0.236],
        [1.747, 0.370],
    ]
)


def ap_grid(k, side):
    cols = int(np.ceil(np.sqrt(k)))
    rows = int(np.ceil(k / cols))
    gx = (np.arange(cols) + 0.5) * side / cols
    gy = (np.arange(rows) + 0.5) * side / rows
    return np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)[:k]


def random_connected(n, aps, side, seed, sep=0.12):
    """Grow robots 0.15–0.45 m from a random existing node: connected by construction."""
    rng = np.random.default_rng(seed)
    nodes, x = list(aps), []
    while len(x) < n:
        base = nodes[rng.integers(len(nodes))]
        ang, rad = rng.uniform(0, 2 * np.pi), rng.uniform(0.15, 0.45)
        p = base + rad * np.array([np.cos(ang), np.sin(ang)])
        inside = 0.05 < p[0] < side - 0.05 and 0.05 < p[1] < side - 0.05
        if inside and np.min(np.linalg.norm(np.asarray(nodes) - p, axis=1)) >= sep:
            x.append(p)
            nodes.append(p)
    return np.asarray(x)


def case(name):
    if name == "paper start":
        x, aps, side = paper_start(), APS, 2.0
    elif name == "spread":
        x, aps, side = SPREAD, APS, 2.0
    elif name == "random 14":
        x, aps, side = random_connected(14, APS, 2.0, seed=0), APS, 2.0
    else:  # scaled family: side 2·sqrt(N/14), one AP per 7 robots
        side = 2.0 * np.sqrt(50 / 14)
        aps = ap_grid(8, side)
        x = random_connected(50, aps, side, seed=0)
    return links(x, aps, CH), grid_rates(x, side), x, aps


CASES = ["paper start", "spread", "random 14", "random 50"]


def synthetic_links(src, dst, reliability, n, k):
    """Links with given (sorted) topology and reliabilities, for primal/constraint tests."""
    src, dst, rel = (np.asarray(a) for a in (src, dst, reliability))
    order = np.lexsort((dst, src))
    src, dst, rel = src[order].astype(np.intp), dst[order].astype(np.intp), rel[order]
    nl = src.size
    return Links(src, dst, np.ones(nl), rel.astype(float), np.zeros(nl), np.zeros((nl, 2)), n, k)


def random_graph(rng, n, k, p=0.4):
    """Symmetric random robot graph plus random robot → AP links; some robots isolated."""
    upper = np.triu(rng.random((n, n)) < p, 1)
    i, j = np.nonzero(upper)
    r_rr = rng.uniform(0.01, 1.0, i.size)
    ra = rng.random((n, k)) < 0.3
    ia, ja = np.nonzero(ra)
    src = np.r_[i, j, ia]
    dst = np.r_[j, i, n + ja]
    rel = np.r_[r_rr, r_rr, rng.uniform(0.01, 1.0, ia.size)]
    return synthetic_links(src, dst, rel, n, k)


def piqp_primal(lk, lam, w):
    """Each robot's local problem (eq. 16) solved by PIQP through qpsolvers."""
    lam_nodes = np.r_[lam, np.zeros(lk.n_aps)]
    a = lk.reliability * (lam[lk.src] - lam_nodes[lk.dst])
    out = np.zeros(lk.n_links)
    for i in range(lk.n_robots):
        idx = np.flatnonzero(lk.src == i)
        if idx.size == 0:
            continue
        d = idx.size
        prob = Problem(
            2.0 * w * np.eye(d), -a[idx], np.ones((1, d)), np.ones(1), lb=np.zeros(d), ub=np.ones(d)
        )
        sol = solve_problem(prob, solver="piqp", **PIQP_TIGHT)
        assert sol.found, f"PIQP failed on robot {i}"
        out[idx] = sol.x
    return out


# ------------------------------------------------------------------ primal (eq. 16–17)


def test_primal_closed_form_examples():
    # One robot, two AP links of gain a = 2 each, 2w = 2: water level ν = 1, T = 1/2 each.
    lk = synthetic_links([0, 0], [1, 2], [1.0, 1.0], 1, 2)
    np.testing.assert_array_equal(primal(lk, np.array([2.0])), [0.5, 0.5])
    # Unconstrained: Σ a⁺/2w ≤ 1 ⇒ T = a⁺/2w; negative gains give 0.
    lk = synthetic_links([0, 0, 1, 1], [1, 2, 0, 2], [0.5, 1.0, 0.5, 1.0], 2, 1)
    T = primal(lk, np.array([0.4, 0.8]))  # a = 0.5(0.4−0.8), 0.4, 0.5(0.8−0.4), 0.8
    np.testing.assert_allclose(T, [0.0, 0.2, 0.1, 0.4], rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("weight", [0.3, 1.0, 4.0])
def test_primal_matches_piqp(seed, weight):
    rng = np.random.default_rng(seed)
    n, k = int(rng.integers(1, 12)), int(rng.integers(1, 4))
    lk = random_graph(rng, n, k)
    scale = [0.0, 0.1, 1.0, 30.0][seed % 4]  # λ all 0 … every Σ_j T_ij ≤ 1 binding
    lam = scale * rng.random(n)
    T = primal(lk, lam, weight=weight)
    np.testing.assert_allclose(T, piqp_primal(lk, lam, weight), rtol=0, atol=1e-7)
    assert (T >= 0).all() and (np.bincount(lk.src, T, n) <= 1 + 1e-12).all()


def test_primal_degenerate_cases_match_piqp():
    # Robot 0: tied gains on four AP links (binding sum); robot 1: all gains negative
    # (λ_1 = 0 below its neighbours); robot 2: a single link with gain above 2w; robot 3: no
    # links; robot 4: gains tied exactly at the water level.
    src = [0, 0, 0, 0, 0, 1, 1, 2, 4, 4, 4]
    dst = [1, 2, 5, 6, 7, 0, 2, 5, 5, 6, 7]
    rel = [0.5, 0.5, 1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0, 1.0, 0.5]
    lk = synthetic_links(src, dst, rel, 5, 3)
    for lam in (np.array([3.0, 0.0, 3.0, 1.0, 1.0]), np.zeros(5), np.full(5, 2.0)):
        T = primal(lk, lam)
        np.testing.assert_allclose(T, piqp_primal(lk, lam, 1.0), rtol=0, atol=1e-7)
    T = primal(lk, np.array([3.0, 0.0, 3.0, 1.0, 1.0]))
    assert T[lk.src == 1].tolist() == [0.0, 0.0]  # negative gains send nothing
    assert T[lk.src == 2].tolist() == [1.0]  # single link saturates at 1


@settings(max_examples=40, deadline=None)
@given(
    gains=st.lists(st.floats(-3, 3, allow_nan=False), min_size=1, max_size=9),
    weight=st.floats(0.1, 5.0),
)
def test_primal_kkt_property(gains, weight):
    """Single robot with AP links of R = 1 and λ = 1 scaled: T is the KKT point."""
    g = np.round(np.asarray(gains), 1)  # rounding makes ties common
    d = g.size
    lk = synthetic_links(np.zeros(d), 1 + np.arange(d), np.abs(g) + 1e-3, 1, d)
    lam = np.array([1.0])
    a = lk.reliability  # gain = R · λ_0
    T = primal(lk, lam, weight=weight)
    s = T.sum()
    assert (T >= 0).all() and s <= 1 + 1e-12
    nu = 0.0 if a.clip(0).sum() <= 2 * weight else (a - 2 * weight * T)[T > 0].mean()
    np.testing.assert_allclose(T, np.maximum(a - nu, 0) / (2 * weight), atol=1e-12)
    if nu > 0:
        assert s == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------ constraint, dual


def test_constraint_chain_closed_form():
    # robot 0 → robot 1 → AP (node 2); rates 0.1, 0.2; R = 0.5, 1.
    lk = synthetic_links([0, 1, 1], [1, 0, 2], [0.5, 0.5, 1.0], 2, 1)
    T = np.array([0.4, 0.0, 0.3])  # sorted (0,1), (1,0), (1,2)
    c = constraint(lk, T, np.array([0.1, 0.2]))
    np.testing.assert_allclose(c, [0.5 * 0.4 - 0.1, 0.3 - 0.5 * 0.4 - 0.2], atol=1e-15)
    # h_i = (Σ_out R² + Σ_in R²)/2w
    np.testing.assert_allclose(curvature(lk, weight=2.0), [0.5 / 4, 1.5 / 4])


def test_dual_update_rules():
    lam, c = np.array([0.5, 0.0, 1.0]), np.array([0.2, 0.3, -0.4])
    h = np.array([2.0, 0.0, 0.5])
    fixed = dual_update(lam, c, rule="fixed", step_size=0.5, margin=0.1)
    np.testing.assert_allclose(fixed, [0.45, 0.0, 1.25])
    scaled = dual_update(
        lam, c, rule="scaled", step_size=1.0, margin=0.0, curvature=h, curvature_floor=0.1
    )
    np.testing.assert_allclose(scaled, [0.4, 0.0, 1.8])  # h_1 = 0 → floor 0.1
    with pytest.raises(ValueError, match="curvature"):
        dual_update(lam, c, rule="scaled", step_size=1.0)


# ------------------------------------------------------------------ convergence to (10)


@pytest.mark.parametrize("name", CASES)
def test_default_dual_converges_to_reference_within_500(name):
    lk, rates, _, _ = case(name)
    ref = solve_reference(lk, rates)
    assert ref.status is ReferenceStatus.OPTIMAL, ref.message
    assert ref.kkt_residual < 1e-7
    router = DualRouter()  # the default rule and step (module docstring)
    lam = np.zeros(lk.n_robots)
    for _ in range(500):
        res = router.step(lk, rates, lam)
        lam = res.lam
    assert np.abs(res.T - ref.T).max() <= 1e-4
    assert res.c.min() >= -1e-5
    assert np.abs(lam - ref.lam).max() <= 1e-3  # same sign convention as the iteration


def test_margin_shifts_the_optimum():
    lk, rates, _, _ = case("paper start")
    m = 0.002
    ref = solve_reference(lk, rates, margin=m)
    assert ref.status is ReferenceStatus.OPTIMAL
    assert ref.c.min() >= m - 1e-9
    router = DualRouter(margin=m, iterations=400)
    res = router.step(lk, rates, np.zeros(lk.n_robots))
    assert np.abs(res.T - ref.T).max() <= 1e-4
    assert res.c.min() >= m - 1e-5 and res.status is RoutingStatus.FEASIBLE


def test_fixed_step_cannot_serve_both_ends():
    """The measured reason for the default: ε = 0.5 oscillates at the dense start, ε = 0.25
    has not converged at the spread optimum after 1000 iterations; η = 1 does both."""
    start, spread = case("paper start"), case("spread")
    errs = {}
    for label, (lk, rates, _, _), router in (
        ("start ε=0.5", start, DualRouter(rule="fixed", step_size=0.5, iterations=1000)),
        ("spread ε=0.25", spread, DualRouter(rule="fixed", step_size=0.25, iterations=1000)),
        ("start η=1", start, DualRouter(rule="scaled", step_size=1.0, iterations=1000)),
        ("spread η=1", spread, DualRouter(rule="scaled", step_size=1.0, iterations=1000)),
    ):
        ref = solve_reference(lk, rates)
        errs[label] = np.abs(router.step(lk, rates, np.zeros(14)).T - ref.T).max()
    assert errs["start ε=0.5"] > 1e-2 and errs["spread ε=0.25"] > 1e-3
    assert errs["start η=1"] < 1e-6 and errs["spread η=1"] < 1e-6


# ------------------------------------------------------------------ infeasible networks


def isolated_case():
    x = np.vstack([paper_start(), [[1.0, 1.95]]])  # robot 14 out of range of everybody
    return links(x, APS, CH), grid_rates(x)


def test_reference_names_robot_out_of_range():
    lk, rates = isolated_case()
    ref = solve_reference(lk, rates)
    assert ref.status is ReferenceStatus.INFEASIBLE
    assert ref.unreachable == (14,) and ref.unroutable == (14,)
    assert ref.shortfall[14] == pytest.approx(rates[14], rel=1e-6)
    with pytest.raises(ValueError, match=r"robots \[14\] have no path to any access point"):
        ref.raise_if_infeasible()


def test_reference_names_capacity_bottleneck():
    # robot 1 reaches the AP only through robot 0, over a weak link (R < its rate).
    x = np.array([[0.0, 0.0], [0.58, 0.0]])
    lk = links(x, np.array([[-0.2, 0.0]]), CH)
    assert lk.reliability.max(initial=0) == 1.0 and lk.reliability.min() < 0.05
    ref = solve_reference(lk, np.array([0.01, 0.1]))
    assert ref.status is ReferenceStatus.INFEASIBLE and ref.unreachable == ()
    assert ref.unroutable == (1,)
    assert "robots [1] cannot route their rates" in ref.message
    # Feasible once the rate fits through the link.
    assert solve_reference(lk, np.array([0.01, 0.001])).status is ReferenceStatus.OPTIMAL


@pytest.mark.parametrize("rule,step", [("fixed", 0.25), ("scaled", 1.0)])
def test_dual_stays_finite_on_infeasible_network(rule, step):
    lk, rates = isolated_case()
    res = DualRouter(rule=rule, step_size=step, iterations=10_000).step(lk, rates, np.zeros(15))
    assert np.isfinite(res.T).all() and np.isfinite(res.lam).all() and np.isfinite(res.c).all()
    assert res.status is RoutingStatus.VIOLATED and not res.feasible[14]
    assert res.c[:14].min() >= -1e-5  # the others still route their own rates
    assert res.lam[14] > res.lam[:14].max()  # the multiplier of the stuck robot grows


# ------------------------------------------------------------------ gradients


def fd_jacobian(x, aps, lk, T, h=1e-6):
    """jac[i, j] = ∂c_j/∂x_i by central differences, links and T held fixed."""
    nodes_ap = np.asarray(aps)
    n = len(x)

    def c_of(xp):
        nodes = np.vstack([xp, nodes_ap])
        d = np.linalg.norm(nodes[lk.src] - nodes[lk.dst], axis=1)
        flow = T * CH.reliability(d)
        return np.bincount(lk.src, flow, n) - np.bincount(lk.dst, flow, n + len(aps))[:n]

    jac = np.zeros((n, n, 2))
    for i in range(n):
        for a in range(2):
            e = np.zeros_like(x)
            e[i, a] = h
            jac[i, :, a] = (c_of(x + e) - c_of(x - e)) / (2 * h)
    return jac


@pytest.mark.parametrize("name", ["spread", "random 14"])
def test_gradients_match_finite_differences(name):
    lk, _, x, aps = case(name)
    cubic = (lk.distance > CH.inner_m) & (lk.distance < CH.outer_m)
    assert cubic.sum() >= 4  # links where R' ≠ 0, or the test would be vacuous
    T = np.random.default_rng(3).random(lk.n_links) * 0.3
    jac = fd_jacobian(x, aps, lk, T)
    n = lk.n_robots
    own = constraint_gradient(lk, T)
    np.testing.assert_allclose(own, jac[np.arange(n), np.arange(n)], rtol=0, atol=1e-8)
    cross = neighbour_constraint_gradient(lk, T)
    rr = lk.dst < n
    np.testing.assert_allclose(cross[rr], jac[lk.src[rr], lk.dst[rr]], rtol=0, atol=1e-8)
    assert np.abs(cross[rr]).max() > 1e-2
    assert (cross[~rr] == 0).all()
    # ∂c_j/∂x_i vanishes for non-neighbours, so the link rows hold all of it.
    mask = np.zeros((n, n), bool)
    mask[lk.src[rr], lk.dst[rr]] = True
    mask[np.arange(n), np.arange(n)] = True
    assert np.abs(jac[~mask]).max(initial=0) < 1e-12
    assert max(check_gradients(x, aps, CH, T)) < 1e-8


def test_reverse_links_and_dense():
    lk, rates, _, _ = case("random 14")
    rev = reverse_links(lk)
    rr = lk.dst < lk.n_robots
    assert (lk.src[rev[rr]] == lk.dst[rr]).all() and (lk.dst[rev[rr]] == lk.src[rr]).all()
    assert (rev[~rr] == -1).all()
    T = DualRouter(iterations=200).step(lk, rates, np.zeros(14)).T
    D = dense(lk, T)
    assert D.shape == (14, 16)
    assert D[lk.src, lk.dst].tolist() == T.tolist()
    assert np.count_nonzero(D) == np.count_nonzero(T)


# ------------------------------------------------------------------ locality


def hops(lk):
    """Robot-graph hop distances (APs do not relay)."""
    rr = lk.dst < lk.n_robots
    n = lk.n_robots
    g = sp.coo_matrix((np.ones(rr.sum()), (lk.src[rr], lk.dst[rr])), shape=(n, n))
    return shortest_path(g, unweighted=True)


@pytest.mark.parametrize("heavy", [False, True], ids=["converged-lambda", "water-filling"])
def test_locality_bitwise(heavy):
    """T_i· uses λ_i, the neighbours' λ_j and i's links; c_i and λ_i use i's links and the
    T_ji its neighbours send. Those T_ji depend on the neighbours' own neighbours (through
    ν_j), so perturbing a robot k ≥ 2 hops away must leave T_i· bit-for-bit unchanged, and a
    robot ≥ 3 hops away must leave T_i·, c_i and λ_i unchanged."""
    _, rates, x, aps = case("random 50")
    lk = links(x, aps, CH)
    router = DualRouter()
    rng = np.random.default_rng(7)
    # uniform(0, 2): Σ_j T_ij ≤ 1 binds for 18 of the 50 robots, slack for the others.
    lam = rng.uniform(0, 2, 50) if heavy else router.step(lk, rates, np.zeros(50)).lam
    base = router.step(lk, rates, lam)
    if heavy:
        assert 10 <= np.count_nonzero(np.bincount(lk.src, base.T, 50) > 1 - 1e-12) <= 40
    dist = hops(lk)
    checked = {2: 0, 3: 0}
    for i in range(50):
        for min_hops in (2, 3):
            far = np.flatnonzero((dist[i] >= min_hops) & (dist[i] < np.inf))
            if far.size == 0:
                continue
            k = far[rng.integers(far.size)]
            x2, lam2, r2 = x.copy(), lam.copy(), rates.copy()
            x2[k] += rng.normal(0, 0.01, 2)
            lam2[k] = lam2[k] * 1.7 + 0.3
            r2[k] *= 1.3
            lk2 = links(x2, aps, CH)
            if hops(lk2)[i, k] < min_hops:
                continue
            res = router.step(lk2, r2, lam2)
            mine, mine2 = lk.src == i, lk2.src == i
            assert lk.dst[mine].tolist() == lk2.dst[mine2].tolist()
            assert np.array_equal(base.T[mine], res.T[mine2]), (i, k)
            if min_hops == 3:
                assert base.c[i] == res.c[i] and base.lam[i] == res.lam[i], (i, k)
            checked[min_hops] += 1
    assert checked[2] >= 30 and checked[3] >= 30


def test_locality_is_not_vacuous():
    """Perturbing a neighbour does change T_i·, and with binding Σ_j T_ji ≤ 1 a robot two hops
    away does change c_i (through the T_ji robot j sends) — so the checks above can fail, and
    the hop distances they use are the right ones."""
    lk, rates, x, aps = case("random 50")
    router = DualRouter()
    lam = np.random.default_rng(7).uniform(0, 2, 50)
    base = router.step(lk, rates, lam)
    dist = hops(lk)
    changed = {1: 0, 2: 0}
    for i in range(50):
        for d in (1, 2):
            for k in np.flatnonzero(dist[i] == d):
                lam2 = lam.copy()
                lam2[k] += 0.5
                res = router.step(lk, rates, lam2)
                if d == 1:
                    changed[1] += not np.array_equal(base.T[lk.src == i], res.T[lk.src == i])
                else:
                    changed[2] += base.c[i] != res.c[i]
    assert changed[1] >= 100 and changed[2] >= 30, changed  # of 332 and 366 pairs


# ------------------------------------------------------------------ the router's contract


def test_step_is_pure_and_does_not_mutate():
    lk, rates, _, _ = case("paper start")
    lam = np.random.default_rng(0).random(14)
    rates0, lam0 = rates.copy(), lam.copy()
    router = DualRouter(iterations=3)
    a, b = router.step(lk, rates, lam), router.step(lk, rates, lam)
    assert np.array_equal(rates, rates0) and np.array_equal(lam, lam0)
    assert np.array_equal(a.T, b.T) and np.array_equal(a.lam, b.lam) and a.iterations == 3
    # Three iterations in one call equal three calls of one iteration.
    one = DualRouter(iterations=1)
    r = one.step(lk, rates, lam)
    r = one.step(lk, rates, r.lam)
    r = one.step(lk, rates, r.lam)
    assert np.array_equal(r.T, a.T) and np.array_equal(r.lam, a.lam)


def test_router_rejects_bad_configuration_and_inputs():
    lk, rates, _, _ = case("paper start")
    with pytest.raises(ValueError, match="routing.rule must be one of"):
        DualRouter(rule="newton")
    with pytest.raises(ValueError, match="routing.step_size must be positive, got -1"):
        DualRouter(step_size=-1)
    with pytest.raises(ValueError, match="routing.weight must be positive, got 0"):
        DualRouter(weight=0)
    with pytest.raises(ValueError, match="routing.iterations must be >= 1, got 0"):
        DualRouter(iterations=0)
    with pytest.raises(ValueError, match="routing.margin must be >= 0"):
        DualRouter(margin=-0.1)
    assert DualRouter(rule="fixed").rule is StepRule.FIXED
    router = DualRouter()
    with pytest.raises(ValueError, match=r"rates must be \(14,\), got shape \(13,\)"):
        router.step(lk, rates[:13], np.zeros(14))
    with pytest.raises(ValueError, match=r"lam must be >= 0, got negative values at robots \[3\]"):
        router.step(lk, rates, np.where(np.arange(14) == 3, -1.0, 0.0))
    bad = rates.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match=r"rates must be finite.*robots \[5\]"):
        router.step(lk, bad, np.zeros(14))
    with pytest.raises(TypeError, match="links must be covcomm.channel.Links"):
        router.step("links", rates, np.zeros(14))


def test_status_at_exactly_zero_constraint_is_feasible():
    """One robot 0.1 m from an AP (R = 1), r = 0.1, λ = 0.2: T = λ/2w = 0.1 carries exactly
    r, so c = 0.0 and the routes are FEASIBLE; with r one float larger, c < 0: VIOLATED."""
    lk = links(np.array([[0.0, 0.0]]), np.array([[0.1, 0.0]]), CH)
    res = DualRouter().step(lk, np.array([0.1]), np.array([0.2]))
    assert res.c.tolist() == [0.0]
    assert res.status is RoutingStatus.FEASIBLE and res.feasible.tolist() == [True]
    worse = DualRouter().step(lk, np.array([np.nextafter(0.1, 1.0)]), np.array([0.2]))
    assert worse.c[0] < 0 and worse.c[0] > -1e-16
    assert worse.status is RoutingStatus.VIOLATED and worse.feasible.tolist() == [False]


# ------------------------------------------------------------------ the cvxopt path


@pytest.mark.parametrize("name", CASES[:3])
def test_reference_cvxopt_agrees_with_piqp(name):
    lk, rates, _, _ = case(name)
    for margin in (0.0, 0.002):
        a = solve_reference(lk, rates, margin=margin)
        b = solve_reference(lk, rates, margin=margin, solver="cvxopt")
        assert a.status is b.status is ReferenceStatus.OPTIMAL
        # strictly convex: one optimum; both solvers to their tolerances
        assert np.abs(a.T - b.T).max() < 1e-6
        assert a.objective == pytest.approx(b.objective, rel=1e-6, abs=1e-9)
        assert b.c.min() >= margin - 1e-7


def test_reference_cvxopt_names_the_same_infeasible_robots():
    lk, rates = isolated_case()
    a, b = solve_reference(lk, rates), solve_reference(lk, rates, solver="cvxopt")
    assert a.status is b.status is ReferenceStatus.INFEASIBLE
    assert a.unroutable == b.unroutable == (14,)
    assert np.abs(a.shortfall - b.shortfall).max() < 1e-5
    with pytest.raises(ValueError, match=r"solver='osqp' must be one of \['piqp', 'cvxopt'\]"):
        solve_reference(lk, rates, solver="osqp")


def test_reference_cvxopt_answers_capacity_bottlenecks_as_piqp():
    """Teams of 5–30 robots around one AP, rates up to 0.2: most have no feasible routing, and
    cvxopt ends the least-shortfall QP at a singular KKT matrix short of its tolerances. Its
    answer is kept (INFEASIBLE, not FAILED), with Σ s within 1e-6 of PIQP's (before the
    shortfall QP had a gap of its own, 27 of these 29 infeasible teams were FAILED)."""
    infeasible = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(5, 31))
        lk = links(rng.uniform(0.0, 1.5, (n, 2)), np.array([[0.0, 0.0]]), CH)
        rates = rng.uniform(0.0, 0.2, n)
        a = solve_reference(lk, rates, margin=0.002)
        b = solve_reference(lk, rates, margin=0.002, solver="cvxopt")
        assert b.status is a.status, seed
        if a.status is not ReferenceStatus.INFEASIBLE:
            continue
        infeasible += 1
        assert abs(a.shortfall.sum() - b.shortfall.sum()) < 1e-6, seed
    assert infeasible >= 20


# ------------------------------------------------------------------ closed forms, edge cases


def test_one_link_closed_form_at_any_weight():
    """One robot 0.1 m from an AP (R = 1) with rate r: the optimum routes T* = r at
    λ* = 2wr (eq. 16: T = Rλ/2w), objective −w r²; the router at λ = 2wr returns T = r."""
    lk = links(np.array([[0.0, 0.0]]), np.array([[0.1, 0.0]]), CH)
    r, w = 0.1, 2.0
    ref = solve_reference(lk, np.array([r]), weight=w)
    assert ref.status is ReferenceStatus.OPTIMAL
    np.testing.assert_allclose(ref.T, [r], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.lam, [2 * w * r], rtol=1e-7)
    assert ref.objective == pytest.approx(-w * r * r, rel=1e-7)
    assert ref.kkt_residual < 1e-8
    assert ref.unreachable == ref.unroutable == () and ref.shortfall.tolist() == [0.0]
    assert ref.message == "optimal: 1 robots, 1 links"
    res = DualRouter(weight=w).step(lk, np.array([r]), np.array([2 * w * r]))
    np.testing.assert_allclose(res.T, [r], rtol=1e-15)
    # h = R²/2w = 1/4, so the scaled step moves λ by η (c − m)/h = 4 (c − m).
    res = DualRouter(weight=w).step(lk, np.array([r]), np.array([0.0]))
    assert res.T.tolist() == [0.0] and res.lam == pytest.approx([4 * r])


def test_robots_without_links_or_rate():
    """An isolated robot with r = 0 needs no route: the QP is feasible (OPTIMAL, nobody
    unreachable), including with fewer links than robots and with no link at all."""
    x = np.array([[0.0, 0.0], [1.5, 1.5], [1.5, -1.5]])
    lk = links(x, np.array([[0.1, 0.0]]), CH)
    assert lk.n_links == 1
    rates = np.array([0.1, 0.0, 0.0])
    for solver in REFERENCE_SOLVERS:
        ref = solve_reference(lk, rates, solver=solver)
        assert ref.status is ReferenceStatus.OPTIMAL and ref.unreachable == (), solver
        np.testing.assert_allclose(ref.T, [0.1], rtol=0, atol=1e-8)
        # λ*_0 = 2wr; the isolated robots' constraints 0 ≥ 0 have no gradient, so their λ*
        # is not unique (any λ ≥ 0 is a multiplier).
        assert ref.lam.shape == (3,) and ref.lam[0] == pytest.approx(0.2, abs=1e-6)
    none = links(x[1:], np.array([[0.1, 0.0]]), CH)
    assert none.n_links == 0
    ref = solve_reference(none, np.zeros(2))
    assert ref.status is ReferenceStatus.OPTIMAL and ref.kkt_residual == 0.0
    assert ref.T.shape == (0,) and ref.objective == 0.0


def test_last_robot_without_links_and_no_ap_link():
    """The per-robot sums keep their length (N,) when the last robot has no link and no robot
    reaches an AP: c = −r there, h = 0, ∇c = 0, and the budgets still bind for the others."""
    # robots 0 ↔ 1 (R = 1 both ways), robot 2 isolated, one AP nobody reaches.
    lk = synthetic_links([0, 1], [1, 0], [1.0, 1.0], 3, 1)
    rates = np.array([0.1, 0.2, 0.3])
    lam = np.array([5.0, 0.0, 1.0])  # gain 5 > 2w on 0 → 1: Σ_j T_0j ≤ 1 binds
    T = primal(lk, lam)
    np.testing.assert_array_equal(T, [1.0, 0.0])
    np.testing.assert_allclose(constraint(lk, T, rates), [0.9, -1.2, -0.3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(curvature(lk), [1.0, 1.0, 0.0])
    grad = constraint_gradient(lk, T)
    assert grad.shape == (3, 2) and (grad == 0).all()  # R' = 0 on synthetic links
    assert neighbour_constraint_gradient(lk, T).shape == (2, 2)
    res = DualRouter().step(lk, rates, lam)
    assert res.c.shape == (3,) and res.lam[2] == pytest.approx(1.0 + 0.3 / 1e-3)


def test_unchecked_fast_paths_equal_the_checked_ones():
    """``check=False`` (the network's path) gives the same bits as the validated calls."""
    lk, rates, _, _ = case("random 14")
    lam = np.random.default_rng(2).uniform(0, 2, 14)
    a = DualRouter(iterations=3).step(lk, rates, lam)
    b = DualRouter(iterations=3).step(lk, rates, lam, check=False)
    for u, v in ((a.T, b.T), (a.lam, b.lam), (a.c, b.c)):
        np.testing.assert_array_equal(u, v)
    for fn in (constraint_gradient, neighbour_constraint_gradient):
        np.testing.assert_array_equal(fn(lk, a.T), fn(lk, a.T, check=False))
        with pytest.raises(ValueError, match=r"^T must be \(\d+,\), got shape \(3,\)$"):
            fn(lk, np.zeros(3))  # checked by default


def test_curvature_default_weight_and_dual_update_defaults():
    lk = synthetic_links([0, 0], [1, 2], [0.5, 1.0], 1, 2)
    np.testing.assert_array_equal(curvature(lk), [(0.25 + 1.0) / 2.0])  # w = 1
    lam, c = np.array([1.0, 1.0]), np.array([0.3, -0.2])
    np.testing.assert_allclose(dual_update(lam, c, rule="fixed", step_size=1.0), [0.7, 1.2])
    # Scaled, margin m = 0.1: λ − η (c − m)/h; h = 0 is floored at 1e-3 by default.
    h = np.array([2.0, 0.0])
    out = dual_update(lam, c, rule="scaled", step_size=1.0, margin=0.1, curvature=h)
    np.testing.assert_allclose(out, [1.0 - 0.2 / 2.0, 1.0 + 0.3 / 1e-3])
    msg = "rule='scaled' needs the curvature h (see `curvature`)"
    with pytest.raises(ValueError, match=f"^{re.escape(msg)}$"):
        dual_update(lam, c, step_size=1.0)


# ------------------------------------------------------------------ messages name the field


def test_every_input_check_names_its_field():
    lk, rates, x, aps = case("paper start")
    n, nl = 14, lk.n_links
    shape = r"must be \({}.\), got shape \(3,\)$"
    z2, h3 = np.zeros(2), np.zeros(3)
    calls = [
        ("T", nl, lambda: constraint(lk, np.zeros(3), rates)),
        ("rates", n, lambda: constraint(lk, np.zeros(nl), np.zeros(3))),
        ("T", nl, lambda: dense(lk, np.zeros(3))),
        ("lam", n, lambda: primal(lk, np.zeros(3))),
        ("c", 2, lambda: dual_update(np.zeros(2), np.zeros(3), rule="fixed", step_size=1.0)),
        ("curvature", 2, lambda: dual_update(z2, z2, step_size=1.0, curvature=h3)),
        ("lam", n, lambda: DualRouter().step(lk, rates, np.zeros(3))),
        ("rates", n, lambda: solve_reference(lk, np.zeros(3))),
        ("T", nl, lambda: check_gradients(x, aps, CH, np.zeros(3))),
    ]  # fmt: skip
    for name, size, call in calls:
        with pytest.raises(ValueError, match=f"^{name} " + shape.format(size)):
            call()
    bad = np.zeros(n)
    bad[4] = np.inf
    finite = r" must be finite, got non-finite values at robots \[4\]$"
    with pytest.raises(ValueError, match="^lam" + finite):
        DualRouter().step(lk, rates, bad)
    with pytest.raises(ValueError, match="^rates" + finite):
        solve_reference(lk, bad)
    for margin in (-0.1, np.inf):
        with pytest.raises(ValueError, match=rf"^routing.margin must be >= 0, got {margin}$"):
            solve_reference(lk, rates, margin=margin)
    with pytest.raises(TypeError, match="^links must be covcomm.channel.Links, got str$"):
        constraint("links", np.zeros(nl), rates)


def test_router_configuration_at_its_bounds():
    with pytest.raises(ValueError, match="^routing.step_size must be positive, got 0$"):
        DualRouter(step_size=0)
    for bad in (2.5, True):
        with pytest.raises(ValueError, match=f"^routing.iterations must be an integer, got {bad}$"):
            DualRouter(iterations=bad)
    for bad in (0.0, np.inf):
        with pytest.raises(
            ValueError, match=f"^routing.curvature_floor must be positive, got {bad}$"
        ):
            DualRouter(curvature_floor=bad)
    router = DualRouter(iterations=3.0)
    assert type(router.iterations) is int and router.iterations == 3


# ------------------------------------------------------------------ infeasible and failed


def bottlenecks():
    """Robots 1 and 2 reach the AP only through robot 0, each over a link of R ≈ 0.0127 (their
    least shortfall is r − R with T = 1 on it); robot 3 is out of everybody's range."""
    x = np.array([[0.0, 0.0], [0.58, 0.0], [0.0, 0.58], [1.5, 1.5]])
    lk = links(x, np.array([[-0.2, 0.0]]), CH)
    assert lk.src.tolist() == [0, 0, 0, 1, 2] and lk.dst.tolist() == [1, 2, 4, 0, 0]
    return lk, np.array([0.01, 0.1, 0.1, 0.05])


@pytest.mark.parametrize("solver", REFERENCE_SOLVERS)
def test_least_shortfall_in_closed_form(solver):
    lk, rates = bottlenecks()
    weak = lk.reliability[3]
    ref = solve_reference(lk, rates, solver=solver)
    assert ref.status is ReferenceStatus.INFEASIBLE
    assert ref.unreachable == (3,) and ref.unroutable == (1, 2, 3)
    np.testing.assert_allclose(ref.shortfall, [0.0, 0.1 - weak, 0.1 - weak, 0.05], atol=1e-7)
    short = f"{0.1 - weak:.3g}"
    assert ref.message == (
        "routing infeasible: robots [3] have no path to any access point; robots [1, 2] cannot "
        f"route their rates (shortfall 1: {short}, 2: {short})"
    )
    # The least-shortfall routes: T ∈ [0, 1], budgets kept, c_i + s_i ≥ m, c from T (eq. 8).
    assert (ref.T >= 0).all() and (ref.T <= 1).all()
    assert (np.bincount(lk.src, ref.T, 4) <= 1 + 1e-9).all()
    np.testing.assert_array_equal(ref.c, constraint(lk, ref.T, rates))
    assert (ref.c + ref.shortfall >= -1e-7).all()
    np.testing.assert_allclose(ref.T[3:], [1.0, 1.0], atol=1e-7)  # the weak links carry all
    assert np.isnan(ref.lam).all() and ref.lam.shape == (4,)
    assert np.isnan(ref.objective) and np.isnan(ref.kkt_residual)
    with pytest.raises(ValueError, match=f"^{re.escape(ref.message)}$"):
        ref.raise_if_infeasible()


def test_infeasible_within_tol_names_no_robot():
    lk, rates = bottlenecks()
    rates[3] = 0.0  # robot 3 needs no route
    ref = solve_reference(lk, rates, tol=1.0)
    assert ref.status is ReferenceStatus.INFEASIBLE and ref.unroutable == ()
    short = f"{0.1 - lk.reliability[3]:.3g}"
    assert ref.message == f"routing infeasible: infeasible within tol=1.0: max shortfall {short}"


def cap_cvxopt(monkeypatch, iterations):
    """Stop cvxopt after ``iterations`` interior-point iterations (a real, unconverged run)."""
    from cvxopt import solvers

    qp = getattr(solvers.qp, "uncapped", solvers.qp)

    def capped(*args, options, **kwargs):
        return qp(*args, options={**options, "maxiters": iterations}, **kwargs)

    capped.uncapped = qp
    monkeypatch.setattr(solvers, "qp", capped)


def assert_failed(ref, n, nl, unreachable, message):
    assert ref.status is ReferenceStatus.FAILED
    assert ref.unreachable == ref.unroutable == unreachable
    assert ref.T.shape == (nl,) and np.isnan(ref.T).all()
    for a in (ref.lam, ref.c, ref.shortfall):
        assert a.shape == (n,) and a.dtype == float and np.isnan(a).all()
    assert isinstance(ref.objective, float) and np.isnan(ref.objective)
    assert isinstance(ref.kkt_residual, float) and np.isnan(ref.kkt_residual)
    assert ref.message == message
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
        ref.raise_if_infeasible()


def test_a_solver_that_stops_early_is_reported_failed(monkeypatch):
    """PIQP capped at one iteration: FAILED (no certificate either way), every number NaN,
    the message naming the solver, the QP and PIQP's status; on the infeasible network the
    least-shortfall QP fails and the unreachable robot is still named."""
    monkeypatch.setitem(routing._PIQP, "max_iter", 1)
    lk, rates, _, _ = case("paper start")
    ref = solve_reference(lk, rates)
    status = "Status.PIQP_MAX_ITER_REACHED"
    msg = f"piqp failed on the routing QP (14 robots, {lk.n_links} links): {status}"
    assert_failed(ref, 14, lk.n_links, (), msg)
    lk, rates = isolated_case()
    msg = f"piqp failed on the shortfall QP: {status}; robots [14] have no path to an access point"
    assert_failed(solve_reference(lk, rates), 15, lk.n_links, (14,), msg)


def test_cvxopt_stopped_early_is_failed_not_a_verdict(monkeypatch):
    """cvxopt stopped after 2 iterations (status "unknown"): at a feasible point with an open
    duality gap the answer is FAILED, not OPTIMAL; at a point that violates the rows the
    least-shortfall QP is tried, and fails too; neither network is called infeasible."""
    cap_cvxopt(monkeypatch, 2)
    lk, rates, _, _ = case("paper start")
    msg = f"cvxopt failed on the routing QP (14 robots, {lk.n_links} links): UNKNOWN"
    assert_failed(solve_reference(lk, rates, solver="cvxopt"), 14, lk.n_links, (), msg)
    lk, rates, _, _ = case("spread")
    msg = "cvxopt failed on the shortfall QP: UNKNOWN"
    assert_failed(solve_reference(lk, rates, solver="cvxopt"), 14, lk.n_links, (), msg)
    lk, rates = isolated_case()
    msg = "cvxopt failed on the shortfall QP: UNKNOWN; robots [14] have no path to an access point"
    assert_failed(solve_reference(lk, rates, solver="cvxopt"), 15, lk.n_links, (14,), msg)


def test_cvxopt_stopped_near_the_optimum_is_kept_only_within_the_gap(monkeypatch):
    """Stopped after 13 iterations, short of its own tolerances (status "unknown") but with a
    duality gap below 1e-10 (6.6e-12): the point is kept, within 1e-5 of PIQP's optimum. After
    10 (gap 4e-8, T 4e-5 from the optimum) it is not."""
    lk, rates, _, _ = case("paper start")
    ref = solve_reference(lk, rates)
    cap_cvxopt(monkeypatch, 13)
    b = solve_reference(lk, rates, solver="cvxopt")
    assert b.status is ReferenceStatus.OPTIMAL
    assert np.abs(ref.T - b.T).max() < 1e-5 and b.kkt_residual < 1e-5
    cap_cvxopt(monkeypatch, 10)
    assert solve_reference(lk, rates, solver="cvxopt").status is ReferenceStatus.FAILED


def test_cvxopt_prints_nothing(capfd):
    lk, rates, _, _ = case("paper start")
    assert solve_reference(lk, rates, solver="cvxopt").status is ReferenceStatus.OPTIMAL
    assert capfd.readouterr().out == ""


def test_check_gradients_without_robot_links_and_at_integer_positions():
    """Two robots 1 m apart (no robot–robot link), each 0.5 m from the AP (R' ≠ 0)."""
    x, ap = np.array([[0, 0], [1, 0]]), np.array([[0.5, 0]])
    lk = links(x.astype(float), ap.astype(float), CH)
    assert lk.dst.tolist() == [2, 2] and (lk.derivative != 0).all()
    own, cross = check_gradients(x, ap, CH, np.array([0.3, 0.6]))
    assert own < 1e-8 and cross == 0.0
    assert (own, cross) == check_gradients(x.astype(float), ap.astype(float), CH, [0.3, 0.6])
