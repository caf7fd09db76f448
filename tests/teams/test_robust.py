"""The robust controller's mechanisms: speed governor, multiplier cap, feasibility restoration."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcomm.arena import Arena
from covcomm.channel import Channel, links
from covcomm.geometry import safe_cells, voronoi
from covcomm.loop import Simulation
from covcomm.routing import DualRouter, constraint, primal
from covcomm.scenario import apply_overrides, load_scenario
from covcomm.sim.calibration import speed_overshoot
from covcomm.teams import controller_class
from covcomm.teams.robust import (
    BrakingReserve,
    FeasibilityRestoration,
    MultiplierCap,
    RepairRouter,
    RobustController,
    RobustOptions,
    SpeedGovernor,
    admit_inflow,
    capacity_rows,
    delay_gain,
    first_hops,
    hold,
    kappa_from_overshoot,
    newton_lengths,
    path_capacity,
    repair_routes,
    robust_scenario,
    routes_at,
    safe_fraction,
    saturation_bound,
    saturation_cap,
)

CHANNEL = Channel(inner_m=0.3, outer_m=0.6)


def test_registered_and_builtins_name_it() -> None:
    assert controller_class("robust") is RobustController
    for name in ("robust-slow", "robust-fast"):
        assert load_scenario(name).controller == "robust"


# ------------------------------------------------------------------ speed governor


@pytest.mark.parametrize("zeta", [0.2, 0.45, 0.7])
def test_kappa_is_the_l1_gain_of_a_second_order_response(zeta: float) -> None:
    """(1 + M)/(1 − M) = ∫|h| for ÿ + 2ζω ẏ + ω² y = ω² u: the worst peak over |u| ≤ 1."""
    omega, dt = 40.0, 1e-5
    t = np.arange(0.0, 2.0, dt)
    wd = omega * np.sqrt(1 - zeta**2)
    h = omega**2 / wd * np.exp(-zeta * omega * t) * np.sin(wd * t)  # impulse response
    step = np.cumsum(h) * dt
    overshoot = step.max() - 1.0
    l1 = np.abs(h).sum() * dt
    assert overshoot == pytest.approx(np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rel=1e-3)
    assert 1.0 + kappa_from_overshoot(overshoot) == pytest.approx(l1, rel=2e-3)


def test_kappa_rejects_overshoot_outside_unit_interval() -> None:
    with pytest.raises(ValueError, match=r"overshoot=1\.0 must be in \[0, 1\)"):
        kappa_from_overshoot(1.0)


def test_governor_scales_long_steps_only_and_keeps_directions() -> None:
    g = SpeedGovernor(speed_mps=0.5, control_period_s=0.01, kappa=0.144)
    rng = np.random.default_rng(0)
    steps = rng.normal(scale=0.004, size=(200, 2))
    out = g.govern(steps)
    norm_in, norm_out = np.linalg.norm(steps, axis=1), np.linalg.norm(out, axis=1)
    assert norm_out.max() <= 0.5 / 1.144 * 0.01 * (1 + 1e-12)
    short = norm_in <= g.step_m
    np.testing.assert_array_equal(out[short], steps[short])
    # Same direction: the scaled step is s δ with s ∈ (0, 1].
    cross = steps[:, 0] * out[:, 1] - steps[:, 1] * out[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-18)
    assert np.all(np.einsum("ij,ij->i", steps, out) >= 0)


def test_governor_rejects_negative_kappa() -> None:
    with pytest.raises(ValueError, match=r"kappa=-0\.1 must be finite and >= 0"):
        SpeedGovernor(speed_mps=0.5, control_period_s=0.01, kappa=-0.1)


def test_calibration_rejects_bad_speed() -> None:
    with pytest.raises(ValueError, match=r"speed_mps=0\.0 must be finite and > 0"):
        speed_overshoot(load_scenario("paper-fast"), 0.0)


# ------------------------------------------------------------------ multiplier cap


def test_multiplier_above_the_cap_changes_no_route_on_links_above_the_floor() -> None:
    """A chain of robots to an AP, every link R ≥ R_floor: routes at λ = cap and at 10 × cap
    with the same differences between neighbours are the same (all saturated)."""
    x = np.array([[0.1, 0.5], [0.45, 0.5], [0.8, 0.5]])
    ap = np.array([[1.15, 0.5]])
    lk = links(x, ap, CHANNEL)
    floor = float(lk.reliability.min())
    cap = MultiplierCap(weight=1.0, n_robots=3, reliability_floor=floor)
    step = 2.0 / floor  # the fall per hop that saturates every link
    lam = cap.max_multiplier - step * np.arange(3)
    t1 = primal(lk, lam)
    t2 = primal(lk, lam + 9 * cap.max_multiplier)
    downstream = lk.dst == lk.src + 1
    np.testing.assert_allclose(t1[downstream], 1.0)
    np.testing.assert_array_equal(t1[downstream], t2[downstream])
    clipped, above = cap.clip(np.array([0.0, cap.max_multiplier, 1e5]))
    assert above == 1
    assert clipped.tolist() == [0.0, cap.max_multiplier, cap.max_multiplier]


@pytest.mark.parametrize("far", [0.5, 0.401])
def test_saturation_bound_is_tight_for_two_ap_links(far: float) -> None:
    """One robot, two AP links R_1 > R_2 (far apart, and within 1 % of each other): all its
    time on the first exactly from λ = 2w/(R_1 − R_2) (λ R_1 ≥ 2w is weaker), and not just
    below it."""
    lk = links(np.array([[0.0, 0.0]]), np.array([[0.4, 0.0], [-far, 0.0]]), CHANNEL)
    r1, r2 = lk.reliability
    assert r1 > r2 > 0
    for w in (1.0, 2.5):
        bound = float(saturation_bound(lk, np.zeros(1), weight=w)[0])
        assert bound == pytest.approx(2 * w / (r1 - r2), rel=1e-12)
        np.testing.assert_allclose(primal(lk, np.array([bound]), weight=w), [1.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(primal(lk, np.array([1e6]), weight=w), [1.0, 0.0], atol=1e-12)
        below = primal(lk, np.array([0.99 * bound]), weight=w)
        assert below[1] > 1e-3  # the second link still carries time


def test_saturation_bound_of_a_relay_is_above_its_senders() -> None:
    """A relay that receives a route is never lowered below its senders' multipliers (a lower
    λ would draw more of their time into it), though its own time is all on its AP link."""
    x = np.array([[0.1, 0.5], [0.6, 0.5]])
    lk = links(x, np.array([[0.8, 0.5]]), CHANNEL)
    assert lk.n_links == 3  # 0 → 1, 1 → 0, 1 → AP (R = 1): robot 0 has no AP link
    lam = np.array([500.0, 400.0])
    bound = saturation_bound(lk, lam, weight=1.0)
    assert bound[1] == lam[0]
    out = saturation_cap(lk, lam, weight=1.0)
    np.testing.assert_allclose(primal(lk, out), primal(lk, lam), atol=1e-12)
    assert out[0] < lam[0] and out[1] == lam[1]  # robot 0: all its time on its one link


def test_saturation_bound_with_tied_best_links_is_infinite() -> None:
    """Two links of the same R: the split between them never settles, so no bound."""
    lk = links(np.array([[0.0, 0.0]]), np.array([[0.4, 0.0], [-0.4, 0.0]]), CHANNEL)
    assert lk.reliability[0] == lk.reliability[1]
    assert saturation_bound(lk, np.zeros(1), weight=1.0)[0] == np.inf


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 25), scale=st.floats(1.0, 1e4))
def test_saturation_cap_changes_no_route(seed: int, n: int, scale: float) -> None:
    """On random teams and multipliers: the capped multipliers give the same routes to 1e-12,
    and they are min(λ, λ̄) robot by robot."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 2.0, (n, 2))
    aps = rng.uniform(0.0, 2.0, (2, 2))
    lk = links(x, aps, CHANNEL)
    lam = rng.uniform(0.0, scale, n) * (rng.random(n) < 0.7)
    out = saturation_cap(lk, lam, weight=1.0)
    bound = saturation_bound(lk, lam, weight=1.0)
    np.testing.assert_allclose(primal(lk, out), primal(lk, lam), atol=1e-12)
    # Every robot at min(λ, λ̄): the bound alone keeps the routes (the cap's route test, a
    # guard against rounding, reverts nothing).
    np.testing.assert_array_equal(out, np.minimum(lam, bound))


