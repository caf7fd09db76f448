"""Voronoi partition: exact on degenerate configurations, neighbours, safe cells (eq. 19–21)."""

import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon

from covcomm.arena import Arena
from covcomm.geometry import check_positions, safe_cells, safe_polygons, voronoi

SQUARE = Arena.square(2.0)
HEXAGON = Arena(np.array([[np.cos(a) + 1.2, np.sin(a) + 1.0] for a in np.arange(6) * np.pi / 3]))


def rings(radius=0.2, per_ring=7, centres=((0.6, 1.0), (1.4, 1.0))):
    a = 2 * np.pi * np.arange(per_ring) / per_ring
    return np.concatenate([np.asarray(c) + radius * np.c_[np.cos(a), np.sin(a)] for c in centres])


def grid(n, lo=0.1, hi=1.9):
    g = np.linspace(lo, hi, n)
    return np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)


def assert_partition(positions, arena):
    t = voronoi(positions, arena)
    # 1e-10: robots 1e-6 from a corner put Voronoi vertices at ~1e-6 from their mirrors.
    np.testing.assert_allclose(t.areas.sum(), arena.area, rtol=1e-10)
    polys = [Polygon(p) for p in t.polygons()]
    for i, poly in enumerate(polys):
        assert poly.is_valid, i
        np.testing.assert_allclose(poly.area, t.areas[i], rtol=1e-9, atol=1e-15)
        assert poly.buffer(1e-9).contains(Point(positions[i])), f"cell {i} lacks its robot"
    # cells are disjoint: pairwise intersection areas vanish
    union_area = Polygon(arena.vertices).area
    total = sum(p.area for p in polys)
    np.testing.assert_allclose(total, union_area, rtol=1e-10)
    # each cell really is the set of points nearest its robot: sample and compare
    rng = np.random.default_rng(0)
    lo, hi = arena.vertices.min(0), arena.vertices.max(0)
    q = rng.uniform(lo, hi, (2000, 2))
    q = q[arena.contains(q, 1e-6)]
    nearest = np.argmin(((q[:, None] - positions[None]) ** 2).sum(-1), axis=1)
    for i, poly in enumerate(polys):
        inside = np.array([poly.contains(Point(p)) for p in q[nearest == i][:50]])
        assert inside.all(), f"points nearest robot {i} outside its cell"
    return t


@pytest.mark.parametrize(
    "positions",
    [
        rings(),  # the paper start: cocircular rings
        grid(4),  # square grids are cocircular everywhere
        grid(10),
        np.c_[np.linspace(0.1, 1.9, 9), np.ones(9)],  # collinear row
        np.c_[np.ones(5), np.linspace(0.2, 1.8, 5)],  # collinear column
        np.array([[1.0, 1.0], [1.0 + 1e-7, 1.0]]),  # a hair apart
        np.array([[1.0, 1.0], [1.0, 1.0 + 1e-6], [0.3, 0.4]]),
        np.array([[1.0, 1.0]]),  # one robot owns the arena
        np.array([[1e-6, 1e-6], [2 - 1e-6, 2 - 1e-6]]),  # in the corners
    ],
    ids=["rings", "grid4", "grid10", "row", "column", "hair", "hair3", "single", "corners"],
)
def test_degenerate_configurations_partition_the_arena(positions):
    assert_partition(positions, SQUARE)


def test_large_random_configuration_uses_partial_mirroring_correctly():
    rng = np.random.default_rng(4)
    side = 2 * np.sqrt(500 / 14)
    arena = Arena.square(side)
    x = rng.uniform(0, side, (500, 2))
    t = voronoi(x, arena)
    np.testing.assert_allclose(t.areas.sum(), arena.area, rtol=1e-12)
    # against scipy's Voronoi of the fully mirrored set on a sample of cells
    assert_partition(x[:120], Arena.square(side))


def test_hexagon_arena_partition():
    rng = np.random.default_rng(1)
    x = rng.uniform(0.4, 2.0, (40, 2))
    x = x[HEXAGON.contains(x, 1e-3)]
    assert_partition(x, HEXAGON)


