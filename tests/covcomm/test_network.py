"""Network control step (Algorithm 1): the paper start, stationary robots, determinism,
non-mutation, locality, and the protect-neighbours rows against finite differences."""

import dataclasses
import hashlib
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import shortest_path

import covcomm.network as network_module
from covcomm.arena import Arena
from covcomm.channel import Channel, Links, links
from covcomm.coverage import evaluate
from covcomm.density import GaussianMixture, Sensing
from covcomm.geometry import safe_cells, voronoi
from covcomm.loop import build_network
from covcomm.motion import MotionOptions, MotionStatus, bfgs_update
from covcomm.network import AgentState, Network
from covcomm.routing import DualRouter, ReferenceStatus, constraint, solve_reference
from covcomm.scenario import load_scenario

# ---------------------------------------------------------------------------- fixtures


def paper(name="paper-slow"):
    s = load_scenario(name)
    return build_network(s), s.initial_positions()


def reference_state(net, x, extra_margin=1e-3, scale=(1.0, 1.0)):
    """Agent state whose λ is the centralised optimum for c_i ≥ m + extra_margin, so that
    the first step's routes are feasible and robots actually move; each λ_i is multiplied
    by a random factor in ``scale`` (below 1: some c_i start negative)."""
    cov = evaluate(voronoi(x, net.arena), net.density, net.sensing)
    lk = links(x, net.access_points, net.channel)
    ref = solve_reference(lk, cov.rates, margin=net.router.margin + extra_margin)
    assert ref.status is ReferenceStatus.OPTIMAL, ref.message
    factor = np.random.default_rng(7).uniform(*scale, len(x))
    return dataclasses.replace(net.initial_state(len(x)), multipliers=ref.lam * factor)


SIDE = 5.0
APS = np.array([[1.25, 1.25], [3.75, 1.25], [1.25, 3.75], [3.75, 3.75], [2.5, 2.5]])


def spread_network(*, protect=False):
    """40 robots spread over a 5 m square with 5 APs: many pairs are 3+ hops apart."""
    rng = np.random.default_rng(0)
    x = []
    while len(x) < 40:
        p = rng.uniform(0.15, SIDE - 0.15, 2)
        far_ap = np.min(np.linalg.norm(APS - p, axis=1)) > 0.2
        if far_ap and all(np.linalg.norm(p - q) > 0.25 for q in x):
            x.append(p)
    density = GaussianMixture(
        [1.0, 0.7, 0.5],
        [[1.0, 4.0], [4.0, 1.0], [2.5, 2.5]],
        [np.eye(2), 0.8 * np.eye(2), 2.0 * np.eye(2)],
        scale=1 / SIDE**2,
    )
    net = Network(
        arena=Arena.square(SIDE),
        density=density,
        sensing=Sensing(1.0),
        channel=Channel(0.3, 0.6),
        access_points=APS,
        router=DualRouter(),
        motion=MotionOptions(
            trust_region_m=1e-3,
            safety_margin_m=0.08,
            ap_keepout_m=0.105,
            protect_neighbours=protect,
        ),
    )
    state = dataclasses.replace(net.initial_state(40), multipliers=rng.uniform(0, 0.3, 40))
    return net, np.asarray(x), state


def hops(lk):
    """(N, N) hop counts over robot–robot links (APs do not relay)."""
    n = lk.n_robots
    rr = lk.dst < n
    adj = sp.coo_matrix((np.ones(rr.sum()), (lk.src[rr], lk.dst[rr])), shape=(n, n))
    return shortest_path(adj.tocsr(), unweighted=True)


def snapshot(cs):
    return (
        cs.targets,
        cs.plan.steps,
        cs.plan.status,
        cs.routing.T,
        cs.routing.lam,
        cs.routing.c,
        cs.grad_constraint,
        cs.coverage.rates,
        cs.coverage.grad_coverage,
        cs.state.curvature,
        cs.state.moving,
    )


def run(net, x, state, steps):
    out = []
    for _ in range(steps):
        cs = net.step(x, state)
        out.append(tuple(np.array(a, copy=True) for a in snapshot(cs)))
        x, state = cs.targets, cs.state
    return out


# ------------------------------------------------------------------ one step, Algorithm 1


