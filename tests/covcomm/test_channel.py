"""Link reliability R(d) (eq. 58) and the link set: R and R′ in closed form and by finite
differences, C¹ at both ends, and both paths of `links` (dense table, k-d tree) against a
brute-force list of every pair."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import covcomm.channel as channel
from covcomm.channel import Channel, links

SEEDS = st.integers(0, 2**32 - 1)


def test_reliability_closed_form_at_known_distances() -> None:
    """l = 0.3, u = 0.6: s = 1/3 at d = 0.4 gives 1 − 3/9 + 2/27 = 20/27; s = ½ gives ½."""
    ch = Channel(0.3, 0.6)
    d = np.array([0.0, 0.3, 0.4, 0.45, 0.5, 0.6, 0.9])
    np.testing.assert_allclose(
        ch.reliability(d), [1.0, 1.0, 20 / 27, 0.5, 7 / 27, 0.0, 0.0], rtol=0, atol=1e-15
    )
    # R′ = −6 s (1 − s)/(u − l): −(6·2/9)/0.3 at s = 1/3, −(6/4)/0.3 = −5 at s = ½.
    np.testing.assert_allclose(
        ch.derivative(d), [0.0, 0.0, -40 / 9, -5.0, -40 / 9, 0.0, 0.0], rtol=1e-13, atol=1e-13
    )


@pytest.mark.parametrize(("inner", "outer"), [(0.3, 0.6), (0.1, 0.15), (1.0, 4.0)])
def test_derivative_matches_finite_differences(inner: float, outer: float) -> None:
    """R′(d) against central differences of R inside (l, u), for windows of several widths
    (so the 1/(u − l) factor shows)."""
    ch = Channel(inner, outer)
    d = np.linspace(inner, outer, 41)[1:-1]
    h = 1e-6 * (outer - inner)
    fd = (ch.reliability(d + h) - ch.reliability(d - h)) / (2 * h)
    np.testing.assert_allclose(ch.derivative(d), fd, rtol=1e-6, atol=1e-9)


def test_reliability_is_c1_and_monotone() -> None:
    ch = Channel(0.2, 0.5)
    eps = 1e-9
    for end, value in ((0.2, 1.0), (0.5, 0.0)):
        assert abs(ch.reliability(np.array(end + eps))[()] - value) < 1e-12
        assert abs(ch.reliability(np.array(end - eps))[()] - value) < 1e-12
        assert abs(ch.derivative(np.array(end + eps))[()]) < 1e-6
        assert abs(ch.derivative(np.array(end - eps))[()]) < 1e-6
    d = np.linspace(0.0, 0.7, 701)
    assert np.all(np.diff(ch.reliability(d)) <= 0.0)


def test_channel_rejects_bad_windows() -> None:
    with pytest.raises(ValueError, match="channel.inner_m must be positive, got 0"):
        Channel(0, 0.5)
    with pytest.raises(ValueError, match=r"channel.outer_m=0.3 must exceed channel.inner_m=0.3"):
        Channel(0.3, 0.3)


def brute_force(x: np.ndarray, ap: np.ndarray, ch: Channel) -> dict[tuple[int, int], float]:
    """(src, dst) → distance of every link with R > 0, pair by pair."""
    n = len(x)
    nodes = np.concatenate([x, ap])
    out = {}
    for i in range(n):
        for j in range(len(nodes)):
            if i == j:
                continue
            d = float(np.hypot(*(x[i] - nodes[j])))
            if ch.reliability(np.array(d))[()] > 0:
                out[(i, j)] = d
    return out


def check_links(x: np.ndarray, ap: np.ndarray, ch: Channel) -> None:
    lk = links(x, ap, ch)
    expected = brute_force(x, ap, ch)
    got = list(zip(lk.src.tolist(), lk.dst.tolist(), strict=True))
    assert got == sorted(expected), "links must be every pair with R > 0, in (src, dst) order"
    np.testing.assert_allclose(lk.distance, [expected[p] for p in got], rtol=1e-14)
    np.testing.assert_allclose(lk.reliability, ch.reliability(lk.distance), rtol=1e-14)
    np.testing.assert_allclose(lk.derivative, ch.derivative(lk.distance), rtol=1e-12, atol=1e-14)
    nodes = np.concatenate([x, ap])
    diff = x[lk.src] - nodes[lk.dst]
    np.testing.assert_allclose(lk.unit, diff / lk.distance[:, None], rtol=1e-13, atol=1e-15)
    assert lk.n_robots == len(x) and lk.n_aps == len(ap)
    assert np.array_equal(lk.to_robot, lk.dst < len(x))


@settings(max_examples=25, deadline=None)
@given(seed=SEEDS, n=st.integers(1, 30), k=st.integers(0, 4), tree=st.booleans())
def test_links_are_every_pair_in_reach_on_both_paths(seed: int, n: int, k: int, tree: bool):
    rng = np.random.default_rng(seed)
    side = float(rng.uniform(0.5, 2.5))
    x = rng.uniform(0, side, (n, 2))
    ap = rng.uniform(0, side, (k, 2))
    ch = Channel(float(rng.uniform(0.1, 0.4)), 0.7)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(channel, "_DENSE_MAX", 0 if tree else 10**9)
        check_links(x, ap, ch)


def test_a_large_team_takes_the_tree_path_with_the_same_links() -> None:
    """70 robots, 4 APs: 70·74 > 4096 entries, so the k-d tree path; checked against brute
    force and, bit for bit, against the dense table."""
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 3, (70, 2))
    ap = rng.uniform(0, 3, (4, 2))
    ch = Channel(0.3, 0.6)
    assert 70 * 74 > channel._DENSE_MAX
    check_links(x, ap, ch)
    tree = links(x, ap, ch)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(channel, "_DENSE_MAX", 10**9)
        dense = links(x, ap, ch)
    for name in ("src", "dst", "distance", "reliability", "derivative", "unit"):
        assert np.array_equal(getattr(tree, name), getattr(dense, name)), name


def test_gradient_src_matches_finite_differences() -> None:
    """∇_{x_src} R_ij = R′(d) (x_src − x_dst)/d against central differences in x_src."""
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 1.2, (8, 2))
    ap = np.array([[0.6, 0.6]])
    ch = Channel(0.3, 0.6)
    lk = links(x, ap, ch)
    nodes = np.concatenate([x, ap])
    inside = (lk.distance > 0.3 + 1e-4) & (lk.distance < 0.6 - 1e-4)
    assert inside.sum() >= 5
    h = 1e-7
    for e in np.flatnonzero(inside):
        i, j = lk.src[e], lk.dst[e]
        fd = []
        for axis in range(2):
            dx = np.zeros(2)
            dx[axis] = h
            d = [np.linalg.norm(x[i] + s * dx - nodes[j]) for s in (1, -1)]
            r = ch.reliability(np.array(d))
            fd.append((r[0] - r[1]) / (2 * h))
        np.testing.assert_allclose(lk.gradient_src()[e], fd, rtol=1e-5, atol=1e-8)


def test_no_links_beyond_reach() -> None:
    lk = links(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 5.0]]), Channel(0.3, 0.6))
    assert lk.n_links == 0 and lk.src.dtype.kind == "i"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(channel, "_DENSE_MAX", 0)
        lk = links(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 5.0]]), Channel())
    assert lk.n_links == 0


def test_integer_positions_are_taken_as_metres() -> None:
    """Integer arrays (a user's grid) give the same links as floats, on both paths."""
    ch = Channel(0.5, 2.0)
    xi, api = np.array([[0, 0], [1, 0], [0, 1]]), np.array([[1, 1]])
    for dense_max in (10**9, 0):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(channel, "_DENSE_MAX", dense_max)
            a, b = links(xi, api, ch), links(xi.astype(float), api.astype(float), ch)
        assert a.n_links == b.n_links == 9
        np.testing.assert_array_equal(a.distance, b.distance)
        np.testing.assert_array_equal(a.unit, b.unit)


@pytest.mark.parametrize("dense_max", [10**9, 0])
def test_no_link_at_exactly_the_outer_radius(dense_max: int) -> None:
    """R(u) = 0: robots exactly u apart (0.5, exact in binary) share no link on either path,
    although the k-d tree's query returns pairs at distance ≤ u."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(channel, "_DENSE_MAX", dense_max)
        lk = links(np.array([[0.0, 0.0], [0.5, 0.0]]), np.array([[0.0, 0.5]]), Channel(0.25, 0.5))
    assert lk.n_links == 0


@pytest.mark.parametrize(("n", "k", "tree"), [(64, 0, False), (63, 4, True), (62, 4, False)])
def test_the_path_is_chosen_by_the_size_of_the_distance_table(n: int, k: int, tree: bool):
    """The dense table serves N (N + K) ≤ 4096 entries (64 robots without APs: exactly 4096),
    the k-d tree larger teams (63 robots and 4 APs: 4221)."""
    calls = []

    class CountingTree(channel.cKDTree):
        def __init__(self, *args, **kwargs):  # noqa: ANN002, ANN003
            calls.append(1)
            super().__init__(*args, **kwargs)

    rng = np.random.default_rng(n)
    x, ap = rng.uniform(0, 3, (n, 2)), rng.uniform(0, 3, (k, 2))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(channel, "cKDTree", CountingTree)
        check_links(x, ap, Channel(0.3, 0.6))
    assert bool(calls) == tree