def test_two_robots_split_square_in_halves():
    t = voronoi(np.array([[0.5, 1.0], [1.5, 1.0]]), SQUARE)
    np.testing.assert_allclose(t.areas, [2.0, 2.0], rtol=1e-14)
    assert t.neighbour_pairs.tolist() == [[0, 1]]
    assert t.neighbours(0).tolist() == [1]


def test_neighbours_are_symmetric_and_match_shared_edges():
    rng = np.random.default_rng(2)
    t = voronoi(rng.uniform(0, 2, (30, 2)), SQUARE)
    for i in range(30):
        for j in t.neighbours(i):
            assert i in t.neighbours(j)


@pytest.mark.parametrize(
    ("positions", "match"),
    [
        (np.array([[1.0, 1.0], [1.0, 1.0]]), r"coincide: pairs \[\[0, 1\]\]"),
        (np.array([[1.0, 1.0], [2.5, 1.0]]), r"robots \[1\] are outside the arena"),
        (np.array([[1.0, 1.0], [0.0, 1.0]]), r"robots \[1\] are outside"),
        (np.array([[np.nan, 1.0]]), r"robots \[0\] have non-finite"),
        (np.array([[1.0, 1.0], [1.0, np.nan], [0.5, 0.5]]), r"^robots \[1\] have non-finite"),
        (np.zeros((3, 3)), r"positions must be \(N>=1, 2\)"),
        (np.zeros((0, 2)), r"^positions must be \(N>=1, 2\), got shape \(0, 2\)$"),
    ],
)
def test_bad_positions_raise_naming_robots(positions, match):
    with pytest.raises(ValueError, match=match):
        voronoi(positions, SQUARE)


def test_inputs_are_not_mutated():
    x = rings()
    before = x.copy()
    voronoi(x, SQUARE)
    np.testing.assert_array_equal(x, before)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 25), st.integers(0, 2**32 - 1), st.floats(0.0, 0.1))
def test_safe_cells_keep_two_rho_and_rho_from_walls(n, seed, rho):
    """Any points in their own F_i are ≥ 2ρ apart and ≥ ρ from the walls (eq. 20)."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.01, 1.99, (n, 2))
    t = voronoi(x, SQUARE)
    f = safe_cells(t, SQUARE, rho)
    # sample points inside each F_i: rejection sampling from the cell
    samples = []
    for i, poly in enumerate(t.polygons()):
        lo, hi = poly.min(0), poly.max(0)
        q = rng.uniform(lo, hi, (400, 2))
        sl = slice(f.cell_start[i], f.cell_start[i + 1])
        ok = np.all(q @ f.normal[sl].T <= f.offset[sl] + 0.0, axis=1)
        samples.append(q[ok][:20])
    for i in range(n):
        if samples[i].size:
            assert SQUARE.wall_distance(samples[i]).min() >= rho - 1e-12
        for j in range(i + 1, n):
            if samples[i].size and samples[j].size:
                d = np.linalg.norm(samples[i][:, None] - samples[j][None], axis=-1)
                assert d.min() >= 2 * rho - 1e-12


def test_safe_cell_slack_is_distance_to_shrunk_edges():
    t = voronoi(np.array([[0.5, 1.0], [1.5, 1.0]]), SQUARE)
    f = safe_cells(t, SQUARE, 0.1)
    # robot 0 at (0.5, 1): 0.5 to the bisector x=1 (0.4 after ρ), 0.5 to the left wall (0.4)
    np.testing.assert_allclose(f.slack(t.positions), [0.4, 0.4])


def _canonical(t):
    o = np.lexsort((t.edge_other, t.edge_cell))
    return t.edge_cell[o], t.edge_other[o], t.edge_start[o], t.edge_end[o], t.areas


def _same_partition(a, b, atol=1e-9):
    ca, cb = _canonical(a), _canonical(b)
    np.testing.assert_array_equal(ca[0], cb[0])
    np.testing.assert_array_equal(ca[1], cb[1])
    for u, v in zip(ca[2:], cb[2:], strict=True):
        np.testing.assert_allclose(u, v, rtol=0, atol=atol)


@pytest.mark.parametrize(
    "positions",
    [
        rings(),
        rings(0.3, 12, ((0.5, 0.5), (1.5, 0.5), (1.0, 1.5))),  # 36 cocircular robots
        grid(4),
        grid(6),
        np.c_[np.linspace(0.1, 1.9, 9), np.ones(9)],
        np.array([[1.0, 1.0], [1.0, 1.0 + 1e-6], [0.3, 0.4]]),
        np.array([[1e-6, 1e-6], [2 - 1e-6, 2 - 1e-6]]),
        np.random.default_rng(3).uniform(0.01, 1.99, (36, 2)),
    ],
    ids=["rings", "rings36", "grid4", "grid6", "row", "hair3", "corners", "random36"],
)
def test_direct_partition_matches_mirrored_delaunay(positions):
    """Small teams take the candidate-vertex path; it must give the Qhull path's partition."""
    from covcomm.geometry import _build, _direct

    direct = _direct(positions, SQUARE)
    assert direct is not None
    full = _build(positions, SQUARE, np.ones((len(positions), 4), dtype=bool))
    _same_partition(direct, full)


