"""Coverage integrals (eq. 4, 5) and gradients (eq. 27, 29) against independent references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from covcomm.arena import Arena
from covcomm.coverage import evaluate
from covcomm.density import GaussianMixture, Sensing, paper_density
from covcomm.geometry import voronoi

SQUARE = Arena.square(2.0)
PAPER = paper_density()
PEAKED = GaussianMixture([1.0], [[1.3, 0.7]], [[[0.01, 0.0], [0.0, 0.01]]], normalized=True)
SENSING = Sensing(1.0)


def reference_rates(positions, density, sensing, arena=SQUARE):
    """r_i by adaptive 2-D quadrature on the fan of triangles of each cell."""
    t = voronoi(positions, arena)
    rates = np.zeros(len(positions))
    for e in range(t.edge_cell.size):
        i = t.edge_cell[e]
        xi, a, b = positions[i], t.edge_start[e], t.edge_end[e]
        ja, jb = a - xi, b - xi
        jac = abs(ja[0] * jb[1] - ja[1] * jb[0])

        def f(v, u, xi=xi, ja=ja, jb=jb):
            q = xi + u * ja + v * jb
            return sensing(xi, q) * density(q[None])[0]

        val, _ = integrate.dblquad(f, 0, 1, 0, lambda u: 1 - u, epsabs=0, epsrel=1e-12)
        rates[i] += val * jac
    return rates


@pytest.mark.parametrize("density", [PAPER, PEAKED], ids=["paper", "peaked"])
@pytest.mark.parametrize("seed", [0, 1])
def test_rates_match_adaptive_quadrature(density, seed):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.05, 1.95, (7, 2))
    got = evaluate(voronoi(x, SQUARE), density, SENSING)
    ref = reference_rates(x, density, SENSING)
    np.testing.assert_allclose(got.rates, ref, rtol=1e-8)
    np.testing.assert_allclose(got.coverage, ref.sum(), rtol=1e-8)


def test_paper_density_mass_matches_paper():
    # A flat sensor (huge width) turns r_i into ∫_{V_i} φ; their sum is ∫_A φ = 0.644.
    flat = Sensing(1e7)
    c = evaluate(voronoi(np.array([[0.5, 0.5], [1.5, 1.5]]), SQUARE), PAPER, flat)
    mass, _ = integrate.dblquad(
        lambda y, x: PAPER(np.array([[x, y]]))[0], 0, 2, 0, 2, epsabs=0, epsrel=1e-12
    )
    np.testing.assert_allclose(c.coverage, mass, rtol=1e-10)
    assert round(mass, 3) == 0.644


def test_uniform_density_mass_is_area():
    flat_density = GaussianMixture([1.0], [[1.0, 1.0]], [[[1e14, 0], [0, 1e14]]])
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 2, (12, 2))
    t = voronoi(x, SQUARE)
    c = evaluate(t, flat_density, Sensing(1e7))
    np.testing.assert_allclose(c.rates, t.areas, rtol=1e-9)


def test_symmetric_pair_has_equal_rates_and_mirrored_gradients():
    uniform = GaussianMixture([1.0], [[1.0, 1.0]], [[[1e14, 0], [0, 1e14]]])
    x = np.array([[0.5, 1.0], [1.5, 1.0]])
    c = evaluate(voronoi(x, SQUARE), uniform, SENSING)
    np.testing.assert_allclose(c.rates[0], c.rates[1], rtol=1e-12)
    np.testing.assert_allclose(c.grad_coverage[0], -c.grad_coverage[1], atol=1e-14)
    assert abs(c.grad_coverage[0, 1]) < 1e-14


def test_sum_of_rates_is_coverage():
    rng = np.random.default_rng(5)
    c = evaluate(voronoi(rng.uniform(0, 2, (20, 2)), SQUARE), PAPER, SENSING)
    assert c.coverage == pytest.approx(c.rates.sum(), rel=1e-15)


def _fd(fun, x, i, k, eps=1e-6):
    xp, xm = x.copy(), x.copy()
    xp[i, k] += eps
    xm[i, k] -= eps
    return (fun(xp) - fun(xm)) / (2 * eps)


positions_strategy = st.integers(2, 16).flatmap(
    lambda n: st.tuples(st.just(n), st.integers(0, 2**32 - 1), st.sampled_from([0.02, 0.3]))
)


@settings(max_examples=25, deadline=None)
@given(positions_strategy, st.sampled_from(["paper", "peaked"]))
def test_gradients_match_central_differences(args, which):
    n, seed, edge_band = args
    density = (
        PAPER
        if which == "paper"
        else GaussianMixture([1.0], [[1.3, 0.7]], [[[0.05, 0.0], [0.0, 0.05]]])
    )
    rng = np.random.default_rng(seed)
    # some robots hug the boundary (edge_band = 0.02), others anywhere
    x = rng.uniform(0.0, 2.0, (n, 2))
    x[: n // 2] = np.clip(x[: n // 2], edge_band, 2 - edge_band)
    x = np.clip(x, 1e-3, 2 - 1e-3)
    if min(np.linalg.norm(x[:, None] - x[None], axis=-1)[np.triu_indices(n, 1)]) < 1e-2:
        return
    c = evaluate(voronoi(x, SQUARE), density, SENSING)

    def cov(xx):
        return evaluate(voronoi(xx, SQUARE), density, SENSING)

    scale_h = np.abs(c.grad_coverage).max() + 1e-12
    scale_r = np.abs(c.grad_rates).max() + 1e-12
    for i in range(min(n, 4)):
        for k in range(2):
            fd_h = _fd(lambda xx: cov(xx).coverage, x, i, k)
            fd_r = _fd(lambda xx, i=i: cov(xx).rates[i], x, i, k)
            assert abs(fd_h - c.grad_coverage[i, k]) <= 1e-6 * scale_h
            assert abs(fd_r - c.grad_rates[i, k]) <= 1e-6 * scale_r


def test_cross_derivatives_match_central_differences():
    rng = np.random.default_rng(11)
    x = rng.uniform(0.1, 1.9, (12, 2))
    t = voronoi(x, SQUARE)
    c = evaluate(t, PAPER, SENSING)
    scale = np.abs(c.edge_cross).max()
    for e in np.flatnonzero(t.shared)[:15]:
        i, j = t.edge_cell[e], t.edge_other[e]
        for k in range(2):
            fd = _fd(
                lambda xx, j=j: evaluate(voronoi(xx, SQUARE), PAPER, SENSING).rates[j], x, i, k
            )
            assert abs(fd - c.edge_cross[e, k]) <= 1e-6 * scale
    assert np.all(c.edge_cross[~t.shared] == 0)


def test_many_edged_cells_gradient():
    # a robot ringed by 10 others has a 10-edged cell
    a = 2 * np.pi * np.arange(10) / 10 + 0.05
    x = np.vstack([[1.0, 1.0], np.c_[1 + 0.3 * np.cos(a), 1 + 0.3 * np.sin(a)]])
    t = voronoi(x, SQUARE)
    assert t.cell_start[1] - t.cell_start[0] == 10
    c = evaluate(t, PAPER, SENSING)
    for k in range(2):
        fd = _fd(lambda xx: evaluate(voronoi(xx, SQUARE), PAPER, SENSING).rates[0], x, 0, k)
        assert abs(fd - c.grad_rates[0, k]) <= 1e-6 * np.abs(c.grad_rates).max()


def test_paper_start_values_are_finite_and_positive():
    a = 2 * np.pi * np.arange(7) / 7
    x = np.concatenate(
        [np.array(c) + 0.2 * np.c_[np.cos(a), np.sin(a)] for c in ((0.6, 1.0), (1.4, 1.0))]
    )
    c = evaluate(voronoi(x, SQUARE), PAPER, SENSING)
    assert np.all(c.rates > 0)
    assert np.all(np.isfinite(c.grad_rates))
    assert 0.45 < c.coverage < 0.6