def test_saturation_cap_stops_a_stuck_robot_winding_up() -> None:
    """A robot whose only link cannot carry its rate (c < 0 for ever): the dual iteration
    alone raises λ without bound; with the saturation cap after every step λ stays within
    one dual step of 2w/R, and the routes are the same throughout."""
    lk = links(np.array([[0.0, 0.0]]), np.array([[0.5, 0.0]]), CHANNEL)
    (r,) = lk.reliability
    rates = np.array([r + 0.05])  # more than the link carries
    router = DualRouter(iterations=5, margin=0.002)
    free = capped = np.zeros(1)
    for _ in range(200):
        a = router.step(lk, rates, free)
        b = router.step(lk, rates, capped)
        np.testing.assert_allclose(a.T, b.T, atol=1e-12)
        free, capped = a.lam, saturation_cap(lk, b.lam, weight=1.0)
    assert free[0] > 100 * 2 / r
    assert capped[0] == pytest.approx(2 / r, rel=1e-12)


# ------------------------------------------------------------------ restoration


def test_first_hop_is_the_most_reliable_path() -> None:
    # Robot 0 reaches the AP directly only over a weak link (0.55 m); through robot 1 both
    # hops are at full reliability (0.3 m each).
    x = np.array([[0.0, 0.0], [0.3, 0.0]])
    ap = np.array([[0.55, 0.0]])
    lk = links(x, ap, CHANNEL)
    assert first_hops(lk).tolist() == [1, 2]
    lone = links(np.array([[0.0, 0.0], [3.0, 0.0]]), ap, CHANNEL)
    assert first_hops(lone).tolist() == [2, -1]


def test_holding_robot_keeps_no_step_away_from_its_first_hop() -> None:
    x = np.array([[0.0, 0.0], [0.3, 0.0]])
    ap = np.array([[0.55, 0.0]])
    lk = links(x, ap, CHANNEL)  # first hops: robot 0 → robot 1, robot 1 → the AP
    steps = np.array([[-0.004, 0.001], [0.002, 0.003]])
    out = hold(steps, x, ap, lk, np.array([True, True]))
    # Away from robot 1: the tangential millimetre is kept, bent inward by ‖δ_t‖²/2d, so the
    # distance to the hop is the same to fourth order (|d′ − d| ≤ ‖δ_t‖⁴ / 8d³).
    np.testing.assert_allclose(out[0], [1e-6 / 0.6, 0.001], rtol=1e-12)
    d_new = np.linalg.norm(x[0] + out[0] - x[1])
    assert abs(d_new - 0.3) <= 1e-12 / (8 * 0.3**3) + 1e-16
    assert out[1].tolist() == steps[1].tolist()  # toward the AP: kept
    np.testing.assert_array_equal(hold(steps, x, ap, lk, np.array([False, False])), steps)


@settings(max_examples=60, deadline=None)
@given(
    angle=st.floats(0.0, 2 * np.pi),
    step_angle=st.floats(0.0, 2 * np.pi),
    step_m=st.floats(1e-5, 5e-3),
    dist_m=st.floats(0.2, 0.59),
)
def test_held_step_never_increases_the_distance_to_the_hop_beyond_fourth_order(
    angle: float, step_angle: float, step_m: float, dist_m: float
) -> None:
    hop = np.array([1.0, 1.0])
    x = np.array([hop, hop + dist_m * np.array([np.cos(angle), np.sin(angle)])])
    # The AP behind robot 0: robot 1 (≥ 0.6 m from it, out of range) routes through robot 0.
    ap = (hop - 0.4 * np.array([np.cos(angle), np.sin(angle)]))[None]
    lk = links(x, ap, CHANNEL)
    assert first_hops(lk)[1] == 0
    steps = np.zeros((2, 2))
    steps[1] = step_m * np.array([np.cos(step_angle), np.sin(step_angle)])
    out = hold(steps, x, ap, lk, np.array([False, True]))
    d_new = np.linalg.norm(x[1] + out[1] - hop)
    assert d_new <= dist_m + step_m**4 / (8 * dist_m**3) + 1e-15
    assert np.linalg.norm(out[1]) <= step_m * (1 + 1e-12)  # never longer than the plan


def test_safe_fraction_cuts_at_the_cell_edge_and_the_keepout() -> None:
    x = np.array([[0.5, 1.0], [1.5, 1.0]])
    arena = Arena(np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]))
    cells = safe_cells(voronoi(x, arena), arena, 0.08)
    # Robot 0 toward the bisector x = 1 (shrunk to 0.92), 1 m step: cut at 0.42 m.
    steps = np.array([[1.0, 0.0], [0.0, 0.0]])
    s = safe_fraction(x, steps, cells, np.zeros(2), np.zeros((0, 2)), np.zeros(2))
    assert s[0] == pytest.approx(0.42)
    # With an extra margin of 0.02 m the edge is at 0.90.
    s = safe_fraction(x, steps, cells, np.full(2, 0.02), np.zeros((0, 2)), np.zeros(2))
    assert s[0] == pytest.approx(0.40)
    # An AP at (0.8, 1.0) with keep-out 0.1: the step stops at 0.2 m.
    s = safe_fraction(x, steps, cells, np.zeros(2), np.array([[0.8, 1.0]]), np.full(2, 0.1))
    assert s[0] == pytest.approx(0.2)


def _restoration(**kw: float) -> FeasibilityRestoration:
    options = RobustOptions(restore_after_s=0.05, start_transient_s=0.0, check_period_s=0.0, **kw)
    r = FeasibilityRestoration(options, control_period_s=0.01, weight=1.0, margin=0.0)
    r.reset(2)
    return r


def test_restoration_waits_for_persistence() -> None:
    r = _restoration()
    c = np.array([-0.1, 0.2])
    due = [r.observe(0.01 * k, c) for k in range(6)]
    assert due == [False, False, False, False, True, True]
    assert not r.observe(0.06, np.array([0.1, 0.2]))  # recovered: the count restarts


def test_restoration_warm_starts_when_a_routing_exists() -> None:
    x = np.array([[0.2, 0.0], [0.45, 0.0]])
    ap = np.array([[0.7, 0.0]])
    lk = links(x, ap, CHANNEL)
    r = _restoration()
    lam = r.check(0.0, lk, np.array([0.05, 0.05]))
    assert lam is not None and np.all(lam >= 0)
    assert r.counts["warm_starts"] == 1 and not r.restoring.any()