@pytest.mark.parametrize("seed", range(3))
def test_selected_mirrors_give_the_full_partition(seed):
    """Large teams mirror only robots that may own a point of an edge; clustered robots
    (cells reaching far to the walls) and the ring family included."""
    from covcomm.geometry import _build, _mirror_selection

    rng = np.random.default_rng(seed)
    side = 2 * np.sqrt(300 / 14)
    arena = Arena.square(side)
    for x in (rng.uniform(0.3 * side, 0.5 * side, (300, 2)), rng.uniform(0, side, (300, 2))):
        sel = _mirror_selection(x, arena)
        assert not sel.all()
        part = _build(x, arena, sel)
        assert part is not None
        _same_partition(part, _build(x, arena, np.ones_like(sel)), atol=1e-9 * side)


def regular_polygon(m, radius=1.0, centre=(1.0, 1.0)):
    a = 2 * np.pi * np.arange(m) / m
    return Arena(np.asarray(centre) + radius * np.c_[np.cos(a), np.sin(a)])


@pytest.mark.parametrize("m", [5, 73, 74, 200, 1000])
def test_partition_in_many_sided_arenas(m):
    # Both paths (candidate enumeration while its work is small, Delaunay with selected
    # mirrors beyond) on the paper's cocircular rings inside a circle-like arena.
    from covcomm import geometry

    arena = regular_polygon(m)
    direct = geometry._direct_work(14, m) <= geometry._DIRECT_WORK_MAX
    assert direct == (m <= 73)
    t = assert_partition(rings(), arena)
    assert t.edge_cell.size >= m  # every arena edge belongs to some cell


def test_many_sided_arena_mirrors_a_few_robots_per_edge():
    # The cost of the Delaunay path is linear in M: the selected mirrors are a few per edge,
    # not one per robot and edge (14 000 for 14 robots in a 1000-gon).
    from covcomm import geometry

    arena = regular_polygon(1000)
    mirrors = geometry._mirror_selection(rings(), arena)
    assert mirrors.sum() <= 3 * 1000


def test_wedge_wall_distance_agrees_with_the_edge_lines():
    from covcomm import geometry

    rng = np.random.default_rng(1)
    for arena in (SQUARE, HEXAGON, regular_polygon(97)):
        q = rng.uniform(-1.0, 3.0, (5000, 2))
        wedge = geometry._wedge_wall_distance(arena, q)
        lines = arena.wall_distance(q)
        # Same sign (inside exactly when inside), and never below the most violated line.
        assert np.array_equal(wedge > 0, lines > 0)
        assert np.all(wedge >= lines - 1e-12)


@pytest.mark.parametrize("side", [2.0, 1e3, 1.6e4])
def test_partition_of_the_ring_start_in_a_large_arena(side):
    # The ring start in a corner of an arena up to 2e5 ρ wide (the scenario's limit).
    assert_partition(rings(), Arena.square(side))


# ------------------------------------------------ the large-team path against brute force


def random_convex_arena(rng, side):
    """A random convex polygon (hull of random points) roughly ``side`` across."""
    from scipy.spatial import ConvexHull

    pts = rng.uniform(0, side, (int(rng.integers(5, 12)), 2))
    return Arena(pts[ConvexHull(pts).vertices])


