"""Each robot's own view: its cell against the partition, the view path against the vectorised
network with perfect delivery, and a robot's decision depending on nothing but what it holds."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcomm.arena import Arena
from covcomm.comms import FaultSchedule, LossModel, MessageController
from covcomm.comms.cells import own_cells
from covcomm.comms.views import view_cells, view_coverage
from covcomm.coverage import evaluate
from covcomm.geometry import voronoi
from covcomm.loop import build_network
from covcomm.scenario import apply_overrides, load_scenario

ARENA = Arena.square(2.0)


def _everyone(x):
    n = x.shape[0]
    return np.repeat(x[None], n, axis=0), ~np.eye(n, dtype=bool)


def _grid(k):
    g = np.linspace(0.3, 1.7, k)
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)


@pytest.mark.parametrize(
    "x",
    [
        load_scenario("paper-slow").initial_positions(),  # two cocircular rings
        _grid(4),  # cocircular squares
        np.array([[0.5, 1.0], [1.5, 1.0]]),
        np.array([[1.0, 1.0]]),
    ],
    ids=["rings", "grid", "two", "one"],
)
def test_own_cells_are_the_partitions_cells(x):
    dens, sens = load_scenario("paper-slow").density(), load_scenario("paper-slow").sensing()
    view, known = _everyone(x)
    cells = view_cells(x, view, known, ARENA, 0.08)  # no truth given: every cell its own
    ref = voronoi(x, ARENA)
    n = x.shape[0]
    np.testing.assert_allclose(cells.tessellation.areas[:n], ref.areas, rtol=0, atol=1e-12)
    got, want = view_coverage(cells, dens, sens), evaluate(ref, dens, sens)
    for a, b in [(got.rates, want.rates), (got.grad_rates, want.grad_rates)]:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)
    for i in range(n):  # the same neighbours
        mine = cells.other_robot()[cells.tessellation.edge_cell == i]
        assert sorted(mine[mine >= 0].tolist()) == ref.neighbours(i).tolist()
    # Found by the batch itself, cocircular sites included (no fallback partition).
    sites = np.stack([np.delete(x, i, axis=0) for i in range(n)]) if n > 1 else x[:, None] * 0
    _, failed = own_cells(x, sites, np.full(sites.shape[:2], n > 1), ARENA)
    assert not failed.any()


@settings(max_examples=60, deadline=None)
@given(
    st.integers(2, 16).flatmap(
        lambda n: st.lists(
            st.tuples(st.floats(0.05, 1.95), st.floats(0.05, 1.95)), min_size=n, max_size=n
        )
    )
)
def test_own_cells_match_voronoi_on_random_sites(points):
    x = np.array(points)
    if np.min(np.linalg.norm(x[:, None] - x[None], axis=2) + 10 * np.eye(len(x))) < 1e-3:
        return  # near-coincident sites: the partition rejects them
    n = x.shape[0]
    sites = np.stack([np.delete(x, i, axis=0) for i in range(n)])
    cells, failed = own_cells(x, sites, np.ones((n, n - 1), dtype=bool), ARENA)
    ref = voronoi(x, ARENA)
    areas = dict(zip(cells.robots.tolist(), cells.areas.tolist(), strict=True))
    for i in range(n):
        if failed[i]:
            continue  # the caller partitions it instead
        assert abs(areas[i] - ref.areas[i]) <= 1e-10


def _recorded(name="guarded-slow", steps=150):
    sc = load_scenario(name)
    net = build_network(sc)
    x = sc.initial_positions()
    state = net.initial_state(len(x))
    for _ in range(steps):
        ref = net.step(x, state)
        yield x, state, ref
        state, x = ref.state, x + ref.plan.steps


def test_views_with_perfect_delivery_agree_with_the_network():
    """Every robot planning from its own (perfect) view gives the vectorised step to
    rounding, step after step (the fast path is a shortcut, not a different algorithm)."""
    sc = load_scenario("guarded-slow")
    net = build_network(sc)
    mc = MessageController(
        net, loss=LossModel(), faults=FaultSchedule(), seed=0, control_period_s=0.01,
        views_always=True,
    )  # fmt: skip
    mc.reset(sc.n_robots)
    prev = None
    for k, (x, state, ref) in enumerate(_recorded()):
        mc.state, mc._k = state, k
        if prev is not None:  # what every robot received at the previous step
            mc._sync = (prev[0], prev[1].routing, prev[1].links, (k - 1) * 0.01)
        out = mc.plan(x, previous=None)
        assert not out.comms.fast
        np.testing.assert_array_equal(out.plan.status, ref.plan.status)
        np.testing.assert_allclose(out.plan.steps, ref.plan.steps, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out.comms.believed_constraint, ref.routing.c, atol=1e-15)
        np.testing.assert_allclose(out.routing.c, ref.routing.c, rtol=0, atol=1e-15)
        np.testing.assert_allclose(out.routing.lam, ref.routing.lam, rtol=0, atol=1e-14)
        np.testing.assert_allclose(out.state.curvature, ref.state.curvature, rtol=1e-9)
        assert out.coverage.coverage == ref.coverage.coverage
        prev = (x, ref)


def test_a_robot_decides_on_what_it_holds_only():
    """Robot i, receiving nothing this step, plans the same whatever every other robot does,
    holds or is: its decision is a function of x_i, its own state and its own inbox row."""
    sc = apply_overrides(
        load_scenario("guarded-slow"), ["comms.loss=fixed", "comms.loss_probability=0.3"]
    )
    from covcomm.sim import build_world

    mc = MessageController.from_scenario(sc, build_world(sc, "kinematic"))
    mc.reset(sc.n_robots)
    x = sc.initial_positions()
    for _ in range(120):  # varied inboxes
        x = x + mc.plan(x, previous=None).plan.steps
    n, k, t = sc.n_robots, mc._k, mc._k * mc.dt
    rounds = 2 * sc.routing.iterations_per_step + 3
    rng = np.random.default_rng(5)
    arrived = rng.random((rounds, n, n)) > 0.3
    arrived &= ~np.eye(n, dtype=bool)
    beacons = np.ones((n, 2), dtype=bool)
    fault = mc.faults.at(t, n_robots=n, n_aps=2)
    for i in (0, 6, 11):
        deaf = arrived.copy()
        deaf[:, i, :] = False
        a = copy.deepcopy(mc)
        base, *_ = a._view_step(x, t, k, fault, deaf, beacons, None, None)
        b = copy.deepcopy(mc)
        others = np.delete(np.arange(n), i)
        xp = x.copy()
        xp[others] += rng.uniform(-2e-3, 2e-3, (n - 1, 2))
        box = b._inbox
        for arr in (box.multiplier, box.routes, box.constraint):
            arr[others] += rng.uniform(0, 0.01, arr[others].shape)
        box.position[others] += rng.uniform(-1e-3, 1e-3, box.position[others].shape)
        lam = b.state.multipliers.copy()
        lam[others] += 0.05
        b.state = type(b.state)(
            multipliers=lam,
            curvature=b.state.curvature,
            last_gradient=b.state.last_gradient,
            last_position=b.state.last_position,
            moving=b.state.moving,
        )
        pert, *_ = b._view_step(xp, t, k, fault, deaf, beacons, None, None)
        assert np.array_equal(base.plan.steps[i], pert.plan.steps[i])
        assert base.plan.status[i] == pert.plan.status[i]
        assert base.routing.lam[i] == pert.routing.lam[i]
        assert np.array_equal(base.state.curvature[i], pert.state.curvature[i])
        assert not np.array_equal(base.plan.steps[others], pert.plan.steps[others])


def test_view_repair_spends_only_spare_time_on_links_that_can_take_more():
    """``repair=True`` under 30 % loss, 150 steps: each call only raises T, on a robot's own
    links into an AP or into a robot whose fresh broadcast shows surplus, by at most its share
    of that surplus; no robot spends more than all its time and no believed c_i falls."""
    from covcomm.comms.messages import MessageKind
    from covcomm.sim import build_world

    sc = apply_overrides(
        load_scenario("guarded-slow"), ["comms.loss=fixed", "comms.loss_probability=0.3"]
    )
    mc = MessageController.from_scenario(sc, build_world(sc, "kinematic"))
    mc.repair = True
    mc.reset(sc.n_robots)
    n, m = sc.n_robots, mc.network.router.margin
    seen = {"calls": 0, "added": 0.0}
    inner = mc._view_repair

    def checked(vl, T, c_view, t):
        T2, c2 = inner(vl, T, c_view, t)
        lk, box = vl.links, mc._inbox
        fresh = box.fresh(MessageKind.CONSTRAINT, t, mc.stale_after_s)
        senders = np.bincount(lk.dst, minlength=n + lk.n_aps)
        up = T2 > T + 1e-15
        assert (T2 >= T).all()
        assert (np.bincount(lk.src, weights=T2, minlength=n) <= 1.0 + 1e-12).all()
        for e in np.flatnonzero(up):
            i, j = int(lk.src[e]), int(lk.dst[e])
            if j < n:
                assert fresh[i, j]
                room = (box.constraint[i, j] - m) / senders[j]
                assert (T2[e] - T[e]) * lk.reliability[e] <= room + 1e-15
        assert (c2 >= np.minimum(c_view, m) - 1e-15).all()
        seen["calls"] += 1
        seen["added"] += float((T2 - T).sum())
        return T2, c2

    mc._view_repair = checked
    x = sc.initial_positions()
    for _ in range(150):
        x = x + mc.plan(x, previous=None).plan.steps
    assert seen["calls"] > 100 and seen["added"] > 0.0
