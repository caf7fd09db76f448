"""Tests for covcomm.sim.monitors: the contact pre-check against the full selection; the
interval minima of large teams (k-d tree candidates) against every pair, bit for bit; the
extrema and the Verlet lists' reach on cases worked by hand; contact attribution."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import covcomm.sim.monitors as monitors
from covcomm.sim.monitors import ContactClassifier, GeomRole, IntervalMonitor, min_pair_distance


@given(st.integers(0, 40), st.integers(0, 2**32 - 1))
def test_any_candidate_is_true_whenever_a_contact_is_selected(n_contacts: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    role = rng.choice(list(GeomRole), size=12, p=[0.7, 0.1, 0.1, 0.1])
    clf = ContactClassifier(geom_role=role, geom_owner=np.arange(12))
    pairs = rng.integers(0, 12, (n_contacts, 2))
    candidate = clf.any_candidate(pairs)
    assert type(candidate) is bool
    assert candidate == bool((role[pairs] == GeomRole.CHASSIS).any())
    if clf.select(pairs).size:
        assert candidate


def _minima(points, centres, aps, *, all_pairs, dense_ap):
    n = points.shape[1]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(monitors, "_ALL_PAIRS_MAX", all_pairs)
        mp.setattr(monitors, "_MATMUL_MAX_ROBOTS", min(all_pairs, 48))
        mp.setattr(monitors, "_DENSE_AP_MAX", dense_ap)
        mon = IntervalMonitor(
            n,
            body_radius_m=0.035,
            wall_normals=np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]),
            wall_offsets=np.array([0.0, 4.0, 4.0, 0.0]),
            access_points=aps,
            access_point_radius_m=0.03,
        )
        speed = np.zeros(points.shape[:2])
        out = []
        for k in range(0, points.shape[0], 3):  # intervals of 3 states, extrema carried on
            mon.observe_many(points[k : k + 3], centres[k : k + 3], speed[k : k + 3], speed)
            out.append(
                (
                    mon.min_point_separation_m,
                    mon.min_robot_gap_m,
                    mon.min_wall_gap_m,
                    mon.min_ap_gap_m,
                )
            )
        return out, min_pair_distance(points[-1])


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 140),
    k=st.integers(0, 40),
    move=st.floats(1e-6, 0.5),
)
def test_tree_minima_equal_every_pair_bit_for_bit(seed, n, k, move):
    rng = np.random.default_rng(seed)
    start = rng.uniform(0.5, 3.5, (n, 2))
    walk = np.cumsum(rng.normal(0, move, (9, n, 2)), axis=0)
    points = start + walk
    heading = rng.uniform(0, 2 * np.pi, (9, n))
    centres = points - 0.03 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    aps = rng.uniform(0.5, 3.5, (k, 2))
    full = _minima(points, centres, aps, all_pairs=10**9, dense_ap=10**9)
    tree = _minima(points, centres, aps, all_pairs=1, dense_ap=0)
    assert full == tree


def test_neighbour_lists_are_reused_and_give_every_pair_minima() -> None:
    """Robots drifting up to 2 mm per state (0.36 m over 60 intervals, beyond the lists' skin):
    the lists are remade now and then and reused in between, and every interval's minima equal
    those over every pair, bit for bit."""
    rng = np.random.default_rng(7)
    n = 120
    start = rng.uniform(0.5, 3.5, (n, 2))
    drift = rng.uniform(-1.4e-3, 1.4e-3, (n, 2))
    steps = np.arange(1, 181)[:, None, None]
    jitter = np.cumsum(rng.uniform(-3e-4, 3e-4, (180, n, 2)), axis=0)
    points = start + steps * drift + jitter
    heading = rng.uniform(0, 2 * np.pi, n) + np.cumsum(rng.normal(0, 0.01, (180, n)), axis=0)
    centres = points - 0.03 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    aps = rng.uniform(0.5, 3.5, (40, 2))
    builds = {"pairs": [], "masts": []}

    real = monitors._VerletList.pairs

    def counted(self, *a, **kw):
        before = self.builds
        out = real(self, *a, **kw)
        builds["pairs" if self._reach == 2.0 else "masts"].append(self.builds - before)
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(monitors._VerletList, "pairs", counted)
        tree = _minima(points, centres, aps, all_pairs=1, dense_ap=0)
    full = _minima(points, centres, aps, all_pairs=10**9, dense_ap=10**9)
    assert full == tree
    assert len(builds["pairs"]) == 2 * 60 and len(builds["masts"]) == 60
    for made in builds.values():  # remade after the first intervals, reused most of the time
        assert sum(made[2:]) >= 1
        assert sum(made) < len(made) / 2


# ------------------------------------------------------------ minima and maxima, by hand

WALLS = dict(
    wall_normals=np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]),
    wall_offsets=np.array([0.0, 6.0, 6.0, 0.0]),  # the square [0, 6]²
)


def test_interval_extrema_by_hand() -> None:
    """Three robots, two calls of two states each: per-robot maximum speeds over all four
    states, the smallest separations, chassis gaps (−2r), wall gap (−r) and mast gap (−r −
    mast radius) over all states; begin() forgets them."""
    mon = IntervalMonitor(
        3, body_radius_m=0.05, **WALLS, access_points=np.array([[3.0, 3.0]]),
        access_point_radius_m=0.1,
    )  # fmt: skip
    p1 = np.array([[[1.0, 1.0], [2.0, 1.0], [4.0, 4.0]], [[1.0, 1.0], [1.6, 1.0], [4.0, 4.0]]])
    c1 = p1 + [0.0, 0.1]
    v1 = np.array([[0.1, 0.4, 0.0], [0.3, 0.2, 0.0]])
    mon.observe_many(p1, c1, v1, 2 * v1)
    p2 = np.array([[[0.5, 1.0], [2.5, 1.0], [3.5, 3.0]], [[0.2, 1.0], [2.5, 1.0], [3.3, 3.0]]])
    v2 = np.array([[0.2, 0.1, 0.5], [0.0, 0.0, 0.05]])
    mon.observe_many(p2, p2, v2, v2)
    np.testing.assert_array_equal(mon.max_point_speed, [0.3, 0.4, 0.5])
    np.testing.assert_array_equal(mon.max_body_speed, [0.6, 0.8, 0.5])
    assert mon.min_point_separation_m == pytest.approx(0.6)  # robots 0, 1 at the 2nd state
    assert mon.min_robot_gap_m == pytest.approx(0.6 - 0.1)
    assert mon.min_wall_gap_m == pytest.approx(0.2 - 0.05)  # robot 0 at x = 0.2
    assert mon.min_ap_gap_m == pytest.approx(0.3 - 0.15)  # robot 2 at (3.3, 3.0)
    mon.begin()
    assert mon.min_point_separation_m == np.inf and not mon.max_point_speed.any()
    mon.observe_many(p1[:1], c1[:1], v1[:1], v1[:1])
    assert mon.min_point_separation_m == pytest.approx(1.0)
    assert mon.min_wall_gap_m == pytest.approx(1.0 - 0.05)


def test_one_robot_has_no_pairs_and_empty_intervals_change_nothing() -> None:
    mon = IntervalMonitor(1, body_radius_m=0.05, **WALLS, access_points=np.zeros((0, 2)),
                          access_point_radius_m=0.1)  # fmt: skip
    mon.observe_many(np.zeros((0, 1, 2)), np.zeros((0, 1, 2)), np.zeros((0, 1)), np.zeros((0, 1)))
    assert mon.min_wall_gap_m == np.inf
    x = np.array([[[2.0, 5.5]]])
    mon.observe_many(x, x, np.ones((1, 1)), np.ones((1, 1)))
    assert mon.min_point_separation_m == np.inf and mon.min_ap_gap_m == np.inf
    assert mon.min_wall_gap_m == pytest.approx(0.45)
    with pytest.raises(ValueError, match="n_robots=0 must be >= 1"):
        IntervalMonitor(0, body_radius_m=0.05, **WALLS, access_points=np.zeros((0, 2)),
                        access_point_radius_m=0.1)  # fmt: skip


# ------------------------------------------------------ the Verlet lists' reach, by hand


def grid_team(extra: np.ndarray) -> np.ndarray:
    """56 robots on a 0.5 m grid in [0.5, 4] × [0.5, 3.5] (more than the all-pairs limit),
    then ``extra``."""
    g = np.stack(np.meshgrid(0.5 + 0.5 * np.arange(8), 0.5 + 0.5 * np.arange(7)), -1)
    return np.concatenate([g.reshape(-1, 2), extra])


def tree_monitor(n: int, aps: np.ndarray) -> IntervalMonitor:
    return IntervalMonitor(n, body_radius_m=0.035, **WALLS, access_points=aps,
                           access_point_radius_m=0.03)  # fmt: skip


def test_robot_pair_list_is_remade_when_two_robots_close_in_from_both_ends() -> None:
    """Robots A and B 0.65 m apart, beyond the list made at the first interval (radius: the
    grid's 0.5 m + a skin of 4 r = 0.14 m). Each then moves 0.1 m toward the other: 0.45 m,
    the new minimum. Each end moved less than the skin, both together more: only a list reach
    of 2 (both ends move) sees that the list must be remade."""
    x0 = grid_team(np.array([[1.0, 5.0], [1.65, 5.0]]))
    x1 = x0.copy()
    x1[-2, 0] += 0.1
    x1[-1, 0] -= 0.1
    n = len(x0)
    assert n > monitors._ALL_PAIRS_MAX
    mon = tree_monitor(n, np.zeros((0, 2)))
    speed = np.zeros((1, n))
    mon.observe_many(x0[None], x0[None], speed, speed)
    assert mon.min_point_separation_m == pytest.approx(0.5)
    mon.begin()
    mon.observe_many(x1[None], x1[None], speed, speed)
    assert mon.min_point_separation_m == pytest.approx(0.45)
    assert mon.min_robot_gap_m == pytest.approx(0.45 - 0.07)


def test_mast_list_is_remade_when_a_robot_closes_in_on_a_far_mast() -> None:
    """Mast list (reach 1, masts stand still): the nearest robot–mast pair is 0.3 m apart
    (the bound), robot A 0.3 + 0.14 + 0.01 m from another mast, beyond the list. A moves
    0.16 m toward it (more than the skin): 0.29 m, the new minimum."""
    aps = np.array([[0.5, 4.8], [3.0, 5.5]])
    a0 = np.array([[3.0, 5.5 - 0.45]])
    x0 = grid_team(np.concatenate([[[0.5, 4.5]], a0]))
    x1 = x0.copy()
    x1[-1, 1] += 0.16
    n = len(x0)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(monitors, "_DENSE_AP_MAX", 0)
        mon = tree_monitor(n, aps)
        speed = np.zeros((1, n))
        mon.observe_many(x0[None], x0[None], speed, speed)
        assert mon.min_ap_gap_m == pytest.approx(0.3 - 0.065)
        mon.begin()
        mon.observe_many(x1[None], x1[None], speed, speed)
    assert mon.min_ap_gap_m == pytest.approx(0.29 - 0.065)


# --------------------------------------------------------------- contact attribution


def classifier() -> ContactClassifier:
    """Geoms: 0 floor, 1 a wheel (ignored), 2–4 the chassis of robots 0, 1, 2, 5 and 6 walls 0
    and 3, 7 mast 1."""
    role = np.array([0, 0, 1, 1, 1, 2, 2, 3])
    owner = np.array([0, 0, 0, 1, 2, 0, 3, 1])
    return ContactClassifier(geom_role=role, geom_owner=owner)


def test_contacts_are_attributed_to_the_robot_and_the_deepest_point() -> None:
    pairs = np.array([[0, 1], [1, 3], [4, 3], [3, 4], [6, 2], [7, 4], [2, 5], [5, 2]])
    dist = np.array([-1.0, -1.0, -1e-3, -4e-3, 2e-4, -5e-3, -1e-3, -3e-3])
    pos = np.arange(24, dtype=float).reshape(8, 3)
    ev = classifier()(pairs, dist, pos, time_s=1.5, duration_s=0.002)
    got = {(str(e.kind), e.robot, e.other): e for e in ev}
    assert set(got) == {
        ("robot_robot", 1, "robot2"),  # geoms 4, 3 in either order: the lower robot, 1
        ("robot_wall", 0, "wall3"),  # the wall listed first
        ("robot_ap", 2, "ap1"),
        ("robot_wall", 0, "wall0"),
    }
    rr = got[("robot_robot", 1, "robot2")]
    assert rr.penetration_m == 4e-3 and rr.position == (9.0, 10.0)  # the deeper of the two
    assert rr.other_index == 2 and rr.time_s == 1.5 and rr.duration_s == 0.002
    assert got[("robot_wall", 0, "wall3")].penetration_m == 0.0  # touching, not penetrating
    assert got[("robot_ap", 2, "ap1")].penetration_m == 5e-3
    w0 = got[("robot_wall", 0, "wall0")]
    assert w0.penetration_m == 3e-3 and w0.position == (21.0, 22.0) and w0.other_index == 0
    assert classifier()(pairs[:2], dist[:2], pos[:2], time_s=0.0, duration_s=0.002) == []


def test_classifier_rejects_mismatched_tables() -> None:
    with pytest.raises(ValueError, match=r"geom_role and geom_owner must be \(G,\), got \(3,\)"):
        ContactClassifier(geom_role=np.zeros(3), geom_owner=np.zeros(4))


def test_clearances_and_the_nearest_pair_by_hand() -> None:
    x = np.array([[0.5, 1.0], [5.0, 3.0], [2.0, 5.8]])
    np.testing.assert_allclose(
        monitors.wall_clearance(x, WALLS["wall_normals"], WALLS["wall_offsets"], 0.1),
        [0.4, 0.9, 0.1], rtol=1e-12)  # fmt: skip
    aps = np.array([[0.5, 2.0], [5.0, 0.0]])
    np.testing.assert_allclose(
        monitors.ap_clearance(x, aps, 0.1, 0.05),
        [0.85, 2.85, np.hypot(1.5, 3.8) - 0.15], rtol=1e-12)  # fmt: skip
    assert monitors.ap_clearance(x, np.zeros((0, 2)), 0.1, 0.05).tolist() == [np.inf] * 3
    assert min_pair_distance(np.zeros((1, 2))) == np.inf
    assert min_pair_distance(np.array([[0, 0], [3, 4]])) == 5.0  # integers


@pytest.mark.parametrize("n", [3, 45, 120])
def test_nearest_pair_on_both_paths(n: int) -> None:
    """Every pair up to 44 robots, k-d trees beyond: the same minimum as brute force; a robot
    without a finite position makes it NaN on either path (every pair is compared)."""
    rng = np.random.default_rng(n)
    x = rng.uniform(0, 4, (n, 2))
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    brute = d[np.triu_indices(n, 1)].min()
    assert min_pair_distance(x) == pytest.approx(brute, rel=1e-15)
    x[0] = np.nan
    assert np.isnan(min_pair_distance(x))


def test_two_robots_one_contact_and_bad_walls() -> None:
    """The smallest team has one pair; a single contact is reported (chassis listed first or
    second); walls must be (M, 2) with (M,) offsets."""
    mon = IntervalMonitor(2, body_radius_m=0.05, **WALLS, access_points=np.zeros((0, 2)),
                          access_point_radius_m=0.1)  # fmt: skip
    x = np.array([[[1.0, 1.0], [1.0, 1.3]]])
    mon.observe_many(x, x, np.zeros((1, 2)), np.zeros((1, 2)))
    assert mon.min_point_separation_m == pytest.approx(0.3)
    for pair in ([[2, 5]], [[5, 2]]):
        (ev,) = classifier()(np.array(pair), np.array([-1e-3]), np.zeros((1, 3)),
                             time_s=0.0, duration_s=0.002)  # fmt: skip
        assert (str(ev.kind), ev.robot, ev.other) == ("robot_wall", 0, "wall0")
    with pytest.raises(ValueError, match=r"wall_normals must be \(M, 2\) and wall_offsets \(M,\), "
                                         r"got \(4, 2\) and \(3,\)"):  # fmt: skip
        IntervalMonitor(2, body_radius_m=0.05, wall_normals=WALLS["wall_normals"],
                        wall_offsets=np.zeros(3), access_points=np.zeros((0, 2)),
                        access_point_radius_m=0.1)  # fmt: skip