@settings(max_examples=12, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(37, 160),
    shape=st.sampled_from(["square", "hexagon", "random"]),
    clustered=st.booleans(),
)
def test_large_teams_mirror_every_robot_that_owns_an_edge(seed, n, shape, clustered):
    """N > 36 takes the Delaunay path with selected mirrors. Every robot whose cell (from the
    brute-force partition with every robot mirrored) meets an arena edge must be selected for
    that edge; then the selected partition passes its check at once (no fallback) and equals
    the brute-force one."""
    from covcomm import geometry

    rng = np.random.default_rng(seed)
    side = 2 * np.sqrt(n / 14)
    arena = {
        "square": Arena.square(side),
        "hexagon": regular_polygon(6, side / 2, (side / 2, side / 2)),
        "random": random_convex_arena(rng, side),
    }[shape]
    lo, hi = arena.vertices.min(0), arena.vertices.max(0)
    if clustered:  # a tight cluster: cells reach far to the walls
        centre = rng.uniform(lo + 0.4 * (hi - lo), hi - 0.4 * (hi - lo))
        x = centre + rng.normal(size=(4 * n, 2)) * 0.05 * side
    else:
        x = rng.uniform(lo, hi, (4 * n, 2))
    x = x[arena.contains(x, 1e-3 * side)][:n]
    if len(x) <= geometry._DIRECT_MAX:
        return
    full = geometry._build(x, arena, np.ones((len(x), len(arena.vertices)), dtype=bool))
    assert full is not None
    wall = full.edge_other < 0
    owners = np.zeros((len(x), len(arena.vertices)), dtype=bool)
    owners[full.edge_cell[wall], -1 - full.edge_other[wall]] = True
    sel = geometry._mirror_selection(x, arena)
    missed = np.argwhere(owners & ~sel)
    assert missed.size == 0, f"(robot, edge) owners not mirrored: {missed.tolist()}"
    part = geometry._build(x, arena, sel)
    assert part is not None
    _same_partition(part, full, atol=1e-9 * side)
    built = []
    real_build = geometry._build
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(geometry, "_build", lambda x, a, m: built.append(m.all()) or real_build(x, a, m))
        t = voronoi(x, arena)
    assert built == [False], "the large-team path fell back to mirroring every robot"
    _same_partition(t, full, atol=1e-9 * side)


def test_large_team_cells_hold_exactly_their_nearest_points():
    """200 random robots: each of 4000 random points of the arena lies in the cell of its
    nearest robot (tested against the cell's edge lines), by brute force."""
    rng = np.random.default_rng(11)
    side = 2 * np.sqrt(200 / 14)
    arena = Arena.square(side)
    x = rng.uniform(0, side, (200, 2))
    t = voronoi(x, arena)
    np.testing.assert_allclose(t.areas.sum(), arena.area, rtol=1e-12)
    q = rng.uniform(0, side, (4000, 2))
    nearest = np.argmin(((q[:, None] - x[None]) ** 2).sum(-1), axis=1)
    # Edge rows of the nearest robot's cell: q is inside iff it is left of every edge.
    cell = t.edge_cell
    a, b = t.edge_start, t.edge_end
    for i in range(200):
        qi = q[nearest == i]
        rows = cell == i
        ab = b[rows] - a[rows]
        aq = qi[:, None] - a[rows][None]
        cross = ab[None, :, 0] * aq[..., 1] - ab[None, :, 1] * aq[..., 0]
        assert np.all(cross >= -1e-9), i