@pytest.mark.parametrize("name", ["paper-slow", "guarded-slow"])
def test_paper_start_first_step_is_finite_and_stationary(name):
    net, x = paper(name)
    cs = net.step(x, net.initial_state(len(x)))
    for a in snapshot(cs) + (cs.state.multipliers, cs.state.last_gradient, cs.coverage.edge_cross):
        assert np.all(np.isfinite(a))
    assert np.isfinite(cs.coverage.coverage) and cs.coverage.coverage > 0
    if net.router.iterations == 1:
        # λ = 0 ⇒ T = 0 ⇒ c_i = −r_i (eq. 8).
        np.testing.assert_array_equal(cs.routing.T, 0.0)
        np.testing.assert_allclose(cs.constraint, -cs.coverage.rates, rtol=0, atol=1e-15)
    # From λ = 0 no route is feasible yet: Algorithm 1 keeps every robot still.
    assert np.all(cs.constraint < 0)
    assert np.all(cs.plan.status == MotionStatus.STATIONARY)
    assert np.all(cs.plan.steps == 0.0)
    np.testing.assert_array_equal(cs.targets, x)
    assert not cs.state.moving.any()


@pytest.mark.parametrize("name", ["paper-slow", "guarded-slow"])
def test_algorithm_1_only_robots_with_nonnegative_constraint_move(name):
    net, x = paper(name)
    state = reference_state(net, x, scale=(0.5, 1.5))  # some c_i < 0, some ≥ 0
    seen_both = False
    for _ in range(40):
        cs = net.step(x, state)
        c, status = cs.constraint, cs.plan.status
        still = c < 0
        assert np.all(status[still] == MotionStatus.STATIONARY)
        assert np.all(cs.plan.steps[still] == 0.0)
        assert np.all(status[~still] != MotionStatus.STATIONARY)
        sigma = net.motion.trust_region_m
        assert np.all(np.linalg.norm(cs.plan.steps, axis=1) <= sigma * (1 + 1e-8))
        np.testing.assert_array_equal(cs.targets, x + cs.plan.steps)
        seen_both |= bool(still.any() and (~still).any())
        x, state = cs.targets, cs.state
    assert seen_both


def test_resume_threshold_holds_stationary_robots():
    net, x = paper("guarded-slow")
    state = reference_state(net, x, extra_margin=0.0)
    c = net.step(x, state).constraint
    thr = float(np.median(c[c >= 0])) if np.any(c >= 0) else 0.0
    assert thr > 0
    held = dataclasses.replace(net, resume_threshold=thr)
    cs = held.step(x, dataclasses.replace(state, moving=np.zeros(len(x), dtype=bool)))
    np.testing.assert_array_equal(cs.constraint, c)
    low = c < thr
    assert low.any() and (~low).any()
    assert np.all(cs.plan.status[low] == MotionStatus.STATIONARY)
    assert np.all(cs.plan.status[~low] != MotionStatus.STATIONARY)
    # A robot that moved last step resumes at c_i ≥ 0 (the threshold is hysteresis only).
    moving = held.step(x, state)
    assert np.all(moving.plan.status[c >= 0] != MotionStatus.STATIONARY)


def act_at(net, x, c, *, moving=None):
    """Step 4 of Algorithm 1 at the paper start with the constraint values ``c`` imposed
    (∇c_i = 0, so the own row never binds): the plan."""
    seen = net.perceive(x, net.initial_state(len(x)))
    state = net.initial_state(len(x))
    if moving is not None:
        state = dataclasses.replace(state, moving=moving)
    plan, _ = net.act(
        x,
        state,
        grad_coverage=seen.coverage.grad_coverage,
        constraint=c,
        multipliers=seen.routing.lam,
        grad_constraint=np.zeros_like(x),
        safe=seen.safe,
        neighbours=None,
    )
    return plan


TINY = np.nextafter(0.0, 1.0)  # the smallest positive float, 5e-324


@pytest.mark.parametrize("name", ["paper-slow", "guarded-slow"])
def test_robots_at_exactly_zero_constraint_move(name):
    """Algorithm 1 moves robot i when c_i ≥ 0: at c_i = 0 (and −0.0) exactly it moves; at
    −5e-324, the largest negative float, it stays exactly still (no tolerance either way)."""
    net, x = paper(name)
    n = len(x)
    c = np.resize([0.0, -0.0, -TINY, TINY, -1e-3, 1e-3, 0.0], n)
    plan = act_at(net, x, c)
    go = c >= 0
    assert go.sum() == 10 and (~go).sum() == 4
    assert np.all(plan.status[go] == MotionStatus.MOVED)
    assert np.all(np.linalg.norm(plan.steps[go], axis=1) > 0)
    assert np.all(plan.status[~go] == MotionStatus.STATIONARY)
    assert np.all(plan.steps[~go] == 0.0)


