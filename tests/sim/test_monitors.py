"""Tests for covcomm.sim.monitors: the contact pre-check against the full selection; the
interval minima of large teams (k-d tree candidates) against every pair, bit for bit."""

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