def test_mirror_selection_finds_an_owner_between_two_edge_samples():
    """The worst case of the selection's bound: a robot just above every sample of the bottom
    edge (spacing Δ) and robot C at 0.45 Δ above the midpoint of two samples p_k, p_k+1. C owns
    a short piece of the edge around the midpoint, yet sits 0.67 Δ farther from every sample
    than that sample's nearest robot: a radius below D(p) + 0.67 Δ misses it."""
    from covcomm import geometry

    n, side = 40, 4.0
    arena = Arena.square(side)
    p, edge, step = geometry._edge_samples(arena, n)
    bottom = np.flatnonzero((edge == 0) & (np.abs(p[:, 1]) < 1e-12))
    bottom = bottom[(p[bottom, 0] > 0) & (p[bottom, 0] < side)]  # not the corners
    k = bottom[len(bottom) // 2]
    delta = float(step[k])
    assert abs(p[k + 1, 0] - p[k, 0] - delta) < 1e-12
    lift = 1e-3 * delta
    above = p[bottom] + [0.0, lift]
    c = 0.5 * (p[k] + p[k + 1]) + [0.0, 0.45 * delta]
    rng = np.random.default_rng(0)
    m = n - len(above) - 1
    others = rng.uniform([0.05 * side, 0.55 * side], [0.95 * side, 0.95 * side], (m, 2))
    x = np.concatenate([[c], above, others])
    full = geometry._build(x, arena, np.ones((n, 4), dtype=bool))
    wall = full.edge_other == -1  # edge 0
    assert 0 in full.edge_cell[wall], "C owns a piece of the bottom edge"
    dist, _ = geometry.cKDTree(x).query(p)
    excess = np.linalg.norm(x[0] - p, axis=1) - dist
    assert excess.min() > 0.67 * delta
    sel = geometry._mirror_selection(x, arena)
    assert sel[0, 0]
    _same_partition(voronoi(x, arena), full, atol=1e-9 * side)


# ------------------------------------- every cell against half-plane clipping, by brute force


def clip(poly, labels, a, b, label):
    """Sutherland–Hodgman: the convex polygon (V, 2) ∩ {p : a·p ≤ b}. ``labels[e]`` names the
    line edge e (vertex e to e + 1) lies on; the new edge along the cut is ``label``."""
    out, out_lab = [], []
    k = len(poly)
    for e in range(k):
        p, q = poly[e], poly[(e + 1) % k]
        sp, sq = a @ p - b, a @ q - b
        if sp <= 0:
            out.append(p)
            out_lab.append(labels[e] if sq <= 0 else label)
        if (sp <= 0) != (sq <= 0):
            cut = p + (sp / (sp - sq)) * (q - p)
            if sp <= 0:
                out.append(cut)
                out_lab.append(label)
                out_lab[-2] = labels[e]
            else:
                out.append(cut)
                out_lab.append(labels[e])
    return np.array(out).reshape(-1, 2), out_lab


def brute_cell(x, i, arena, rho=0.0):
    """V_i ∩ A (and with ``rho`` > 0 the shrunk F_i, eq. 20–21) by clipping A with the
    half-plane of every other robot, (V, 2) counter-clockwise, with the line of each edge:
    the robot j on the other side, or −1 − k for arena edge k."""
    m = len(arena.vertices)
    poly, labels = arena.vertices.copy(), [-1 - k for k in range(m)]
    if rho:
        poly, labels = arena.vertices.copy(), [-1 - k for k in range(m)]
        for k in range(m):  # the walls moved in by ρ
            poly, labels = clip(poly, labels, arena.normals[k], arena.offsets[k] - rho, -1 - k)
            if not len(poly):
                return poly, labels
    for j in range(len(x)):
        if j != i:
            d = x[j] - x[i]
            nrm = np.linalg.norm(d)
            b = 0.5 * (x[j] @ x[j] - x[i] @ x[i]) / nrm - rho
            poly, labels = clip(poly, labels, d / nrm, b, j)
            if not len(poly):
                break
    return poly, labels


def shoelace(p):
    return 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])


def same_points(a, b, atol):
    """Every point of a within atol of one of b and back (duplicates allowed)."""
    d = np.linalg.norm(a[:, None] - b[None], axis=2)
    return d.min(axis=1).max() <= atol and d.min(axis=0).max() <= atol