def test_resume_threshold_at_equality():
    """With hysteresis h, a robot that moved resumes at c_i = 0 exactly and a stationary one
    at c_i = h exactly; one float below either, it stays."""
    net, x = paper("guarded-slow")
    h = 1e-3
    held = dataclasses.replace(net, resume_threshold=h)
    n = len(x)
    moving = np.arange(n) % 2 == 0
    c = np.where(moving, 0.0, h)
    below = np.where(moving, -TINY, np.nextafter(h, 0.0))
    assert np.all(act_at(held, x, c, moving=moving).status == MotionStatus.MOVED)
    assert np.all(act_at(held, x, below, moving=moving).status == MotionStatus.STATIONARY)


# --------------------------------------------------------------- determinism, mutation


@pytest.mark.parametrize("name", ["paper-slow", "guarded-slow"])
def test_same_inputs_give_bitwise_identical_50_steps(name):
    net, x = paper(name)
    state = reference_state(net, x)
    a = run(net, x, state, 50)
    other, xo, so = spread_network(protect=True)
    run(other, xo, so, 2)  # unrelated work in between must not matter
    b = run(net, x, state, 50)
    moved = sum(int(np.count_nonzero(snap[2] == MotionStatus.MOVED)) for snap in a)
    assert moved > 100  # the runs actually move
    for k, (sa, sb) in enumerate(zip(a, b, strict=True)):
        for u, v in zip(sa, sb, strict=True):
            assert u.dtype == v.dtype and np.array_equal(u, v), f"step {k} differs"


def digest(name, steps=50):
    """SHA-256 of every output array of ``steps`` network steps from the reference start."""
    net, x = paper(name)
    out = run(net, x, reference_state(net, x), steps)
    moved = sum(int(np.count_nonzero(snap[2] == MotionStatus.MOVED)) for snap in out)
    h = hashlib.sha256()
    for snap in out:
        for a in snap:
            h.update(str(a.dtype).encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return f"{h.hexdigest()}:{moved}"


def test_same_inputs_give_bitwise_identical_50_steps_in_fresh_interpreters():
    """Reproducibility of a run: two fresh interpreters give bitwise identical outputs."""
    code = (
        f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
        "import test_network as t; "
        "print(t.digest('paper-slow'), t.digest('guarded-slow'))"
    )
    outs = [
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
        ).stdout.split()
        for _ in range(2)
    ]
    assert outs[0] == outs[1]
    assert all(int(d.split(":")[1]) > 100 for d in outs[0])  # the runs actually move


def test_step_does_not_mutate_inputs():
    net, x, state = spread_network(protect=True)
    state = net.step(x, state).state  # with a history (BFGS, last position)
    x_copy = x.copy()
    fields = {
        f.name: np.array(getattr(state, f.name), copy=True) for f in dataclasses.fields(state)
    }
    margin = np.full(len(x), 0.01)
    margin_copy = margin.copy()
    cs = net.step(x, state, extra_margin_m=margin)
    np.testing.assert_array_equal(x, x_copy)
    np.testing.assert_array_equal(margin, margin_copy)
    for name, value in fields.items():
        np.testing.assert_array_equal(getattr(state, name), value, err_msg=name)
    # The new state is a new object with its own arrays.
    assert cs.state is not state
    assert not np.shares_memory(cs.state.multipliers, state.multipliers)


def test_agent_state_initial_and_agent_view():
    st = AgentState.initial(3, curvature=2.0)
    np.testing.assert_array_equal(st.curvature, np.repeat(2.0 * np.eye(2)[None], 3, axis=0))
    assert np.all(np.isnan(st.last_position)) and st.moving.all()
    view = st.agent(1)
    view["curvature"][0, 0] = 99.0
    assert st.curvature[1, 0, 0] == 2.0  # copies


def test_network_rejects_bad_hessian_clamp():
    net, _ = paper()
    with pytest.raises(ValueError, match="hessian_min=1.0 and hessian_max=0.5"):
        dataclasses.replace(net, hessian_min=1.0, hessian_max=0.5)


# ---------------------------------------------------------------------------- locality


def local_view(cs, i):
    lk = cs.links
    mine = lk.src == i
    return {
        "step": cs.plan.steps[i],
        "status": np.array(cs.plan.status[i]),
        "dst": lk.dst[mine],
        "T_out": cs.routing.T[mine],
        "c": np.array(cs.routing.c[i]),
        "lam": np.array(cs.state.multipliers[i]),
        "curvature": cs.state.curvature[i],
    }


