"""The Lloyd baselines: centroids in closed form, saturation, the filter's guarantees."""

from __future__ import annotations

import numpy as np
import pytest

from covcomm.arena import Arena
from covcomm.coverage import evaluate
from covcomm.density import GaussianMixture, Sensing
from covcomm.geometry import voronoi
from covcomm.loop import Simulation
from covcomm.scenario import apply_overrides, load_scenario
from covcomm.teams.lloyd import LloydController, centroids

FLAT = GaussianMixture([1.0], [[1.0, 1.0]], [[[1e14, 0], [0, 1e14]]])


def _polygon_centroid(v: np.ndarray) -> np.ndarray:
    x, y = v[:, 0], v[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = cross.sum() / 2
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6 * a)


def test_flat_density_centroids_are_the_cells_centroids() -> None:
    rng = np.random.default_rng(3)
    x = rng.uniform(0.1, 1.9, size=(9, 2))
    t = voronoi(x, Arena.square(2.0))
    mass, c = centroids(t, FLAT)
    assert mass.sum() == pytest.approx(4.0, rel=1e-12)
    for i in range(9):
        cell = t.edge_start[t.edge_cell == i]  # the cell's corners, ordered by angle below
        cell = cell[np.argsort(np.arctan2(*(cell - x[i]).T[::-1]))]
        np.testing.assert_allclose(c[i], _polygon_centroid(cell), atol=1e-12)


def test_gaussian_masses_exact_and_centroids_match_a_fine_grid() -> None:
    """The masses against the closed form of covcomm.coverage (a flat sensor: r_i = ∫_{V_i} φ),
    the centroids against a 2.5 mm grid (its boundary error ~1e-4 m)."""
    s = load_scenario("paper-slow")
    x = s.initial_positions()
    t = voronoi(x, s.arena())
    mass, c = centroids(t, s.density())
    exact = evaluate(t, s.density(), Sensing(width_m=1e4)).rates
    np.testing.assert_allclose(mass, exact, rtol=1e-7)
    g = (np.arange(800) + 0.5) / 400.0
    q = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    owner = np.argmin(((q[:, None] - x[None]) ** 2).sum(-1), axis=1)
    w = s.density()(q)
    for i in (0, 7, 13):
        mine = owner == i
        grid = (w[mine, None] * q[mine]).sum(0) / w[mine].sum()
        np.testing.assert_allclose(c[i], grid, atol=1e-3)


def test_command_points_at_the_centroid_and_is_saturated() -> None:
    s = load_scenario("paper-fast")
    law = LloydController(s.arena(), s.density(), speed_mps=0.5, control_period_s=0.01,
                          gain_per_s=100.0)  # fmt: skip
    x = s.initial_positions()
    u = law.command(x)
    _, c = centroids(voronoi(x, s.arena()), s.density())
    speed = np.hypot(*u.T)
    assert speed.max() == pytest.approx(0.5, rel=1e-12)
    cos = np.einsum("ij,ij->i", u, c - x) / (speed * np.hypot(*(c - x).T))
    np.testing.assert_allclose(cos, 1.0, atol=1e-12)


def test_lloyd_filtered_keeps_2rho_and_alpha_lloyd_does_not_route() -> None:
    for name in ("lloyd", "lloyd-filtered"):
        s = apply_overrides(load_scenario("paper-fast"), [f"controller={name}"])
        sim = Simulation.from_scenario(s, world="kinematic")
        sim.reset()
        records = [sim.step() for _ in range(150)]
        sep = min(r.world.min_point_separation_m for r in records)
        speed = max(float(r.world.max_point_speed.max()) for r in records)
        if name == "lloyd":
            assert records[-1].control is None  # bare steps: scored by the testbed
            assert speed <= 0.5 * (1 + 1e-12)
        else:
            assert records[-1].control is records[-1].scored
            assert sep >= 2 * s.motion.safety_margin_m
            assert speed <= s.motion.trust_region_m / s.motion.control_period_s * (1 + 1e-9)
        assert records[-1].scored.coverage.coverage > records[0].scored.coverage.coverage