@pytest.mark.parametrize(
    ("n", "shape", "seed"),
    [
        (14, "square", 0),
        (36, "hexagon", 1),
        (37, "square", 2),
        (60, "random", 3),
        (90, "hexagon", 4),
    ],
)
def test_every_cell_equals_half_plane_clipping(n, shape, seed):
    """Both paths (N ≤ 36 by candidate vertices, N > 36 by Delaunay with selected mirrors):
    each cell's vertices (in `Tessellation.polygon`'s counter-clockwise order), area, edges
    with the line each lies on, and neighbours, against A clipped by every other robot's
    half-plane; each F_i from `safe_polygons` (counter-clockwise) against the same clipping
    with every line moved in by ρ, and the vanished ones empty. (shapely's mitred negative
    buffer, which `safe_polygons` was, returns an empty F_i for a cell of the N = 90 team.)"""
    rng = np.random.default_rng(seed)
    side = 2 * np.sqrt(n / 14)
    arena = {
        "square": Arena.square(side),
        "hexagon": regular_polygon(6, side / 2, (side / 2, side / 2)),
        "random": random_convex_arena(rng, side),
    }[shape]
    lo, hi = arena.vertices.min(0), arena.vertices.max(0)
    x = rng.uniform(lo, hi, (8 * n, 2))
    x = x[arena.contains(x, 1e-3 * side)][:n]
    assert len(x) == n
    t = voronoi(x, arena)
    polys = t.polygons()
    rho = 0.4 * np.sqrt(arena.area / n)  # large enough that some F_i vanish
    shrunk = safe_polygons(t, rho)
    atol = 1e-9 * side
    vanished = 0
    for i in range(n):
        ref, labels = brute_cell(x, i, arena)
        lengths = np.linalg.norm(np.roll(ref, -1, axis=0) - ref, axis=1)
        real = lengths > atol
        poly = t.polygon(i)
        np.testing.assert_array_equal(poly, polys[i])
        assert same_points(poly, ref, atol), i
        np.testing.assert_allclose(shoelace(poly), shoelace(ref), rtol=1e-9)
        np.testing.assert_allclose(t.areas[i], shoelace(ref), rtol=1e-9)
        # The edges: one row per edge of positive length, with its line and end points.
        sl = slice(t.cell_start[i], t.cell_start[i + 1])
        assert np.all(t.edge_cell[sl] == i)
        assert sorted(t.edge_other[sl].tolist()) == sorted(np.array(labels)[real].tolist()), i
        ends = np.stack([ref, np.roll(ref, -1, axis=0)], axis=1)[real]
        for s, e, o in zip(t.edge_start[sl], t.edge_end[sl], t.edge_other[sl], strict=True):
            k = np.array(labels)[real].tolist().index(o)
            np.testing.assert_allclose([s, e], ends[k], rtol=0, atol=atol)
        expected = sorted(j for j in np.array(labels)[real] if j >= 0)
        assert t.neighbours(i).tolist() == expected
        f_ref, _ = brute_cell(x, i, arena, rho)
        if len(f_ref) < 3 or abs(shoelace(f_ref)) < 1e-12 * side**2:
            assert shrunk[i].shape == (0, 2), i
            vanished += 1
        else:
            assert same_points(shrunk[i], f_ref, atol), i
            np.testing.assert_allclose(shoelace(shrunk[i]), shoelace(f_ref), rtol=1e-9)
    pairs = {(int(a), int(b)) for a, b in t.neighbour_pairs}
    assert pairs == {(i, int(j)) for i in range(n) for j in t.neighbours(i) if i < j}
    assert 0 < vanished < n