def near_sets(cs, protect):
    """{i: robots whose position or λ may change i's decision}: every robot within two hops
    of, or a Voronoi neighbour of, a robot j whose constraint enters i's QP (j = i; with
    protect_neighbours also i's communication and Voronoi neighbours).

    Two hops, not one, is the honest bound: T_ji, which neighbour j sends to i, is j's
    water-filling solution and depends on the λ_l and R_jl of j's other neighbours l, so a
    robot two hops away can change c_i (`test_two_hop_lambda_reaches_c_i`). With
    protect_neighbours the rows c_j reach one hop and one Voronoi neighbour further."""
    tess = cs.tessellation
    h = hops(cs.links)
    out = {}
    for i in range(tess.n_robots):
        rows = {i}
        if protect:
            rows |= set(np.flatnonzero(h[i] == 1).tolist()) | set(tess.neighbours(i).tolist())
        near = set()
        for j in rows:
            near |= set(np.flatnonzero(h[j] <= 2).tolist()) | set(tess.neighbours(j).tolist())
        out[i] = near
    return out


def far_pairs(cs, protect, per_robot=3):
    """(i, k): i moved, k is outside i's neighbourhood (`near_sets`) but connected to i;
    for each i the ``per_robot`` nearest such k (in hops): the closest robots the locality
    claim covers."""
    h = hops(cs.links)
    near = near_sets(cs, protect)
    out = []
    for i in np.flatnonzero(cs.plan.status == MotionStatus.MOVED):
        cand = [k for k in np.argsort(h[i], kind="stable") if np.isfinite(h[i, k])]
        cand = [int(k) for k in cand if int(k) not in near[i]]
        out += [(int(i), k) for k in cand[:per_robot]]
    return out