def test_restoration_relays_toward_the_ap_and_stops_without_progress() -> None:
    # Robot 0 is out of everyone's range: no routing exists, it steps toward the nearest AP.
    x = np.array([[0.0, 0.0], [1.4, 0.0]])
    ap = np.array([[1.7, 0.0]])
    lk = links(x, ap, CHANNEL)
    rates = np.array([0.05, 0.05])
    r = _restoration()
    served = r.check(0.0, lk, rates)
    assert r.restoring.tolist() == [True, False]
    # ... and the multipliers warm-start where robot 1 is served: c_1 ≥ m on primal(λ*).
    assert served is not None and r.counts["warm_starts"] == 1
    assert constraint(lk, primal(lk, served, weight=1.0), rates)[1] >= -1e-9
    step = r.steps(x, lk, ap, 0.005)
    np.testing.assert_allclose(step, [[0.005, 0.0], [0.0, 0.0]])
    # The same shortfall again: no progress, restoration stops (the termination rule) ...
    r.check(0.25, lk, rates)
    assert not r.restoring.any() and r.counts["stopped"] == 1
    # ... and stays stopped while the shortfall stays (the level is kept) ...
    r.check(0.5, lk, rates)
    assert not r.restoring.any() and r.counts["stopped"] == 2
    # ... until it falls by at least `progress` below the level: relaying resumes.
    r.check(0.75, lk, rates - 2 * r.options.progress)
    assert r.restoring.tolist() == [True, False]
    assert [e["action"] for e in r.events] == ["relay", "stopped", "stopped", "relay"]


def test_a_feasible_network_resets_the_restoration_level() -> None:
    """The termination rule counts progress within one infeasible episode: once every c_i ≥ 0
    is observed, a new shortfall — even above the last episode's level — relays again."""
    x = np.array([[0.0, 0.0], [1.4, 0.0]])
    ap = np.array([[1.7, 0.0]])
    lk = links(x, ap, CHANNEL)
    rates = np.array([0.05, 0.05])
    r = _restoration()
    r.check(0.0, lk, rates)
    assert r.restoring.tolist() == [True, False]
    r.check(0.25, lk, rates)  # no progress: stopped, the level kept
    assert not r.restoring.any()
    r.observe(0.3, np.array([-0.01, 0.02]))  # still infeasible: the level stays
    r.check(0.5, lk, rates + r.options.progress)
    assert not r.restoring.any() and r.counts["stopped"] == 2
    r.observe(0.6, np.array([0.001, 0.02]))  # feasible: the episode ends
    r.check(0.75, lk, rates + r.options.progress)
    assert r.restoring.tolist() == [True, False]
    assert [e["action"] for e in r.events] == ["relay", "stopped", "stopped", "relay"]


def test_an_infeasible_episode_warm_starts_the_multipliers_once() -> None:
    """The served routing sets the multipliers at the episode's first infeasible check only;
    later checks leave them to the dual iteration (relaying or not), until a feasible network
    ends the episode or a check finds a routing."""
    x = np.array([[0.0, 0.0], [1.4, 0.0]])
    ap = np.array([[1.7, 0.0]])
    lk = links(x, ap, CHANNEL)
    rates = np.array([0.05, 0.05])
    r = _restoration()
    got = [r.check(0.0, lk, rates)]
    got.append(r.check(0.25, lk, rates))  # stopped: no progress
    got.append(r.check(0.5, lk, rates - 2 * r.options.progress))  # relays again
    assert [g is not None for g in got] == [True, False, False]
    assert r.counts["warm_starts"] == 1
    r.observe(0.6, np.array([0.001, 0.02]))  # feasible: the episode ends
    assert r.check(0.75, lk, rates) is not None and r.counts["warm_starts"] == 2
    feasible = links(np.array([[1.2, 0.0], [1.4, 0.0]]), ap, CHANNEL)
    assert r.check(1.0, feasible, rates) is not None  # a routing: λ* (the episode ends)
    assert r.check(1.25, lk, rates) is not None and r.counts["warm_starts"] == 4


def test_routes_at_carry_each_links_time_to_the_seen_positions() -> None:
    """The links at the seen positions, T of the same (src, dst) in the planned links, 0 for
    a link only the seen positions have; a planned link out of range now is dropped."""
    rng = np.random.default_rng(5)
    seen = rng.uniform(0.0, 1.2, (9, 2))
    ap = np.array([[0.6, 0.6], [1.1, 0.1]])
    ahead = seen + rng.normal(0.0, 0.04, seen.shape)
    planned = links(ahead, ap, CHANNEL)
    T = rng.uniform(0.0, 1.0, planned.n_links)
    now, moved = routes_at(planned, T, seen, ap, CHANNEL)
    ref = links(seen, ap, CHANNEL)
    np.testing.assert_array_equal(now.src, ref.src)
    np.testing.assert_array_equal(now.reliability, ref.reliability)
    pairs = {(int(a), int(b)): t for a, b, t in zip(planned.src, planned.dst, T, strict=True)}
    keys = [(int(a), int(b)) for a, b in zip(now.src, now.dst, strict=True)]
    np.testing.assert_array_equal(moved, [pairs.get(k, 0.0) for k in keys])
    assert set(pairs) != set(keys)  # links of both kinds


def test_routes_repaired_where_the_team_is_not_where_it_is_predicted() -> None:
    """Robot 0 predicted 0.50 m from its relay (R = 0.26), seen 0.55 m from it (R = 0.07):
    its route holds c_0 = 0.059 in the prediction and −0.126 where it is. Repaired on the
    predicted links nothing moves; carried to the seen links the repair moves its time
    toward robot 2 and c_0 there rises (robot 2 kept at m)."""
    ap = np.array([[0.0, 0.0]])
    seen = np.array([[0.80, 0.0], [0.25, 0.0], [0.45, 0.35]])
    ahead = seen + np.array([[-0.05, 0.0], [0.0, 0.0], [0.0, 0.0]])
    planned = links(ahead, ap, CHANNEL)

    def at(i: int, j: int) -> int:
        return int(np.flatnonzero((planned.src == i) & (planned.dst == j))[0])

    T = np.zeros(planned.n_links)
    T[at(0, 1)], T[at(1, 3)], T[at(2, 1)] = 1.0, 1.0, 0.05
    rates, m = np.array([0.2, 0.01, 0.01]), 0.002
    truth = links(seen, ap, CHANNEL)
    assert constraint(planned, T, rates)[0] == pytest.approx(0.0593, abs=1e-4)
    assert constraint(truth, T, rates)[0] == pytest.approx(-0.1259, abs=1e-4)
    _, moved = repair_routes(planned, T, rates, margin=m, rounds=5)
    assert not moved
    now, carried = routes_at(planned, T, seen, ap, CHANNEL)
    T2, moved = repair_routes(now, carried, rates, margin=m, rounds=5)
    c = constraint(now, T2, rates)
    assert moved and c[0] > -0.11 and c[1:].min() >= m - 1e-12


def test_restoring_robot_relays_until_its_margin() -> None:
    r = FeasibilityRestoration(
        RobustOptions(restore_after_s=0.0, start_transient_s=0.0, check_period_s=0.0),
        control_period_s=0.01,
        weight=1.0,
        margin=0.002,
    )
    r.reset(2)
    r.restoring[:] = True
    r.observe(0.0, np.array([0.001, 0.003]))  # robot 0 above 0 but below m: it goes on
    assert r.restoring.tolist() == [True, False]


def test_options_reject_bad_floor() -> None:
    with pytest.raises(ValueError, match=r"reliability_floor=0\.0 must be in \(0, 1\]"):
        RobustOptions(reliability_floor=0.0)


# ------------------------------------------------------------------ closed loop