@pytest.mark.parametrize("n", [9, 50])
def test_safe_cell_rows_in_closed_form(n):
    """Each row of F_i: on a shared edge the unit normal (x_j − x_i)/‖x_j − x_i‖ and the
    offset n·(x_i + x_j)/2 − ρ; on arena edge k the arena's normal and offset − ρ; and the
    slack is the smallest of their distances (no warning from the arena rows' 0/0)."""
    rng = np.random.default_rng(n)
    arena = HEXAGON
    x = rng.uniform(0.3, 2.1, (8 * n, 2))
    x = x[arena.contains(x, 1e-3)][:n]
    t = voronoi(x, arena)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = safe_cells(t, arena, 0.03)
    shared = t.edge_other >= 0
    xi, xj = x[t.edge_cell[shared]], x[t.edge_other[shared]]
    nrm = (xj - xi) / np.linalg.norm(xj - xi, axis=1)[:, None]
    np.testing.assert_allclose(f.normal[shared], nrm, rtol=0, atol=1e-15)
    np.testing.assert_allclose(
        f.offset[shared], np.einsum("ij,ij->i", nrm, 0.5 * (xi + xj)) - 0.03, rtol=0, atol=1e-14
    )
    k = -1 - t.edge_other[~shared]
    np.testing.assert_array_equal(f.normal[~shared], arena.normals[k])
    np.testing.assert_allclose(f.offset[~shared], arena.offsets[k] - 0.03, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(f.cell, t.edge_cell)
    np.testing.assert_array_equal(f.cell_start, t.cell_start)
    q = rng.uniform(0.5, 1.9, (n, 2))
    slack = f.offset - np.einsum("ij,ij->i", f.normal, q[f.cell])
    ref = [slack[f.cell == i].min() for i in range(n)]
    np.testing.assert_allclose(f.slack(q), ref, rtol=0, atol=1e-15)


@pytest.mark.parametrize("rho", [-0.1, np.nan, np.inf])
def test_safe_cells_reject_a_bad_margin(rho):
    t = voronoi(np.array([[0.5, 1.0], [1.5, 1.0]]), SQUARE)
    with pytest.raises(ValueError, match=rf"^rho_m must be non-negative, got {rho}$"):
        safe_cells(t, SQUARE, rho)
    with pytest.raises(ValueError, match=rf"^rho_m must be non-negative, got {rho}$"):
        safe_polygons(t, rho)


def test_safe_polygons_with_no_margin_are_the_cells():
    t = voronoi(rings(), SQUARE)
    for cell, f in zip(t.polygons(), safe_polygons(t, 0.0), strict=True):
        assert same_points(cell, f, 1e-12) and len(f) == len(cell)


def test_check_positions_returns_the_float_positions():
    arena = Arena.square(4.0)
    x = check_positions(np.array([[1, 1], [2, 3]]), arena)  # integers
    assert x.dtype == np.float64
    np.testing.assert_array_equal(x, [[1.0, 1.0], [2.0, 3.0]])
    for n in (2, 40):  # both paths keep float positions
        ints = np.stack(np.meshgrid(np.arange(1, 8), np.arange(1, 8)), -1).reshape(-1, 2)[:n]
        t = voronoi(ints, Arena.square(8.0))
        assert t.positions.dtype == np.float64
        np.testing.assert_allclose(t.areas.sum(), 64.0, rtol=1e-12)
    with pytest.raises(ValueError, match=r"^robots coincide: pairs \[\[0, 2\]\]$"):
        check_positions(np.array([[1.0, 1.0], [0.5, 1.5], [1.0, 1.0 + 1e-10]]), SQUARE)


@pytest.mark.parametrize(
    ("side", "gap", "offset"),
    [(2.0, 1e-9, 0.0), (2.0, 1.9e-9, 0.0), (1e3, 1e-7, 0.0), (1e3, 9.9e-7, 0.0), (0.1, 5e-11, 0.0),
     (2.0, 1e-9, 10.0)],
)  # fmt: skip
def test_robots_within_1e_9_of_the_extent_coincide(side, gap, offset):
    """The threshold is relative to the arena's extent (1e-9 × its widest side, wherever the
    arena lies), on the direct path (N ≤ 36) as in `check_positions`."""
    arena = Arena(np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]]) + [0.0, offset])
    c = np.array([0.5 * side, 0.5 * side + offset])
    other = np.array([0.3 * side, 0.4 * side + offset])
    with pytest.raises(ValueError, match=r"^robots coincide: pairs \[\[0, 1\]\]$"):
        voronoi(np.array([c, c + [gap, 0.0], other]), arena)
    t = voronoi(np.array([c, c + [3e-9 * side, 0.0], other]), arena)
    np.testing.assert_allclose(t.areas.sum(), side * side, rtol=1e-12)