@pytest.mark.parametrize("protect", [False, True], ids=["faithful", "protect"])
def test_locality_far_robot_does_not_change_decision(protect):
    net, x, state = spread_network(protect=protect)
    cs = net.step(x, state)  # one step of history for BFGS
    x1, state1 = cs.targets, cs.state
    base = net.step(x1, state1)
    pairs = far_pairs(base, protect)
    assert len(pairs) >= 6
    rng = np.random.default_rng(1)
    checked = 0
    for i, k in pairs[:: max(1, len(pairs) // 12)][:12]:
        xp = x1.copy()
        ang = rng.uniform(0, 2 * np.pi)
        xp[k] += 2e-3 * np.array([np.cos(ang), np.sin(ang)])
        lam = state1.multipliers.copy()
        lam[k] += 0.05
        pert = net.step(xp, dataclasses.replace(state1, multipliers=lam))
        if k in near_sets(pert, protect)[i]:
            continue  # the perturbation brought k into i's neighbourhood
        a, b = local_view(base, i), local_view(pert, i)
        np.testing.assert_array_equal(a["dst"], b["dst"])
        np.testing.assert_array_equal(a["status"], b["status"])
        for key in ("step", "T_out", "c", "lam", "curvature"):
            np.testing.assert_allclose(b[key], a[key], rtol=0, atol=1e-12, err_msg=f"{i} {k} {key}")
        # k's own decision did change (the perturbation is not vacuous).
        assert base.routing.lam[k] != pert.routing.lam[k]
        checked += 1
    assert checked >= 5


def test_locality_check_is_sensitive_to_a_voronoi_neighbour():
    """The same comparison notices a Voronoi neighbour moving: the check can fail."""
    net, x, state = spread_network()
    base = net.step(x, state)
    i = int(np.flatnonzero(base.plan.status == MotionStatus.MOVED)[0])
    j = int(base.tessellation.neighbours(i)[0])
    xp = x.copy()
    xp[j] += np.array([2e-3, 1e-3])
    pert = net.step(xp, state)
    assert np.abs(pert.plan.steps[i] - base.plan.steps[i]).max() > 1e-12


def test_two_hop_lambda_reaches_c_i():
    """Why the locality bound is two hops: with j's budget Σ_l T_jl ≤ 1 binding, λ_k of j's
    other neighbour k moves j's water level, hence T_ji and c_i, though k is not i's
    neighbour."""
    net, x, state = spread_network()
    lk = links(x, net.access_points, net.channel)
    h = hops(lk)
    vor = voronoi(x, net.arena)
    rel = np.zeros((len(x), len(x) + len(APS)))
    rel[lk.src, lk.dst] = lk.reliability
    has_ap = np.zeros(len(x), dtype=bool)
    has_ap[lk.src[lk.dst >= len(x)]] = True
    best, found = 0.0, None
    for i in range(len(x)):
        for k in np.flatnonzero(h[i] == 2):
            if k in vor.neighbours(i):
                continue
            for j in np.flatnonzero((h[i] == 1) & (h[k] == 1) & ~has_ap):
                score = min(rel[j, i], rel[j, k])
                if score > best:
                    best, found = score, (i, int(j), int(k))
    assert found is not None and best > 0.5
    i, j, k = found
    # j's positive gains go to i and k only (its other neighbours share λ_j), and
    # R_ji λ_j + R_jk λ_j > 2w: j's budget binds and splits between i and k.
    lam = np.zeros(len(x))
    others = lk.dst[(lk.src == j) & (lk.dst < len(x))]
    lam[others] = 2.0
    lam[[i, k]] = 0.0
    lam[j] = 2.0
    base = net.step(x, dataclasses.replace(state, multipliers=lam))
    T_ji = base.routing.T[(base.links.src == j) & (base.links.dst == i)]
    assert T_ji.size == 1 and T_ji[0] > 0
    lam2 = lam.copy()
    lam2[k] = 0.5
    pert = net.step(x, dataclasses.replace(state, multipliers=lam2))
    assert abs(pert.routing.c[i] - base.routing.c[i]) > 1e-6


# ------------------------------------------------------- protect-neighbours gradients


def capture_neighbours(monkeypatch, net, x, state):
    seen = {}
    original = network_module.plan_steps

    def spy(**kw):
        seen["neighbours"] = kw["neighbours"]
        return original(**kw)

    monkeypatch.setattr(network_module, "plan_steps", spy)
    cs = net.step(x, state)
    return cs, seen["neighbours"]


def c_fixed_T(net, lk, T, x):
    """c(x) with the link set and T held fixed, rates from the coverage layer at x."""
    nodes = np.concatenate([x, net.access_points])
    d = np.linalg.norm(nodes[lk.src] - nodes[lk.dst], axis=1)
    moved = Links(
        lk.src,
        lk.dst,
        d,
        net.channel.reliability(d),
        lk.derivative,
        lk.unit,
        lk.n_robots,
        lk.n_aps,
    )
    rates = evaluate(voronoi(x, net.arena), net.density, net.sensing).rates
    return constraint(moved, T, rates)


def neighbour_case(case: str, *, seed: int):
    """(network, positions, state) of a neighbour-row test: the guarded-slow start, jittered,
    or a spread team with neighbour protection."""
    if case == "guarded start":
        net, x = paper("guarded-slow")
        # The ring start is cocircular (a degenerate Voronoi vertex at each AP), where the
        # rates are only once differentiable and central differences are first order: jitter.
        x = x + np.random.default_rng(seed).normal(0, 5e-3, x.shape)
        return net, x, reference_state(net, x)
    return spread_network(protect=True)


@pytest.mark.parametrize("case", ["guarded start", "spread"])
def test_neighbour_rows_dense_and_unique_paths_agree(monkeypatch, case):
    # Small teams sum the rows in a dense pair table, large ones through np.unique: the same
    # rows, values and gradients, bit for bit.
    net, x, state = neighbour_case(case, seed=4)
    cs, dense = capture_neighbours(monkeypatch, net, x, state)
    assert cs.tessellation.n_robots**2 <= network_module._DENSE_PAIRS_MAX
    assert dense.robot.size > 0
    monkeypatch.setattr(network_module, "_DENSE_PAIRS_MAX", 0)
    _, sparse = capture_neighbours(monkeypatch, net, x, state)
    np.testing.assert_array_equal(dense.robot, sparse.robot)
    np.testing.assert_array_equal(dense.value, sparse.value)
    np.testing.assert_array_equal(dense.gradient, sparse.gradient)


@pytest.mark.parametrize("case", ["guarded start", "spread"])
def test_protect_neighbour_rows_match_finite_differences(monkeypatch, case):
    net, x, state = neighbour_case(case, seed=3)
    assert net.motion.protect_neighbours
    cs, nb = capture_neighbours(monkeypatch, net, x, state)
    assert nb is not None and nb.robot.size
    n = len(x)
    # One row per (i, j) with j a communication or Voronoi neighbour of i, value c_j.
    lk = cs.links
    rr = lk.dst < n
    expect = set(zip(lk.src[rr].tolist(), lk.dst[rr].tolist(), strict=True))
    pairs = cs.tessellation.neighbour_pairs
    expect |= {(int(a), int(b)) for a, b in pairs} | {(int(b), int(a)) for a, b in pairs}
    nbrs = {i: sorted(j for (a, j) in expect if a == i) for i in range(n)}
    for i in range(n):
        mine = nb.robot == i
        assert np.count_nonzero(mine) == len(nbrs[i])
        np.testing.assert_array_equal(np.sort(nb.value[mine]), np.sort(cs.routing.c[nbrs[i]]))
    # The rows do not name j; recover it from c_j (ties allowed: any candidate may match).
    j_of_row = [
        [j for j in nbrs[int(i)] if cs.routing.c[j] == v]
        for i, v in zip(nb.robot, nb.value, strict=True)
    ]
    g = nb.gradient
    # Finite differences of c_j in x_i, T fixed.
    hstep = 1e-6
    jac = {}
    for i in np.unique(nb.robot):
        cols = []
        for axis in range(2):
            xp, xm = x.copy(), x.copy()
            xp[i, axis] += hstep
            xm[i, axis] -= hstep
            cp = c_fixed_T(net, lk, cs.routing.T, xp)
            cm = c_fixed_T(net, lk, cs.routing.T, xm)
            cols.append((cp - cm) / (2 * hstep))
        jac[int(i)] = np.stack(cols, axis=1)  # (N, 2): ∂c_j/∂x_i
    for row, (i, cands) in enumerate(zip(nb.robot, j_of_row, strict=True)):
        errs = []
        for j in cands:
            fd = jac[int(i)][j]
            errs.append(np.linalg.norm(g[row] - fd) / (np.linalg.norm(fd) + 1e-4))
        assert min(errs) <= 1e-6, (int(i), cands, g[row], [jac[int(i)][j] for j in cands])


# ------------------------------------------------- the agent state and the step's parts


def test_agent_view_reads_every_field_of_its_row():
    n = 3
    st = AgentState(
        multipliers=np.array([0.1, 0.2, 0.3]),
        curvature=np.arange(n * 4, dtype=float).reshape(n, 2, 2),
        last_gradient=np.arange(n * 2, dtype=float).reshape(n, 2) + 10.0,
        last_position=np.arange(n * 2, dtype=float).reshape(n, 2) + 20.0,
        moving=np.array([True, False, True]),
    )
    view = st.agent(1)
    assert set(view) == {"multiplier", "curvature", "last_gradient", "last_position", "moving"}
    assert view["multiplier"] == 0.2 and view["multiplier"].dtype == float
    np.testing.assert_array_equal(view["curvature"], [[4.0, 5.0], [6.0, 7.0]])
    np.testing.assert_array_equal(view["last_gradient"], [12.0, 13.0])
    np.testing.assert_array_equal(view["last_position"], [22.0, 23.0])
    assert view["moving"].dtype == bool and not view["moving"]


def test_agent_state_initial_defaults():
    st = AgentState.initial(3)
    np.testing.assert_array_equal(st.multipliers, np.zeros(3))
    np.testing.assert_array_equal(st.curvature, np.repeat(np.eye(2)[None], 3, axis=0))
    for history in (st.last_gradient, st.last_position):
        assert history.shape == (3, 2) and history.dtype == float and np.isnan(history).all()
    assert st.moving.dtype == bool and st.moving.all()


@pytest.mark.parametrize(
    ("lo", "hi", "expect"), [(1e-2, 1e2, 1.0), (2.0, 5.0, 2.0), (0.1, 0.5, 0.5)]
)
def test_initial_state_curvature_is_the_identity_clamped(lo, hi, expect):
    """M_i starts at I with its eigenvalues clipped to [hessian_min, hessian_max]."""
    net, _ = paper()
    st = dataclasses.replace(net, hessian_min=lo, hessian_max=hi).initial_state(4)
    np.testing.assert_array_equal(st.curvature, np.repeat(expect * np.eye(2)[None], 4, axis=0))


def test_network_access_points_and_hessian_clamp_checks():
    net, _ = paper()
    flat = dataclasses.replace(net, access_points=[0, 1, 2, 1])  # integers, flat
    assert isinstance(flat.access_points, np.ndarray) and flat.access_points.dtype == float
    np.testing.assert_array_equal(flat.access_points, [[0.0, 1.0], [2.0, 1.0]])
    assert dataclasses.replace(net, hessian_min=0.5, hessian_max=0.5).hessian_min == 0.5
    full = "hessian_min=0.0 and hessian_max=100.0 must satisfy 0 < hessian_min <= hessian_max"
    with pytest.raises(ValueError, match=f"^{re.escape(full)}$"):
        dataclasses.replace(net, hessian_min=0.0)


def test_step_is_perceive_then_act_and_reports_its_parts():
    """`step` = `perceive` (cells, coverage, routing) then `act` on what was perceived, with
    the neighbour rows only when protect_neighbours is on; the timings name the four phases
    and add up to no more than the call took."""
    net, x = paper("guarded-slow")
    state = reference_state(net, x)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    cs = net.step(x, state, timings=timings)
    wall_s = time.perf_counter() - t0
    assert set(timings) == {"geometry", "coverage", "routing", "motion"}
    assert all(0.0 <= t <= wall_s for t in timings.values())
    assert sum(timings.values()) <= wall_s
    seen = net.perceive(x, state)
    for a, b in ((cs.safe.normal, seen.safe.normal), (cs.safe.offset, seen.safe.offset)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(cs.routing.c, seen.routing.c)
    assert net.motion.protect_neighbours
    plan, new_state = net.act(
        x,
        state,
        grad_coverage=seen.coverage.grad_coverage,
        constraint=seen.routing.c,
        multipliers=seen.routing.lam,
        grad_constraint=seen.grad_constraint,
        safe=seen.safe,
        neighbours=net.neighbour_constraints(seen),
    )
    np.testing.assert_array_equal(cs.plan.steps, plan.steps)
    np.testing.assert_array_equal(cs.targets, x + plan.steps)
    np.testing.assert_array_equal(cs.state.curvature, new_state.curvature)


def test_protect_neighbours_off_passes_no_neighbour_rows():
    on, x, state = spread_network(protect=True)
    off, _, _ = spread_network(protect=False)
    a, b = on.step(x, state), off.step(x, state)
    assert np.abs(a.plan.steps - b.plan.steps).max() > 1e-6  # the rows bind somewhere
    seen = off.perceive(x, state)
    plan, _ = off.act(
        x,
        state,
        grad_coverage=seen.coverage.grad_coverage,
        constraint=seen.routing.c,
        multipliers=seen.routing.lam,
        grad_constraint=seen.grad_constraint,
        safe=seen.safe,
        neighbours=None,
    )
    np.testing.assert_array_equal(b.plan.steps, plan.steps)


def test_grad_constraint_matches_finite_differences():
    """∇_{x_i}c_i of `perceive` (the link part minus ∇_{x_i}r_i, eq. 8 and 29) against central
    differences of c_i(x) with the links and T held fixed and r_i recomputed."""
    net, x, state = neighbour_case("guarded start", seed=5)
    seen = net.perceive(x, state)
    lk, T = seen.links, seen.routing.T
    h = 1e-6
    fd = np.empty_like(x)
    for i in range(len(x)):
        for axis in range(2):
            xp, xm = x.copy(), x.copy()
            xp[i, axis] += h
            xm[i, axis] -= h
            fd[i, axis] = (c_fixed_T(net, lk, T, xp)[i] - c_fixed_T(net, lk, T, xm)[i]) / (2 * h)
    assert np.abs(seen.coverage.grad_rates).max() > 1e-3  # the rate part is not negligible
    np.testing.assert_allclose(seen.grad_constraint, fd, rtol=1e-6, atol=1e-8)


def unit_square_net():
    """The paper network on the closed-form motion case of tests/covcomm/test_motion.py:
    ρ = 0.1, σ = 0.01, no APs."""
    net, _ = paper()
    motion = MotionOptions(trust_region_m=0.01, safety_margin_m=0.1, ap_keepout_m=0.05)
    return dataclasses.replace(net, motion=motion, access_points=np.zeros((0, 2)))


def act_two(net, slack_m, *, extra_m=None, frozen=None):
    """Robot 0 pulled hard in +x toward its F_0 face, ``slack_m`` away; robot 1 pulled in −x."""
    x = np.array([[0.4 - slack_m, 0.5], [0.6 + slack_m, 0.5]])
    arena = Arena.square(1.0)
    safe = safe_cells(voronoi(x, arena), arena, 0.1)
    return net.act(
        x,
        AgentState.initial(2),
        grad_coverage=np.array([[1e3, 0.0], [-1e3, 0.0]]),
        constraint=np.zeros(2),
        multipliers=np.zeros(2),
        grad_constraint=np.zeros((2, 2)),
        safe=safe,
        neighbours=None,
        extra_margin_m=extra_m,
        frozen=frozen,
    )


def test_act_keeps_the_extra_margin_in_closed_form():
    """Slack 0.025 m to the face, extra margin 0.02 m: the step is 0.005 m (−tol), not σ."""
    net = unit_square_net()
    free, _ = act_two(net, 0.025)
    assert free.steps[0, 0] > 0.0095 and free.steps[1, 0] < -0.0095  # about σ: unbound
    plan, _ = act_two(net, 0.025, extra_m=np.array([0.02, 0.0]))
    np.testing.assert_allclose(plan.steps[0], [0.005 - 1e-9, 0.0], rtol=0, atol=1e-8)
    np.testing.assert_array_equal(plan.steps[1], free.steps[1])


def test_step_passes_the_extra_margin_to_the_motion_qp():
    net, x = paper("guarded-slow")
    state = reference_state(net, x)
    margin = np.full(len(x), 0.05)
    with_margin = net.step(x, state, extra_margin_m=margin)
    seen = net.perceive(x, state)
    plan, _ = net.act(
        x,
        state,
        grad_coverage=seen.coverage.grad_coverage,
        constraint=seen.routing.c,
        multipliers=seen.routing.lam,
        grad_constraint=seen.grad_constraint,
        safe=seen.safe,
        neighbours=net.neighbour_constraints(seen),
        extra_margin_m=margin,
    )
    np.testing.assert_array_equal(with_margin.plan.steps, plan.steps)
    without = net.step(x, state)
    assert np.abs(with_margin.plan.steps - without.plan.steps).max() > 1e-6


def test_frozen_robots_stay_and_the_others_plan_as_without():
    net = unit_square_net()
    free, _ = act_two(net, 0.025)
    frozen = np.array([True, False])
    plan, st = act_two(net, 0.025, frozen=frozen)
    np.testing.assert_array_equal(plan.steps[0], [0.0, 0.0])
    assert plan.status[0] == MotionStatus.STATIONARY and not st.moving[0]
    np.testing.assert_array_equal(plan.steps[1], free.steps[1])
    assert plan.status[1] == free.status[1] == MotionStatus.MOVED and st.moving[1]
    assert free.steps[0, 0] > 0  # robot 0 would have moved


def test_curvature_is_updated_from_the_last_step_taken():
    """M_i(t_k) is the damped BFGS update of M_i(t_{k−1}) with s = x_i(t_k) − x_i(t_{k−1}) and
    the change of ∇_{x_i}H; a robot without a history (NaN, e.g. one that joined) keeps its
    matrix bit for bit while the others are updated as in a full-history step."""
    net, x = paper("guarded-slow")
    first = net.step(x, reference_state(net, x))
    x1, st1 = first.targets, first.state
    second = net.step(x1, st1)
    expect = bfgs_update(
        st1.curvature,
        x1 - x,
        second.coverage.grad_coverage - first.coverage.grad_coverage,
        lo=net.hessian_min,
        hi=net.hessian_max,
    )
    np.testing.assert_array_equal(second.state.curvature, expect)
    changed = np.abs(expect - st1.curvature).max(axis=(1, 2)) > 1e-9
    assert changed.sum() >= 7
    # Robots 0, 3 and 5 without a history; the others as above.
    fresh = np.zeros(len(x), dtype=bool)
    fresh[[0, 3, 5]] = True
    assert changed[fresh].all()
    history = {"last_position": st1.last_position.copy(), "last_gradient": st1.last_gradient.copy()}
    for a in history.values():
        a[fresh] = np.nan
    partial = net.step(x1, dataclasses.replace(st1, **history))
    np.testing.assert_array_equal(partial.state.curvature[fresh], st1.curvature[fresh])
    np.testing.assert_array_equal(partial.state.curvature[~fresh], expect[~fresh])


def test_integer_positions_are_read_as_metres():
    net, _, _ = spread_network()
    x = np.array([[1, 1], [2, 1], [1, 2], [3, 3]])
    state = net.initial_state(4)
    a, b = net.perceive(x, state), net.perceive(x.astype(float), state)
    assert a.positions.dtype == float
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.grad_constraint, b.grad_constraint)