def test_kinematic_world_needs_no_speed_margin() -> None:
    sim = Simulation.from_scenario(load_scenario("robust-fast"), world="kinematic")
    assert isinstance(sim.controller, RobustController)
    assert sim.controller.governor.kappa == 0.0
    # No braking capability, so no calibrated stop either (mechanism 8).
    assert sim.controller.lead_mps2 == 0.0
    assert sim.controller.inner.margins.braking_lag_s == 0.0


def test_braking_lag_is_the_robots_own_stop_whatever_the_latency() -> None:
    """Mechanism 8 calibrates the stop without the actuation latency (the margins hold the
    latency's motion already): τ_b at 30 ms is the one at 0 (to 2 %: κ, and so the planning
    speed of the trials, is calibrated with the latency)."""
    base = load_scenario("robust-fast")
    late = apply_overrides(base, ["actuation.latency_s=0.03"])
    lags = [
        Simulation.from_scenario(s, world="mujoco").controller.inner.margins.braking_lag_s
        for s in (base, late)
    ]
    assert 0.005 < lags[0] < 0.05
    assert lags[1] == pytest.approx(lags[0], rel=0.02)


def test_calibrated_braking_keeps_2rho_where_the_straight_braking_model_broke_it() -> None:
    """Mechanism 8 on its recorded run: the ``teams`` family's draw 4 (29 robots), robots 4
    and 23 set off from the grid start towards each other at 0.4 m/s each; with the braking
    margin v²/2a of a chassis braking straight (16.5 mm at 0.4 m/s) and of the speed measured
    at t_k, their points came to 0.950·2ρ at 0.22 s (the look-ahead point of a robot moving
    across its heading stops 17.5 mm from 0.34 m/s, and the robots were still accelerating).
    With the measured stops' envelope and the speed reachable by the end of the step they
    stay ≥ 2ρ apart."""
    from covcomm.scenario.families import draw_family
    from covcomm.teams.robust import RobustOptions

    s = apply_overrides(draw_family("teams", 4), ["controller=robust", "trace.enabled=false"])
    two_rho = 2 * s.motion.safety_margin_m
    seps = {}
    for calibrated in (True, False):
        sim = Simulation.from_scenario(s, world="mujoco")
        options = RobustOptions(calibrated_braking=calibrated)
        controller = RobustController.from_scenario(s, sim.world, options=options)
        if calibrated:
            assert 0.005 < controller.inner.margins.braking_lag_s < 0.05
            assert 1.0 < controller.lead_mps2 < 20.0
        else:
            assert controller.lead_mps2 == 0.0
        sim = Simulation(s, sim.world, controller, world_name="mujoco")
        sim.reset()
        sim.run(sim.steps_for(0.3))
        seps[calibrated] = sim.world.monitors.min_point_separation_m / two_rho
    assert seps[False] < 0.97  # the recorded breach
    assert seps[True] >= 1.0 + 0.02


def test_short_mujoco_run_keeps_the_point_speed_within_alpha() -> None:
    scenario = apply_overrides(load_scenario("robust-fast"), ["robots.start_jitter_m=0.001"])
    sim = Simulation.from_scenario(scenario, world="mujoco")
    kappa = sim.controller.governor.kappa
    assert 0.05 < kappa < 0.5  # the MuJoCo robot overshoots a turning command
    sim.reset()
    sim.run(sim.steps_for(1.5))
    m = sim.world.monitors
    assert m.max_point_speed.max() <= 0.5 * (1 + 1e-3)
    assert sum(m.contact_events.values()) == 0
    assert m.min_point_separation_m >= 2 * scenario.motion.safety_margin_m


def test_margin_policy_amend_replaces_the_last_command() -> None:
    from covcomm.loop.margins import MarginPolicy

    policy = MarginPolicy(latency_s=0.02, control_period_s=0.01, prediction_latency_s=0.02)
    planned, sent = np.array([[0.004, 0.0]]), np.array([[0.002, 0.0]])
    policy.record(planned)
    policy.amend(sent)
    np.testing.assert_allclose(policy.predict(np.zeros((1, 2))), sent)
    assert policy.commands_in_flight == 1
    idle = MarginPolicy()  # no prediction, no latency: nothing is kept, amend does nothing
    idle.record(planned)
    idle.amend(sent)
    assert idle.commands_in_flight == 0


# ------------------------------------------------------------------ braking reserve