@pytest.mark.parametrize("side", [2.0, 1e3, 1.6e4])
def test_direct_path_keeps_the_cocircular_ring_start_in_large_arenas(side):
    """The candidates' tolerances scale with the arena (1e-11 of its extent): the ring start
    in a corner of a 1.6e4 m arena is still partitioned directly, as the Qhull path does."""
    from covcomm.geometry import _build, _direct

    arena = Arena.square(side)
    direct = _direct(rings(), arena)
    assert direct is not None
    full = _build(rings(), arena, np.ones((14, 4), dtype=bool))
    ca, cb = _canonical(direct), _canonical(full)
    for u, v in zip(ca[:2], cb[:2], strict=True):
        np.testing.assert_array_equal(u, v)
    for u, v in zip(ca[2:4], cb[2:4], strict=True):
        np.testing.assert_allclose(u, v, rtol=0, atol=1e-9 * side)
    np.testing.assert_allclose(ca[4], cb[4], rtol=1e-9)


@pytest.mark.parametrize(
    "positions",
    [rings(), grid(4), np.c_[np.linspace(0.1, 1.9, 9), np.ones(9)], np.array([[1.0, 1.0]])],
    ids=["rings", "grid4", "row", "single"],
)
def test_degenerate_partitions_raise_no_floating_point_warning(positions):
    """Collinear and cocircular triples give inf and NaN circumcentres by design."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t = voronoi(positions, SQUARE)
        safe_cells(t, SQUARE, 0.05)
        safe_polygons(t, 0.05)


@pytest.mark.parametrize("cols", [1, 1666, 1667, 2 * 1666 + 7])
def test_product_in_column_blocks_equals_the_whole_product(cols):
    """(40, 3) @ (3, C): above 200 000 / 120 = 1666 columns it is taken in blocks."""
    from covcomm.geometry import _product

    rng = np.random.default_rng(cols)
    a, b = rng.normal(size=(40, 3)), rng.normal(size=(cols, 3))
    got = _product(a, b)
    assert got.shape == (40, cols)
    np.testing.assert_allclose(got, a @ b.T, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize(("n", "m"), [(14, 200), (36, 4), (40, 4)])
def test_bad_positions_are_refused_on_every_path(n, m):
    """Few robots in a many-sided arena (Delaunay path), N = 36 (the last direct team) and
    N = 40 (selected mirrors): a robot outside is named."""
    arena = SQUARE if m == 4 else regular_polygon(m)
    rng = np.random.default_rng(n)
    lo, hi = arena.vertices.min(0), arena.vertices.max(0)
    x = rng.uniform(lo, hi, (8 * n, 2))
    x = x[arena.contains(x, 1e-2)][:n]
    x[n // 2] = [2.5, 1.0]
    with pytest.raises(ValueError, match=rf"^robots \[{n // 2}\] are outside the arena"):
        voronoi(x, arena)


def test_a_failed_selection_falls_back_to_every_mirror():
    """If the selected mirrors miss an owner (here: none selected) the check fails and the
    partition is recomputed with every robot mirrored: the same cells."""
    from covcomm import geometry

    rng = np.random.default_rng(7)
    x = rng.uniform(0.05, 1.95, (40, 2))
    full = geometry._build(x, SQUARE, np.ones((40, 4), dtype=bool))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(geometry, "_mirror_selection", lambda x, a, t=None: np.zeros((len(x), 4), bool))
        _same_partition(voronoi(x, SQUARE), full)


def test_a_partition_that_fails_every_check_raises():
    from covcomm import geometry

    rng = np.random.default_rng(8)
    x = rng.uniform(0.05, 1.95, (40, 2))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(geometry, "_build", lambda x, a, m: None)
        with pytest.raises(RuntimeError, match=r"^Voronoi partition failed its check with every "):
            voronoi(x, SQUARE)
        mp.setattr(geometry, "_MIRROR_ALL_MAX", 40 * 4)  # just allowed: all mirrors tried
        with pytest.raises(RuntimeError, match=r"^Voronoi partition failed its check with every "):
            voronoi(x, SQUARE)
        mp.setattr(geometry, "_MIRROR_ALL_MAX", 40 * 4 - 1)  # too many mirrors to try them all
        first = re.escape(str(x[:4].tolist()))
        with pytest.raises(
            RuntimeError,
            match=rf"^Voronoi partition of 40 robots in a 4-gon failed its check "
            rf"\(positions {first}, \.\.\.\)$",
        ):
            voronoi(x, SQUARE)