def _spread_team(seed: int) -> tuple[np.ndarray, np.ndarray, object, np.ndarray]:
    """Robots 0.3–0.6 m apart (every link on the slope of R), routes with Σ_j T_ij ≤ 1."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.0, 1.6, (9, 2))
    ap = rng.uniform(0.0, 1.6, (2, 2))
    lk = links(x, ap, CHANNEL)
    T = rng.uniform(0.0, 1.0, lk.src.size)
    T /= np.maximum(1.0, np.bincount(lk.src, T, x.shape[0]))[lk.src]
    return x, ap, lk, T


@pytest.mark.parametrize(("seed", "rounds"), [(1, 1), (2, 5), (3, 5), (4, 2)])
def test_capacity_rows_are_the_gradients_of_the_capacity_slack(seed: int, rounds: int) -> None:
    x, ap, lk, T = _spread_team(seed)
    n = x.shape[0]
    rates, grad_rates = np.full(n, 0.03), np.zeros((n, 2))
    m = 0.002

    def rows(lk_):
        return capacity_rows(lk_, T, rates, grad_rates, margin=m, rounds=rounds)

    value, grad, robot, which = rows(lk)
    assert (robot[:n] == np.arange(n)).all() and (which[:n] == np.arange(n)).all()
    assert (value[n:] == value[which[n:]]).all()  # every row carries its κ_i
    h = 1e-7
    checked = 0
    for p in range(value.size):
        fd = np.zeros(2)
        for axis in range(2):
            hi, lo = x.copy(), x.copy()
            hi[robot[p], axis] += h
            lo[robot[p], axis] -= h
            lk_hi, lk_lo = links(hi, ap, CHANNEL), links(lo, ap, CHANNEL)
            assert lk_hi.src.size == lk.src.size == lk_lo.src.size  # the same links
            fd[axis] = (rows(lk_hi)[0][which[p]] - rows(lk_lo)[0][which[p]]) / (2 * h)
        np.testing.assert_allclose(grad[p], fd, atol=1e-6)
        checked += np.abs(fd).max() > 1e-3
    assert checked >= 5  # rows on the slope of R, not only flat ones


def test_a_robot_two_hops_down_the_path_moves_the_capacity_through_the_cap() -> None:
    """Chain 0 → 1 → 2 → AP, 0.45 m hops: robot 2's position sets what robot 1 can pass on,
    hence κ_0 — a row of robot 2 for κ_0 once the capacity looks beyond robot 0's own links
    (none at 0 rounds, where κ_0 = c_0), and its gradient that of κ_0 (finite differences)."""
    x = np.array([[0.0, 0.0], [0.45, 0.0], [0.9, 0.0]])
    ap = np.array([[1.35, 0.0]])
    lk = links(x, ap, CHANNEL)
    assert not ((lk.src == 0) & (lk.dst == 2)).any()  # robot 2 is no neighbour of robot 0
    edge = {(int(a), int(b)): e for e, (a, b) in enumerate(zip(lk.src, lk.dst, strict=True))}
    T = np.zeros(lk.n_links)
    T[edge[0, 1]], T[edge[1, 2]], T[edge[2, 3]] = 0.2, 0.5, 0.5
    rates = np.array([0.01, 0.01, 0.01])
    m, zero = 0.002, np.zeros((3, 2))

    def row(lk_, rounds):
        v, g, robot, which = capacity_rows(lk_, T, rates, zero, margin=m, rounds=rounds)
        hit = np.flatnonzero((robot == 2) & (which == 0))
        return v[0], (g[hit[0]] if hit.size else None)

    assert row(lk, 0)[1] is None
    assert row(lk, 1)[1] is not None
    _, grad = row(lk, 2)
    assert grad is not None and np.abs(grad).max() > 1e-3
    fd = np.zeros(2)
    for axis in range(2):
        hi, lo = x.copy(), x.copy()
        hi[2, axis] += 1e-7
        lo[2, axis] -= 1e-7
        fd[axis] = (row(links(hi, ap, CHANNEL), 2)[0] - row(links(lo, ap, CHANNEL), 2)[0]) / 2e-7
    np.testing.assert_allclose(grad, fd, atol=1e-6)


def test_capacity_slack_is_c_with_all_time_on_the_best_link_into_an_ap() -> None:
    """Where every link ends at an AP (no caps), κ_i is c_i with all of robot i's time on its
    most reliable link, and no routing of its own time does better."""
    rng = np.random.default_rng(5)
    # Robots out of each other's range, each with three APs of its own around it.
    xs = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    aps = np.concatenate([xs + [0.35, 0.0], xs + [0.0, -0.45], xs + [-0.5, 0.1]])
    lk = links(xs, aps, CHANNEL)
    assert (lk.dst >= xs.shape[0]).all()
    n = xs.shape[0]
    rates = np.full(n, 0.03)
    T = rng.uniform(0.0, 0.3, lk.n_links)
    value = capacity_rows(lk, T, rates, np.zeros((n, 2)), margin=0.002, rounds=5)[0][:n]
    for i in range(n):
        out = np.flatnonzero(lk.src == i)
        best = out[np.argmax(lk.reliability[out])]
        saturated = T.copy()
        saturated[out] = 0.0
        saturated[best] = 1.0
        assert value[i] == pytest.approx(constraint(lk, saturated, rates)[i], abs=1e-15)
        for e in out:
            other = T.copy()
            other[out] = 0.0
            other[e] = 1.0
            assert constraint(lk, other, rates)[i] <= value[i] + 1e-15


def test_path_capacity_counts_what_a_relay_can_pass_on_in_closed_form() -> None:
    """Chain 0 → 1 → AP (robot 0 out of the AP's range). Robot 1 spends τ of its time on the
    AP at c_1 = m + s: robot 0's link into it carries T R + s (its surplus) at 0 rounds of look
    ahead, and T R + s + (1 − τ) R_1A with one — robot 1's spare time passed on."""
    lk, _ = _chain()
    e01 = int(np.flatnonzero((lk.src == 0) & (lk.dst == 1))[0])
    e1a = int(np.flatnonzero((lk.src == 1) & (lk.dst == 2))[0])
    r01, r1a = lk.reliability[e01], lk.reliability[e1a]
    m, s, tau, t01 = 0.002, 0.001, 0.4, 0.1
    T = np.zeros(lk.n_links)
    T[e01], T[e1a] = t01, tau
    # r_1 so that c_1 = τ R_1A − T_01 R_01 − r_1 = m + s
    rates = np.array([0.01, tau * r1a - t01 * r01 - m - s])
    zero = np.zeros((2, 2))
    k0, _ = path_capacity(lk, T, rates, zero, margin=m, rounds=0)
    np.testing.assert_allclose(k0, constraint(lk, T, rates), atol=1e-15)  # no look ahead: c
    k1, _ = path_capacity(lk, T, rates, zero, margin=m, rounds=1)
    cap = min(t01 * r01 + s, r01)  # robot 1's surplus only (its outflow as it is)
    assert k1[0] == pytest.approx(cap - rates[0], abs=1e-15)
    assert k1[1] == pytest.approx(r1a - t01 * r01 - rates[1], abs=1e-15)  # into an AP: all
    k2, _ = path_capacity(lk, T, rates, zero, margin=m, rounds=2)
    cap = min(t01 * r01 + s + (1.0 - tau) * r1a, r01)
    assert k2[0] == pytest.approx(cap - rates[0], abs=1e-15)
    # Robot 1 out of time and at the margin: robot 0 can send only what it sends now.
    T[e1a] = 1.0
    rates[1] = r1a - t01 * r01 - m
    k5, _ = path_capacity(lk, T, rates, zero, margin=m, rounds=5)
    assert k5[0] == pytest.approx(constraint(lk, T, rates)[0], abs=1e-15)


@pytest.mark.parametrize("seed", range(6))
def test_path_capacity_bounds_c_and_grows_with_the_look_ahead(seed: int) -> None:
    """c_i ≤ κ_i (a link never carries less than it does now), κ never falls with more rounds
    (each looks one hop further), and the knapsack spends at most all of a robot's time."""
    x, ap, lk, T = _spread_team(seed)
    n = x.shape[0]
    rates = np.random.default_rng(seed).uniform(0.0, 0.2, n)
    zero = np.zeros((n, 2))
    c = constraint(lk, T, rates)
    previous = None
    for rounds in range(6):
        kappa, _ = path_capacity(lk, T, rates, zero, margin=0.002, rounds=rounds)
        assert (kappa >= c - 1e-12).all()
        if previous is not None:
            assert (kappa >= previous - 1e-12).all()
        previous = kappa
    best = np.full(n, -np.inf)
    np.maximum.at(best, lk.src, lk.reliability)
    inflow = np.bincount(lk.dst, T * lk.reliability, n + lk.n_aps)[:n]
    assert (previous <= np.maximum(best, 0.0) - inflow - rates + 1e-12).all()


def _reserve(tau: float = 0.0) -> BrakingReserve:
    return BrakingReserve(deceleration_mps2=2.5, latency_s=tau, control_period_s=0.01)


@pytest.mark.parametrize("tau", [0.0, 0.03])
def test_reserve_leaves_exactly_the_slack_stopping_uses(tau: float) -> None:
    steps = np.array([[0.004, 0.003]])  # 0.5 m/s
    g = np.array([[-0.8, -0.1]])
    c = 0.01
    s = _reserve(tau).fractions(
        steps=steps, value=np.array([c]), gradient=g, robot=np.array([0]), constraint=np.array([0])
    )[0]
    assert 0 < s < 1
    v = s * 0.5
    rate = float(g[0] @ steps[0]) / 0.005  # gᵀδ̂ per metre, < 0
    left = c + s * float(g[0] @ steps[0]) + rate * (v**2 / 5.0 + tau * v)
    assert left == pytest.approx(0.0, abs=1e-15)  # the whole reserve, and no more


def test_reserve_keeps_steps_that_do_not_lower_and_far_from_the_bound() -> None:
    r = _reserve()
    steps = np.array([[0.004, 0.0], [0.004, 0.0], [0.0, 0.0]])
    g = np.array([[1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    s = r.fractions(
        steps=steps,
        value=np.array([0.0, 10.0, 0.0]),  # raising at c = 0; lowering far from it; still
        gradient=g,
        robot=np.arange(3),
        constraint=np.arange(3),
    )
    assert s.tolist() == [1.0, 1.0, 1.0]


def test_reserve_splits_a_slack_among_the_steps_that_lower_it() -> None:
    r = _reserve()
    steps = np.array([[0.004, 0.0], [-0.004, 0.0]])
    g = np.array([[-1.0, 0.0], [1.0, 0.0]])  # both steps lower c_0
    both = r.fractions(
        steps=steps,
        value=np.array([0.01, 0.01]),
        gradient=g,
        robot=np.arange(2),
        constraint=np.array([0, 0]),
    )
    alone = r.fractions(
        steps=steps[:1],
        value=np.array([0.005]),
        gradient=g[:1],
        robot=np.array([0]),
        constraint=np.array([0]),
    )
    assert both[0] == both[1] == pytest.approx(alone[0], rel=1e-15)


def test_reserve_stops_only_lowering_steps_at_or_below_zero_slack() -> None:
    r = _reserve()
    steps = np.array([[0.004, 0.0], [0.004, 0.0]])
    s = r.fractions(
        steps=steps,
        value=np.array([-0.01, 0.0]),
        gradient=np.array([[-1.0, 0.0], [-1.0, 0.0]]),
        robot=np.arange(2),
        constraint=np.arange(2),
    )
    assert s.tolist() == [0.0, 0.0]
    # a row kept at gᵀδ ≥ 0 up to rounding (a recovering robot's own row) is not a lowering one
    tiny = r.fractions(
        steps=np.array([[0.004, 0.0]]),
        value=np.array([0.0]),
        gradient=np.array([[-1e-14, 1.0]]),
        robot=np.array([0]),
        constraint=np.array([0]),
    )
    assert tiny.tolist() == [1.0]


def test_reserve_rejects_bad_parameters() -> None:
    with pytest.raises(ValueError, match="deceleration_mps2=0.0 must be finite and > 0"):
        BrakingReserve(deceleration_mps2=0.0, latency_s=0.0, control_period_s=0.01)
    with pytest.raises(ValueError, match="reserve_deceleration=1.5 must be in"):
        RobustOptions(reserve_deceleration=1.5)


def test_reserve_stops_a_robot_already_too_fast_for_its_slack() -> None:
    """Stopping from the speed reached: its step leaves what braking from 0.5 m/s uses, or 0."""
    r = _reserve()
    steps = np.array([[0.001, 0.0]])  # planned 0.1 m/s, reached 0.5 m/s
    g = np.array([[-1.0, 0.0]])
    kw = dict(steps=steps, gradient=g, robot=np.array([0]), constraint=np.array([0]))
    plan_only = r.fractions(value=np.array([0.02]), **kw)
    assert plan_only[0] == 1.0  # from 0.1 m/s: 2 mm of braking
    coast = 0.5**2 / 5.0  # 50 mm from 0.5 m/s at a′ = 2.5 m/s²
    s = r.fractions(value=np.array([0.0505]), speed_mps=np.array([0.5]), **kw)
    assert s[0] == pytest.approx((0.0505 - coast) / 0.001, rel=1e-12)  # what is left, 0.5 mm
    assert r.fractions(value=np.array([0.04]), speed_mps=np.array([0.5]), **kw)[0] == 0.0


def test_reserve_stops_a_robot_whose_velocity_lowers_the_row_its_step_does_not() -> None:
    """A step along the constraint (gᵀδ = 0) of a point still moving down its gradient at
    0.3 m/s: braking from 0.3 m/s along −g uses 18 mm, more than the 10 mm of slack, so the
    step is cut to a stop; with 30 mm of slack, or a step that climbs the row faster than the
    velocity descends it, the step is kept; without the velocity nothing is cut."""
    r = _reserve()
    steps = np.array([[0.0, 0.004]])
    g = np.array([[-1.0, 0.0]])
    kw = dict(steps=steps, gradient=g, robot=np.array([0]), constraint=np.array([0]))
    moving = dict(speed_mps=np.array([0.3]), velocity_mps=np.array([[0.3, 0.0]]))
    assert r.fractions(value=np.array([0.01]), speed_mps=np.array([0.3]), **kw)[0] == 1.0
    assert r.fractions(value=np.array([0.01]), **kw, **moving)[0] == 0.0
    assert r.fractions(value=np.array([0.03]), **kw, **moving)[0] == 1.0
    # a step lowering the row is cut to what the velocity's stop leaves: 18 mm of 20 mm
    down = dict(kw, steps=np.array([[0.004, 0.0]]))
    s = r.fractions(value=np.array([0.02]), **down, **moving)[0]
    assert s == pytest.approx((0.02 - 0.3**2 / 5.0) / 0.004, rel=1e-12)
    # a step back up at least as steep as the velocity's descent is the way back: kept
    back = dict(kw, steps=np.array([[-0.003, 0.003]]))
    oblique = np.array([[0.3, 0.3]]) / np.sqrt(2.0)  # gᵀv̂ = −0.707 per metre, the step +0.707
    assert (
        r.fractions(value=np.array([0.0]), **back, speed_mps=np.array([0.3]), velocity_mps=oblique)[
            0
        ]
        == 1.0
    )
    steeper = np.array([[0.3, 0.0]])  # gᵀv̂ = −1: steeper than the step climbs
    assert (
        r.fractions(value=np.array([0.0]), **back, speed_mps=np.array([0.3]), velocity_mps=steeper)[
            0
        ]
        == 0.0
    )


# ------------------------------------------------------------------ route repair


def _chain() -> tuple:
    """Robots 0 → 1 → AP along a line, 0.5 m hops (R < 1 on both)."""
    x = np.array([[0.0, 0.0], [0.5, 0.0]])
    ap = np.array([[1.0, 0.0]])
    return links(x, ap, CHANNEL), x


def test_repair_carries_deficits_down_the_first_hops_in_closed_form() -> None:
    lk, _ = _chain()
    rates = np.array([0.05, 0.02])
    e01 = int(np.flatnonzero((lk.src == 0) & (lk.dst == 1))[0])
    e1a = int(np.flatnonzero((lk.src == 1) & (lk.dst == 2))[0])
    assert first_hops(lk).tolist() == [1, 2]
    r01, r1a = lk.reliability[e01], lk.reliability[e1a]
    T = np.zeros(lk.n_links)
    m = 0.002
    out, moved = repair_routes(lk, T, rates, margin=m, rounds=5)
    assert moved == 2
    np.testing.assert_allclose(constraint(lk, out, rates), m, rtol=0, atol=1e-15)
    assert out[e01] == pytest.approx((m + 0.05) / r01, rel=1e-12)
    assert out[e1a] == pytest.approx((2 * m + 0.07) / r1a, rel=1e-12)  # its own and 0's
    assert np.count_nonzero(out) == 2
    # One link per deficit: robot 1 reaches the AP, robot 0's deficit would need two.
    one, moved = repair_routes(lk, T, rates, margin=m, rounds=1)
    assert moved == 1 and one[e01] == 0.0
    assert one[e1a] == pytest.approx((m + 0.02) / r1a, rel=1e-12)


def test_repair_takes_no_robot_below_the_margin_on_the_way() -> None:
    """Robot 1 spends all its time already and has 0.01 to spare: it absorbs 0.01 of robot 0's
    0.05 and no more (it could forward nothing)."""
    lk, _ = _chain()
    e1a = int(np.flatnonzero((lk.src == 1) & (lk.dst == 2))[0])
    T = np.zeros(lk.n_links)
    T[e1a] = 1.0
    rates = np.array([0.05, lk.reliability[e1a] - 0.01])
    out, moved = repair_routes(lk, T, rates, margin=0.0, rounds=5)
    c = constraint(lk, out, rates)
    assert moved == 1 and out[e1a] == 1.0
    assert c[0] == pytest.approx(-0.04, abs=1e-15)
    assert c[1] == pytest.approx(0.0, abs=1e-15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_repair_lowers_no_robot_below_the_margin_and_fixes_the_ap_neighbours(seed: int) -> None:
    """Random teams of 4–12 robots, 2 APs, routes of a random λ: T falls only on links out of
    robots that were short (time moved to a better link, none dropped), no robot spends more
    than all its time, every c_i ends ≥ min(c_i before, m), and a short robot whose first hop
    is an AP ends at m or out of time."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 13))
    x = rng.uniform(0.0, 2.0, (n, 2))
    ap = np.array([[0.2, 0.2], [1.8, 1.8]])
    lk = links(x, ap, CHANNEL)
    T0 = primal(lk, rng.uniform(0.0, 3.0, n))
    rates = rng.uniform(0.0, 0.1, n)
    m = 0.002
    T, _ = repair_routes(lk, T0, rates, margin=m, rounds=n)
    before, after = constraint(lk, T0, rates), constraint(lk, T, rates)
    fell = T < T0
    assert (before[lk.src[fell]] < m).all()
    spent = np.bincount(lk.src, weights=T, minlength=n)
    assert (spent <= 1.0 + 1e-12).all()
    assert (spent >= np.bincount(lk.src, weights=T0, minlength=n) - 1e-12).all()
    assert (after >= np.minimum(before, m) - 1e-12).all()
    at_ap = first_hops(lk) >= n
    assert ((after >= m - 1e-12) | (spent >= 1.0 - 1e-12) | ~at_ap).all()


def _fork() -> tuple:
    """Robot 0 next to relay 1 (R_01 = 1), both reaching the AP at (0, 0) weakly."""
    lk = links(np.array([[0.45, 0.25], [0.5, 0.0]]), np.array([[0.0, 0.0]]), CHANNEL)
    assert lk.src.tolist() == [0, 0, 1, 1] and lk.dst.tolist() == [1, 2, 0, 2]
    return lk, lk.reliability


@pytest.mark.parametrize(
    ("rate_0", "t_0a", "ends"),
    [(0.05, 0.6, "relay at m"), (0.35, 0.6, "equal"), (0.2, 0.0, "equal, time unused")],
)
def test_admission_cuts_a_relays_inflow_in_closed_form(rate_0: float, t_0a: float, ends: str):
    """Relay 1 spends all its time on its AP link and receives 0.4 from robot 0: c_1 < 0. The
    cut a moves c_1 by +a and c_0 by −a (1 − R_0a/R_01) (robot 0's freed time on its other used
    link) or −a (none used): a = m − c_1 where robot 0 stays above, else where they meet."""
    lk, R = _fork()
    m = 0.002
    T = np.array([0.4, t_0a, 0.0, 1.0])
    rates = np.array([rate_0, 0.1])
    c = constraint(lk, T, rates)
    assert c[1] < 0 < c[0]
    slope_0 = -1.0 + (R[1] / R[0] if t_0a > 0 else 0.0)
    meet = (c[0] - c[1]) / (1.0 - slope_0)
    a = m - c[1] if ends == "relay at m" else meet
    assert a < 0.4 * R[0] and (a < meet if ends == "relay at m" else a < m - c[1])
    out, cuts = admit_inflow(lk, T, rates, margin=m)
    after = constraint(lk, out, rates)
    assert cuts == 1
    assert after[1] == pytest.approx(c[1] + a, abs=1e-15)
    assert after[0] == pytest.approx(c[0] + slope_0 * a, abs=1e-15)
    if ends != "relay at m":
        assert after[0] == pytest.approx(after[1], abs=1e-15)
    assert out[0] == pytest.approx(0.4 - a / R[0], abs=1e-15)
    assert out[1] == pytest.approx(t_0a + (a / R[0] if t_0a > 0 else 0.0), abs=1e-15)
    assert out[3] == 1.0 and out[2] == 0.0


def test_admission_leaves_a_relay_with_time_and_a_poorer_sender_alone() -> None:
    """A short relay with unused time is the repair's (it can still send more); a sender with
    less slack than the relay is not asked to take its flow back."""
    lk, _ = _fork()
    T = np.array([0.4, 0.6, 0.0, 0.9])
    rates = np.array([0.05, 0.1])
    assert constraint(lk, T, rates)[1] < 0
    out, cuts = admit_inflow(lk, T, rates, margin=0.002)
    assert cuts == 0 and np.array_equal(out, T)
    T[3] = 1.0
    rates[0] = 0.8  # c_0 < c_1 < 0
    c = constraint(lk, T, rates)
    assert c[0] < c[1] < 0
    out, cuts = admit_inflow(lk, T, rates, margin=0.002)
    assert cuts == 0 and np.array_equal(out, T)


def test_admission_asks_the_sender_with_most_slack_first() -> None:
    """Robots 0 and 2 both send 0.1 into relay 1 (R = 1), whose time is spent on its AP link.
    Robot 0 has slack enough to relieve it alone, so robot 2, nearer its own margin, keeps its
    routes: the relay at m, robot 0 at c_0 − a (1 − R_0a), a = m − c_1."""
    x = np.array([[0.45, 0.25], [0.5, 0.0], [0.45, -0.25]])
    lk = links(x, np.array([[0.0, 0.0]]), CHANNEL)
    R = lk.reliability
    e = {(int(a), int(b)): k for k, (a, b) in enumerate(zip(lk.src, lk.dst, strict=True))}
    T = np.zeros(lk.n_links)
    T[e[0, 1]], T[e[0, 3]] = 0.1, 0.9
    T[e[2, 1]], T[e[2, 3]] = 0.1, 0.9
    T[e[1, 3]] = 1.0
    rates = np.array([0.01, 0.1, 0.2])
    m = 0.002
    c = constraint(lk, T, rates)
    assert c[1] < 0 < c[2] < c[0]
    a = m - c[1]
    assert a < 0.1 and c[0] - a * (1 - R[e[0, 3]]) > m
    out, cuts = admit_inflow(lk, T, rates, margin=m)
    after = constraint(lk, out, rates)
    assert cuts == 1
    assert after[1] == pytest.approx(m, abs=1e-15)
    assert after[0] == pytest.approx(c[0] - a * (1 - R[e[0, 3]]), abs=1e-15)
    assert out[e[2, 1]] == 0.1 and out[e[2, 3]] == 0.9 and after[2] == c[2]


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.5, 50.0))
def test_admission_never_deepens_the_worst_violation(seed: int, scale: float) -> None:
    """Random teams of 4–20 robots, 2 APs, routes of a random λ: no robot spends more than all
    its time (or than it did, if that was more), only links into short relays out of time
    lose flow, and every robot whose c fell ends at or above the lowest c of those
    relays before — so the lowest c of the team never falls."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 21))
    x = rng.uniform(0.0, 2.0, (n, 2))
    lk = links(x, np.array([[0.2, 0.2], [1.8, 1.8]]), CHANNEL)
    T0 = primal(lk, rng.uniform(0.0, scale, n))
    rates = rng.uniform(0.0, 0.1, n)
    m = 0.002
    before = constraint(lk, T0, rates)
    T, _ = admit_inflow(lk, T0, rates, margin=m)
    after = constraint(lk, T, rates)
    spent0 = np.bincount(lk.src, weights=T0, minlength=n)
    spent = np.bincount(lk.src, weights=T, minlength=n)
    assert (T >= 0.0).all() and (spent <= np.maximum(spent0, 1.0) + 1e-12).all()
    fell = T < T0 - 1e-15
    relays = (before < m) & (spent0 >= 1.0 - 1e-9)
    assert (lk.dst[fell] < n).all() and relays[lk.dst[fell]].all()
    if fell.any():
        lowest = before[relays].min()
        assert (after[after < before - 1e-15] >= lowest - 1e-12).all()
        assert after[relays].min() >= lowest - 1e-12
    assert after.min() >= before.min() - 1e-12


def test_repair_router_keeps_the_dual_iteration_and_returns_repaired_routes() -> None:
    lk, _ = _chain()
    rates = np.array([0.05, 0.02])
    lam = np.array([0.1, 0.05])
    dual = DualRouter(iterations=5, margin=0.002)
    rep = RepairRouter(iterations=5, margin=0.002, rounds=5)
    a, b = dual.step(lk, rates, lam), rep.step(lk, rates, lam)
    np.testing.assert_array_equal(a.lam, b.lam)  # the multipliers are the dual's, bit for bit
    assert (b.T >= a.T).all() and (a.c < 0).any()
    np.testing.assert_allclose(b.c, constraint(lk, b.T, rates), rtol=0, atol=0)
    assert (b.c >= 0.002 - 1e-15).all() and b.status.value == "feasible"


def test_repair_router_admits_before_it_repairs() -> None:
    """With λ_0 far above λ_1, robot 0's routes (eq. 17) put time on the link into relay 1,
    which spends all its time on its AP link and cannot pass the flow on: the router returns
    admission's routes, then the repair's; without ``admit``, the repair's alone (relay 1
    relieved by a cycle); the multipliers are the dual's either way."""
    lk, _ = _fork()
    rates = np.array([0.05, 0.05])
    lam = np.array([9.5, 8.0])
    T0 = primal(lk, lam)
    assert T0[0] > 0 and T0[3] == 1.0 and constraint(lk, T0, rates)[1] < 0
    on = RepairRouter(margin=0.002, rounds=5).step(lk, rates, lam)
    off = RepairRouter(margin=0.002, rounds=5, admit=False).step(lk, rates, lam)
    admitted, cuts = admit_inflow(lk, T0, rates, margin=0.002)
    expected, _ = repair_routes(lk, admitted, rates, margin=0.002, rounds=5)
    assert cuts == 1
    np.testing.assert_array_equal(on.T, expected)
    np.testing.assert_array_equal(off.T, repair_routes(lk, T0, rates, margin=0.002, rounds=5)[0])
    np.testing.assert_array_equal(on.lam, off.lam)
    # Both end at m; the repair alone gets there by the relay sending data back to its sender
    # (a cycle 0 → 1 → 0 on robot 0's surplus), admission by robot 0 sending less.
    assert on.c.min() == pytest.approx(0.002, abs=1e-15) and off.c.min() == pytest.approx(
        0.002, abs=1e-15
    )
    assert off.T[0] > 0 and off.T[2] > 0 and on.T[2] == 0.0


def test_move_tolerance_lets_a_robot_at_the_dual_residual_move_only_along_or_up() -> None:
    """Algorithm 1's test at c_i ≥ −tolerance: a robot at c_i = −1e-7 moves, and its own row
    (max(c_i, 0) + ∇c_iᵀδ ≥ 0) lets it only keep or raise c_i; below the tolerance it stays."""
    import dataclasses

    from covcomm.loop.controller import build_network

    s = apply_overrides(load_scenario("robust-fast"), ["robots.count=3", "motion.recovery=false"])
    net = build_network(robust_scenario(s))
    assert net.move_tolerance == 1e-6
    x = np.array([[0.5, 0.5], [1.0, 1.0], [1.5, 0.5]])
    state = net.initial_state(3)
    seen = net.perceive(x, state)
    grad_c = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    grad_h = np.array([[-1.0, 0.3], [0.2, -1.0], [-1.0, -0.5]])  # pulls every robot down c
    for c, moves in ((-1e-7, True), (-2e-6, False), (0.0, True)):
        constraint = np.full(3, c)
        plan, _ = net.act(
            x,
            state,
            grad_coverage=grad_h,
            constraint=constraint,
            multipliers=np.zeros(3),
            grad_constraint=grad_c,
            safe=seen.safe,
            neighbours=None,
        )
        assert (plan.status == 1).all() == moves, (c, plan.status)
        rate = np.einsum("ij,ij->i", grad_c, plan.steps)
        assert (rate >= -1e-12).all()  # never down the constraint
        if moves:
            assert (np.linalg.norm(plan.steps, axis=1) > 1e-4).all()  # it slides along
    paper = dataclasses.replace(net, move_tolerance=0.0)
    plan, _ = paper.act(
        x,
        state,
        grad_coverage=grad_h,
        constraint=np.full(3, -1e-7),
        multipliers=np.zeros(3),
        grad_constraint=grad_c,
        safe=seen.safe,
        neighbours=None,
    )
    assert (plan.status == 0).all()  # the paper's test freezes it


# ------------------------------------------------------------------ latency and noise


@pytest.mark.parametrize("d", [1, 3, 5, 10])
def test_delay_gain_keeps_a_delayed_loop_stable_where_gain_one_oscillates(d: int) -> None:
    """x ← x + g (x* − x(t − d)) from 1 cm: g = 1/(1 + 2d) converges below 1e-6 m in 40(1 + 2d)
    steps; the deadbeat gain 1 grows. The gain is below the stability bound for every d."""
    g = 1.0 / (1.0 + 2.0 * d)
    assert g < 2.0 * np.sin(np.pi / (2.0 * (2 * d + 1)))

    def tail(gain: float, steps: int) -> float:
        x = [0.01] * (d + 1)
        for _ in range(steps):
            x.append(x[-1] - gain * x[-1 - d])
        return max(abs(v) for v in x[-4 * d - 4 :])

    assert tail(g, 40 * (1 + 2 * d)) < 1e-6
    assert tail(1.0, 40 * (1 + 2 * d)) >= 0.01  # never below its start: no convergence


def test_delay_gain_cuts_coverage_steps_to_the_gain_of_their_newton_step() -> None:
    m = np.repeat(np.diag([2.0, 4.0])[None], 3, axis=0)
    grad = np.array([[0.004, 0.0], [0.0, 0.004], [0.004, 0.0]])  # Newton: 2 mm, 1 mm, 2 mm
    np.testing.assert_allclose(newton_lengths(grad, m), [0.002, 0.001, 0.002], rtol=1e-15)
    steps = np.array([[0.002, 0.0], [0.0, 0.0001], [0.002, 0.0]])
    status = np.array([1, 1, 4])  # moved, moved, recovering
    out = delay_gain(steps, status, grad, m, gain=0.25)
    np.testing.assert_allclose(out[0], [0.0005, 0.0], rtol=1e-15)  # 0.25 × 2 mm
    np.testing.assert_array_equal(out[1], steps[1])  # already below 0.25 × 1 mm
    np.testing.assert_array_equal(out[2], steps[2])  # a recovery step is not a coverage step


def test_deadband_settles_below_d_and_restarts_above_2d() -> None:
    """D = 6 mm: 5 mm settles (step 0), 7 and 11 mm keep it settled, 13 mm restarts it; a
    recovering robot is never held."""
    from types import SimpleNamespace

    fake = SimpleNamespace(deadband_m=0.006, _settled=np.zeros(2, dtype=bool))
    steps = np.full((2, 2), 0.001)
    status = np.array([1, 4])
    sent = []
    for newton in (0.005, 0.007, 0.011, 0.013, 0.005):
        out = RobustController._deadband(fake, np.array([newton, 0.001]), steps, status)
        sent.append(bool(out[0].any()))
        np.testing.assert_array_equal(out[1], steps[1])
    assert sent == [False, False, False, True, False]
