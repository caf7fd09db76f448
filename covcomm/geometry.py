"""Voronoi cells clipped to the arena, their neighbours, and the ρ-shrunk safe cells F_i.

The partition (paper Definition 1) is computed from scipy's Qhull Delaunay triangulation of the
robots together with their mirror images across the arena's edge lines. For a convex arena this
is exact: the bisector of a robot and its own mirror is the edge line, and any other mirror is
farther than the robot it mirrors from every point of A, so the cells of the original robots in
the augmented diagram are exactly V_i ∩ A. Only robots near an edge need mirroring; the result
is checked (every cell bounded and inside A, areas summing to |A|) and recomputed with every
robot mirrored if the check fails. Unlike shapely 2.2's ``voronoi_polygons`` (which returns
overlapping cells there), this gives a correct partition for cocircular sites — the paper's ring
start, square grids.

For small teams (N ≤ ``_DIRECT_MAX`` = 36, in arenas with few enough edges that the candidates
below stay within ``_DIRECT_WORK_MAX`` checks: every team in a square, N = 14 up to 73 edges)
Qhull's set-up costs more than the whole partition, so the cells are found directly by
candidate-vertex enumeration: every vertex of V_i ∩ A is
equidistant from three robots (a circumcentre), or from two robots on an arena edge, or is an
arena corner; each candidate is kept iff no robot is nearer to it than the robots defining it
(and it lies in A), and each cell edge runs between the extreme kept vertices on its line. This
is the same exact characterisation the Delaunay path uses (empty circumcircles, mirrors giving
the edge points), with every cocircular candidate kept, so rings and grids need no special
case; zero-length edges (robots meeting at a point) are dropped as in the Delaunay path. The
result passes the same partition check (areas summing to |A|, ≥ 3 edges per cell) or the
Delaunay path is used instead.

For large teams only robots that can own a point of an arena edge are mirrored across it: a
robot i can be nearest to a point p of edge e only if ‖x_i − p_k‖ ≤ D(p_k) + Δ for a sample p_k
of e spaced Δ apart, D being the distance to the nearest robot (1-Lipschitz). Mirroring a
superset of the robots whose cells touch each edge is exact (the first exit point of the
segment from x_i to any point outside A across edge e lies on e and in V_i), so the Delaunay of
the robots and those mirrors is built once; the check still guards it. Its cost is
O((N + M) log(N + M)) for an M-gon: the mirrors are a few per edge, and the check that every
cell vertex lies in A finds each vertex's wedge of the arena by bisection instead of testing
all M edges.

Cells are kept as flat edge lists (one row per edge, oriented counter-clockwise around the
cell's robot, grouped by cell), which is all the coverage integrals and the safe-cell
halfspaces (eq. 19–21) need.

Timings: ``python benchmarks/bench_geometry.py`` (``docs/performance.md``).

Examples
--------
Two robots symmetric in the square split it into halves:

>>> from covcomm.arena import Arena
>>> t = voronoi(np.array([[0.5, 1.0], [1.5, 1.0]]), Arena.square(2.0))
>>> t.areas.round(12).tolist()
[2.0, 2.0]
>>> t.neighbour_pairs.tolist()
[[0, 1]]
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from covcomm.arena import Arena

__all__ = [
    "Tessellation",
    "SafeCells",
    "voronoi",
    "safe_cells",
    "safe_polygons",
    "check_positions",
]


@dataclass(frozen=True, eq=False)
class Tessellation:
    """Voronoi partition of a convex arena, as flat per-edge arrays grouped by cell.

    Attributes
    ----------
    positions : (N, 2) m
        The generators x_i.
    edge_cell : (E,) int
        Cell (robot) each edge belongs to; non-decreasing.
    edge_other : (E,) int
        The robot j on the other side (j >= 0), or ``-1 - k`` for arena edge k.
    edge_start, edge_end : (E, 2) m
        Edge end points, counter-clockwise around the cell's robot.
    cell_start : (N + 1,) int
        Edges of cell i are ``edge_start[cell_start[i]:cell_start[i + 1]]``.
    areas : (N,) m²
    """

    positions: np.ndarray
    edge_cell: np.ndarray
    edge_other: np.ndarray
    edge_start: np.ndarray
    edge_end: np.ndarray
    cell_start: np.ndarray
    areas: np.ndarray

    @property
    def n_robots(self) -> int:
        return int(self.positions.shape[0])

    @property
    def shared(self) -> np.ndarray:
        """(E,) bool, True on edges shared with another robot's cell."""
        return self.edge_other >= 0

    @property
    def neighbour_pairs(self) -> np.ndarray:
        """(P, 2) Voronoi (Delaunay) neighbour pairs i < j sharing an edge of positive length."""
        s = self.shared & (self.edge_cell < self.edge_other)
        return np.column_stack([self.edge_cell[s], self.edge_other[s]])

    def neighbours(self, i: int) -> np.ndarray:
        """Voronoi neighbours D_i of robot i, sorted."""
        sl = slice(self.cell_start[i], self.cell_start[i + 1])
        other = self.edge_other[sl]
        return np.sort(other[other >= 0])

    def polygon(self, i: int) -> np.ndarray:
        """Vertices of cell i, counter-clockwise, (V, 2) m."""
        sl = slice(self.cell_start[i], self.cell_start[i + 1])
        start = self.edge_start[sl]
        d = start - self.positions[i]
        return start[np.argsort(np.arctan2(d[:, 1], d[:, 0]))]

    def polygons(self) -> list[np.ndarray]:
        """All cells as counter-clockwise vertex arrays."""
        d = self.edge_start - self.positions[self.edge_cell]
        order = np.lexsort((np.arctan2(d[:, 1], d[:, 0]), self.edge_cell))
        return np.split(self.edge_start[order], self.cell_start[1:-1])


@dataclass(frozen=True, eq=False)
class SafeCells:
    """Halfspaces ``normal · q <= offset`` of F_i (eq. 20–21), one row per cell edge.

    Row e belongs to cell ``cell[e]``; ``cell_start`` as in :class:`Tessellation`. The normals
    are unit vectors pointing out of the cell, so ``offset - normal · q`` is the distance of q
    inside the shrunk edge.
    """

    normal: np.ndarray
    offset: np.ndarray
    cell: np.ndarray
    cell_start: np.ndarray

    def slack(self, points: np.ndarray) -> np.ndarray:
        """Smallest ``offset - normal · x_i`` per cell for (N, 2) points (≥ 0 inside F_i), m."""
        s = self.offset - np.einsum("ej,ej->e", self.normal, points[self.cell])
        return np.minimum.reduceat(s, self.cell_start[:-1])


def check_positions(positions: np.ndarray, arena: Arena) -> np.ndarray:
    """Validate robot positions: (N, 2), finite, strictly inside A, pairwise distinct.

    Returns the positions as a float array; raises ``ValueError`` naming offending robots.
    Robots closer than 1e-9 times the arena's extent count as coincident.
    """
    return _checked(positions, arena)[0]


def _checked(positions: np.ndarray, arena: Arena) -> tuple[np.ndarray, cKDTree]:
    """`check_positions`, and the k-d tree of the positions it built."""
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2 or x.shape[0] < 1:
        raise ValueError(f"positions must be (N>=1, 2), got shape {x.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
    if bad.size:
        raise ValueError(f"robots {bad.tolist()} have non-finite positions")
    outside = np.flatnonzero(arena.wall_distance(x) <= 0.0)
    if outside.size:
        raise ValueError(f"robots {outside.tolist()} are outside the arena: {x[outside].tolist()}")
    scale = _constants(arena).scale
    tree = cKDTree(x)
    pairs = tree.query_pairs(_COINCIDENT * scale, output_type="ndarray")
    if pairs.size:
        raise ValueError(f"robots coincide: pairs {pairs.tolist()}")
    return x, tree


#: Robots closer than this times the arena's extent are coincident.
_COINCIDENT = 1e-9
#: Teams up to this size are partitioned by candidate vertices, larger ones by Qhull
#: (measured crossover, ``benchmarks/bench_geometry.py``, random positions: N = 36 direct
#: 0.71 ms vs Qhull 0.90 ms, N = 40 1.02 vs 0.83; N = 14: 0.10 vs 0.48).
_DIRECT_MAX = 36
#: The direct path enumerates C(N,3) + C(N,2)·M + N·M candidates and checks each against all
#: N + M lines, so for many-sided arenas its cost grows with M²; it is used only while that
#: product is at most this (which keeps every team up to ``_DIRECT_MAX`` in a square on it).
#: Measured (``timeit`` of `_direct` vs `_build` on random and ring starts in regular
#: M-gons, busy 2-core VM): N = 14, M = 64 direct 1.4 ms vs 2.7 ms, M = 128 4.3 vs 2.2;
#: N = 24, M = 64 6.0 vs 2.1; N = 36, M = 16 2.8 vs 1.7. A 1000-vertex circle took 259 ms
#: per control step on the direct path, 10–19 ms on the Delaunay path.
_DIRECT_WORK_MAX = 700_000
#: The last-resort partition (every robot mirrored across every edge) is skipped above this
#: many mirrors; the selective mirroring it backs up is exact, so this only bounds the cost of
#: a failure.
_MIRROR_ALL_MAX = 2_000_000
#: Candidate vertices may be nearer another robot, or outside A, by this much (times the
#: arena's extent): cocircular candidates differ from each other by rounding only.
_CANDIDATE_TOL = 1e-11
#: Edges shorter than this times the arena's extent are dropped (robots meeting at a point).
_MIN_EDGE = 1e-10


@dataclass(frozen=True, eq=False)
class _ArenaConstants:
    arena: Arena
    scale: float
    area: float
    origin: np.ndarray  # local frame of the direct path: the arena's centroid
    corners: np.ndarray  # vertices in the local frame, (M, 2)
    offsets: np.ndarray  # edge offsets in the local frame, (M,)
    normals_c: np.ndarray  # edge normals as complex numbers, (M,)
    lines: np.ndarray  # (n_e, −b_e) in the local frame, (M, 3)
    wedge_angles: np.ndarray  # angles of the corners seen from the origin, ascending, (M,)
    wedge_first: int  # index of the corner with the smallest angle


_arena_cache: dict[int, _ArenaConstants] = {}


def _constants(arena: Arena) -> _ArenaConstants:
    c = _arena_cache.get(id(arena))
    if c is None or c.arena is not arena:
        if len(_arena_cache) > 32:
            _arena_cache.clear()
        v = arena.vertices
        origin = arena.centroid
        corner_angle = np.arctan2(*(v - origin).T[::-1])
        first = int(np.argmin(corner_angle))
        wedges = np.roll(corner_angle, -first)
        c = _arena_cache[id(arena)] = _ArenaConstants(
            arena=arena,
            scale=max(float(np.ptp(v, axis=0).max()), 1e-300),
            area=arena.area,
            origin=origin,
            corners=v - origin,
            offsets=arena.offsets - arena.normals @ origin,
            normals_c=arena.normals[:, 0] + 1j * arena.normals[:, 1],
            lines=np.column_stack([arena.normals, arena.normals @ origin - arena.offsets]),
            wedge_angles=wedges,
            wedge_first=first,
        )
    return c


def voronoi(positions: np.ndarray, arena: Arena) -> Tessellation:
    """Voronoi cells of ``positions`` clipped to the convex ``arena``.

    Parameters
    ----------
    positions : (N, 2) m
        Distinct points strictly inside the arena.
    arena : Arena

    Raises
    ------
    ValueError
        Robots outside the arena, coincident, or non-finite (named by index).
    """
    x = np.asarray(positions, dtype=float)
    m = arena.normals.shape[0]
    direct = x.ndim == 2 and _direct_work(x.shape[0], m) <= _DIRECT_WORK_MAX
    tree = None
    if x.ndim != 2 or x.shape[1] != 2 or not 1 <= x.shape[0] <= _DIRECT_MAX or not direct:
        x, tree = _checked(x, arena)
    n = x.shape[0]
    if n <= _DIRECT_MAX and direct:
        t = _direct(x, arena)
        if t is not None:
            return t
        x = check_positions(x, arena)  # raises if the direct path found bad positions
    else:
        t = _build(x, arena, _mirror_selection(x, arena, tree))
        if t is not None:
            return t
    if n * m > _MIRROR_ALL_MAX:
        raise RuntimeError(
            f"Voronoi partition of {n} robots in a {m}-gon failed its check "
            f"(positions {x[:4].tolist()}, ...)"
        )
    t = _build(x, arena, np.ones((n, m), dtype=bool))
    if t is None:
        raise RuntimeError(
            f"Voronoi partition failed its check with every robot mirrored; positions: {x.tolist()}"
        )
    return t


class _Candidates:
    """Index structures of the direct path for N robots and M arena edges (cached).

    Sites are the robots (0..N−1) and their mirrors across every edge line (N + e N + i).
    Every candidate vertex is the circumcentre of a site triple: three robots; robots i < j
    and the mirror of i across edge e (the point of edge line e equidistant from i and j); or
    robot i and its mirrors across the two edges meeting at a corner (the corner). ``entries``
    holds, per candidate, the (cell, line) pairs it is an end point of as ``cell·L + line``
    (lines 0..N−1 bisectors with robot j, N + e arena edge e; L = N + M), padded with −1.
    """

    def __init__(self, n: int, m: int) -> None:
        comb = itertools.combinations
        tri = np.array(list(comb(range(n), 3)), dtype=np.intp).reshape(-1, 3)
        pair = np.array(list(comb(range(n), 2)), dtype=np.intp).reshape(-1, 2)
        lines = n + m
        pad = np.full(tri.shape[0], -1)
        i, j, k = tri.T
        tri_ent = np.stack(
            [
                i * lines + j,
                i * lines + k,
                j * lines + i,
                j * lines + k,
                k * lines + i,
                k * lines + j,
            ],
            axis=1,
        )
        pi, pj = np.repeat(pair[:, 0], m), np.repeat(pair[:, 1], m)
        pe = np.tile(np.arange(m), pair.shape[0])
        pad = np.full(pi.size, -1)
        pair_ent = np.stack(
            [pi * lines + pj, pj * lines + pi, pi * lines + n + pe, pj * lines + n + pe, pad, pad],
            axis=1,
        )
        ci = np.repeat(np.arange(n), m)
        ce = np.tile(np.arange(m), n)  # corner e joins edges e − 1 and e
        cp = (ce - 1) % m
        pad = np.full(ci.size, -1)
        corner_ent = np.stack(
            [ci * lines + n + cp, ci * lines + n + ce, pad, pad, pad, pad], axis=1
        )
        self.a = np.concatenate([i, pi, ci])
        self.b = np.concatenate([j, pj, n + cp * n + ci])
        self.c = np.concatenate([k, n + pe * n + pi, n + ce * n + ci])
        entries = np.concatenate([tri_ent, pair_ent, corner_ent])
        # The entries without padding, flat, with the candidate each belongs to (in candidate
        # order, then slot order: the order the sort below breaks ties in).
        real = entries >= 0
        self.entry_candidate = np.nonzero(real)[0]
        ent = entries[real]
        # Small keys sort faster (numpy radix-sorts 16-bit integers).
        self.entry = ent.astype(np.int16 if n * lines < np.iinfo(np.int16).max else np.intp)
        # Per entry, a site whose offset from the cell's robot is a positive multiple of the
        # line's outward normal: robot j for bisector j, the robot's own mirror for edge e.
        cell, line = ent // lines, ent % lines
        self.entry_site = np.where(line < n, line, n + (line - n) * n + cell)
        self.entry_cell = cell
        self.ref_flat = self.a * self.a.size + np.arange(self.a.size)  # w[a_c, c] in (N, C)
        self.n_lines = lines


_candidate_cache: dict[tuple[int, int], _Candidates] = {}


def _direct(x: np.ndarray, arena: Arena) -> Tessellation | None:
    """Partition by candidate-vertex enumeration (module docstring); None if the positions
    are invalid (the caller then raises through `check_positions`) or the check fails.

    Points are complex numbers x + iy here, which halves the numpy calls.
    """
    n = x.shape[0]
    m = arena.normals.shape[0]
    const = _constants(arena)
    scale = const.scale
    cand = _candidate_cache.get((n, m))
    if cand is None:
        cand = _candidate_cache[(n, m)] = _Candidates(n, m)
    y = x - const.origin  # local frame: coordinates of the order of the arena's size
    zr = y.view(np.complex128)[:, 0]
    nrm = arena.normals
    wall = const.offsets[:, None] - nrm @ y.T  # (M, N) distances to the edge lines
    diff = zr[None, :] - zr[:, None]  # diff[i, j] = x_j − x_i
    dist = np.abs(diff)
    dist.flat[:: n + 1] = np.inf
    if not (wall.min() > 0.0 and dist.min() > _COINCIDENT * scale):
        return None  # NaN, outside, or coincident: let check_positions name them
    tol = _CANDIDATE_TOL * scale
    sites = np.concatenate([zr, (zr[None, :] + 2.0 * wall * const.normals_c[:, None]).ravel()])

    # Circumcentres, relative to the first site: u = (|b|² c − |c|² b) / (2i Im(b̄ c)).
    # Collinear triples give inf/NaN, which fail the checks below.
    sa = sites[cand.a]
    b = sites[cand.b] - sa
    c = sites[cand.c] - sa
    bc = b.conjugate()
    homog = np.empty((sa.size, 3))  # homogeneous (v_x, v_y, 1); v is written into it
    homog[:, 2] = 1.0
    v = homog[:, :2].view(np.complex128)[:, 0]
    lhs = np.empty((n + m, 3))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        np.add(
            sa, ((b * bc).real * c - (c * c.conjugate()).real * b) / (bc * c).imag * -0.5j, out=v
        )
        # Rows 0..N−1: ‖v − x_l‖² − ‖v‖² = ‖x_l‖² − 2 v·x_l (no robot may be nearer than the
        # defining one); rows N..N+M−1: n_e·v − b_e (v must lie in A).
        lhs[:n, :2] = -2.0 * y
        lhs[:n, 2] = (zr * zr.conjugate()).real
        lhs[n:] = const.lines
        w = _product(lhs, homog)
        near = w[:n].min(axis=0) + tol * scale >= w.ravel()[cand.ref_flat]
        inside = w[n:].max(axis=0) <= tol
    # The (cell, line) entries of the kept candidates.
    sel = (near & inside)[cand.entry_candidate].nonzero()[0]
    ent = cand.entry[sel]
    vert = v[cand.entry_candidate[sel]]
    # Offset of each line's outward normal; the line runs along i·n, counter-clockwise
    # around the cell, so Im(n̄ v) orders its vertices.
    normal = sites[cand.entry_site[sel]] - zr[cand.entry_cell[sel]]
    order = np.lexsort(((normal.conjugate() * vert).imag, ent))
    ent = ent[order]
    change = ent[1:] != ent[:-1]
    start = np.concatenate([[True], change])
    stop = np.concatenate([change, [True]])
    p0, p1 = vert[order[start]], vert[order[stop]]
    long = np.abs(p1 - p0) > _MIN_EDGE * scale
    p0, p1 = p0[long], p1[long]
    cell, line = np.divmod(ent[start][long].astype(np.intp), cand.n_lines)
    counts = np.bincount(cell, minlength=n)
    if counts.min() < 3:
        return None
    zc = zr[cell]
    areas = 0.5 * np.bincount(
        cell, weights=np.abs(((p0 - zc).conjugate() * (p1 - zc)).imag), minlength=n
    )
    if not abs(areas.sum() - const.area) <= 1e-9 * const.area:
        return None
    cell_start = np.zeros(n + 1, dtype=np.intp)
    np.cumsum(counts, out=cell_start[1:])
    return Tessellation(
        positions=x,
        edge_cell=cell,
        edge_other=np.where(line < n, line, n - 1 - line),
        edge_start=p0.view(np.float64).reshape(-1, 2) + const.origin,
        edge_end=p1.view(np.float64).reshape(-1, 2) + const.origin,
        cell_start=cell_start,
        areas=areas,
    )


#: Products are split so that rows × columns × inner dimension stays below this: OpenBLAS
#: multithreads larger ones, and on a busy 2-core machine a threaded (28 × 3) @ (3 × 4000)
#: product was measured to stall for 15 ms instead of taking 10 µs.
_BLAS_SINGLE = 200_000


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ bᵀ for (R, K) a and (C, K) b, in column blocks below `_BLAS_SINGLE`."""
    rows, inner = a.shape
    block = max(1, _BLAS_SINGLE // (rows * inner))
    if b.shape[0] <= block:
        return a @ b.T
    out = np.empty((rows, b.shape[0]))
    for k in range(0, b.shape[0], block):
        np.matmul(a, b[k : k + block].T, out=out[:, k : k + block])
    return out


def _direct_work(n: int, m: int) -> int:
    """Candidate checks of the direct path for N robots and M edges (see `_DIRECT_WORK_MAX`)."""
    return (n * (n - 1) * (n - 2) // 6 + n * (n - 1) // 2 * m + n * m) * (n + m)


def _edge_samples(arena: Arena, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points along the arena's edges spaced at most half the mean robot spacing apart: the
    samples (S, 2) m, their edge (S,) and their spacing (S,) m (cached per arena and N)."""
    key = (id(arena), n)
    hit = _sample_cache.get(key)
    if hit is not None and hit[0] is arena:
        return hit[1]
    m = arena.normals.shape[0]
    v = arena.vertices
    spacing = 0.5 * np.sqrt(arena.area / n)
    a, b = v, np.roll(v, -1, axis=0)
    length = np.hypot(*(b - a).T)
    count = np.maximum(2, np.ceil(length / spacing).astype(np.intp) + 1)
    edge = np.repeat(np.arange(m), count)
    first = np.repeat(np.cumsum(count) - count, count)
    t = (np.arange(edge.size) - first) / (count - 1)[edge]
    p = a[edge] + t[:, None] * (b - a)[edge]
    step = (length / (count - 1))[edge]
    if len(_sample_cache) > 32:
        _sample_cache.clear()
    _sample_cache[key] = (arena, (p, edge, step))
    return p, edge, step


_sample_cache: dict[tuple[int, int], tuple[Arena, tuple[np.ndarray, ...]]] = {}


def _mirror_selection(x: np.ndarray, arena: Arena, tree: cKDTree | None = None) -> np.ndarray:
    """(N, M) bool: robots that may own a point of each arena edge (module docstring).

    ``tree``: the k-d tree of ``x`` if one was built already.
    """
    n, m = x.shape[0], arena.normals.shape[0]
    tree = cKDTree(x) if tree is None else tree
    out = np.zeros((n, m), dtype=bool)
    p, edge, step = _edge_samples(arena, n)
    dist, _ = tree.query(p)
    hits = tree.query_ball_point(p, dist + step * (1.0 + 1e-9) + 1e-12 * _constants(arena).scale)
    lens = np.fromiter((len(h) for h in hits), dtype=np.intp, count=len(hits))
    rob = np.fromiter(itertools.chain.from_iterable(hits), dtype=np.intp, count=int(lens.sum()))
    out[rob, np.repeat(edge, lens)] = True
    return out


def _build(x: np.ndarray, arena: Arena, mirror: np.ndarray) -> Tessellation | None:
    """Tessellation from Delaunay of x and the selected mirrors; None if the check fails."""
    n = x.shape[0]
    rob, edge = np.nonzero(mirror)  # mirror robot rob[k] across arena edge edge[k]
    nrm, off = arena.normals[edge], arena.offsets[edge]
    mirrored = x[rob] - 2.0 * (np.einsum("ij,ij->i", x[rob], nrm) - off)[:, None] * nrm
    pts = np.concatenate([x, mirrored], axis=0)
    # Label of each site: robot index, or -1 - arena edge for the mirror of robot rob[k].
    owner = np.concatenate([np.arange(n), rob])
    label = np.concatenate([np.arange(n), -1 - edge])

    tri = Delaunay(pts)
    simp, nbr = tri.simplices, tri.neighbors
    a, b, c = pts[simp[:, 0]], pts[simp[:, 1]], pts[simp[:, 2]]
    cc = _circumcentres(a, b, c)

    # Each Delaunay edge (opposite local vertex k of triangle t) is the Voronoi ridge between
    # the circumcentres of t and its neighbour across that edge.
    t_idx = np.repeat(np.arange(simp.shape[0]), 3)
    k = np.tile(np.arange(3), simp.shape[0])
    p = simp[t_idx, (k + 1) % 3]
    q = simp[t_idx, (k + 2) % 3]
    t2 = nbr[t_idx, k]
    once = (t2 == -1) | (t_idx < t2)
    t_idx, p, q, t2 = t_idx[once], p[once], q[once], t2[once]
    touches = (p < n) | (q < n)
    if np.any(touches & (t2 == -1)):
        return None  # an original cell is unbounded: mirrors missing
    t_idx, p, q, t2 = t_idx[touches], p[touches], q[touches], t2[touches]
    v0, v1 = cc[t_idx], cc[t2]
    const = _constants(arena)
    scale = const.scale
    dv = v1 - v0
    keep = np.sqrt(dv[:, 0] * dv[:, 0] + dv[:, 1] * dv[:, 1]) > 1e-10 * scale
    p, q, v0, v1 = p[keep], q[keep], v0[keep], v1[keep]

    # One row per (ridge, original side).
    side_p, side_q = p < n, q < n
    cell = np.concatenate([p[side_p], q[side_q]])
    other_site = np.concatenate([q[side_p], p[side_q]])
    s0 = np.concatenate([v0[side_p], v0[side_q]])
    s1 = np.concatenate([v1[side_p], v1[side_q]])
    other = label[other_site]
    # A cell may only meet its own mirror; any other mirror means the cell leaves A.
    if np.any((other_site >= n) & (owner[other_site] != cell)):
        return None
    if np.any(_wedge_wall_distance(arena, np.concatenate([s0, s1])) < -1e-9 * scale):
        return None
    rel0, rel1 = s0 - x[cell], s1 - x[cell]
    cross = rel0[:, 0] * rel1[:, 1] - rel0[:, 1] * rel1[:, 0]
    flip = cross < 0
    s0[flip], s1[flip] = s1[flip].copy(), s0[flip].copy()
    order = np.argsort(cell, kind="stable")
    cell, other, s0, s1, cross = cell[order], other[order], s0[order], s1[order], cross[order]
    counts = np.bincount(cell, minlength=n)
    if np.any(counts < 3):
        return None
    cell_start = np.concatenate([[0], np.cumsum(counts)])
    areas = 0.5 * np.bincount(cell, weights=np.abs(cross), minlength=n)
    if not abs(float(areas.sum()) - const.area) <= 1e-9 * abs(const.area):
        return None
    return Tessellation(
        positions=x,
        edge_cell=cell,
        edge_other=other,
        edge_start=s0,
        edge_end=s1,
        cell_start=cell_start,
        areas=areas,
    )


def _wedge_wall_distance(arena: Arena, points: np.ndarray) -> np.ndarray:
    """Signed distance of (P, 2) points to the edge line of the arena's fan wedge (from its
    centroid) that holds each point: positive exactly inside A, and for a point outside at
    most its distance to A. O(P log M), where `Arena.wall_distance` is O(P M)."""
    const = _constants(arena)
    rel = points - const.origin
    angle = np.arctan2(rel[:, 1], rel[:, 0])
    k = (np.searchsorted(const.wedge_angles, angle, side="right") - 1 + const.wedge_first) % (
        const.corners.shape[0]
    )
    return const.offsets[k] - np.einsum("ij,ij->i", arena.normals[k], rel)


def _circumcentres(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Circumcentres of triangles (a, b, c), each (T, 2), computed relative to a."""
    ba, ca = b - a, c - a
    d = 2.0 * (ba[:, 0] * ca[:, 1] - ba[:, 1] * ca[:, 0])
    b2 = np.einsum("ij,ij->i", ba, ba)
    c2 = np.einsum("ij,ij->i", ca, ca)
    ux = (ca[:, 1] * b2 - ba[:, 1] * c2) / d
    uy = (ba[:, 0] * c2 - ca[:, 0] * b2) / d
    return a + np.column_stack([ux, uy])


def safe_cells(tess: Tessellation, arena: Arena, rho_m: float) -> SafeCells:
    """Halfspaces of F_i: each cell edge moved inward by ρ (eq. 19–21).

    Shared edges use the bisector of x_i and x_j (normal (x_j − x_i)/‖x_j − x_i‖), arena edges
    the arena's outward normal; both shifted by ``rho_m`` toward x_i. Two robots in their own
    F_i are therefore at least 2ρ apart, and at least ρ from every wall.
    """
    if not (np.isfinite(rho_m) and rho_m >= 0):
        raise ValueError(f"rho_m must be non-negative, got {rho_m}")
    x = tess.positions
    cell, other = tess.edge_cell, tess.edge_other
    shared = other >= 0
    xi = x[cell]
    d = x[np.where(shared, other, cell)] - xi  # x_j − x_i (zero on arena edges)
    dn = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])
    k = np.where(shared, 0, -1 - other)
    with np.errstate(divide="ignore", invalid="ignore"):
        normal = np.where(shared[:, None], d / dn[:, None], arena.normals[k])
    offset = np.where(
        shared,
        0.5 * dn + (normal[:, 0] * xi[:, 0] + normal[:, 1] * xi[:, 1]),
        arena.offsets[k],
    )
    offset -= rho_m
    return SafeCells(normal=normal, offset=offset, cell=cell, cell_start=tess.cell_start)


def safe_polygons(tess: Tessellation, rho_m: float) -> list[np.ndarray]:
    """Vertices of every F_i (eq. 20) for display, counter-clockwise: each cell's edge lines
    moved inward by ρ and intersected (`covcomm.halfspaces.halfspace_polygons`), which for a
    convex cell is exactly its inward offset. Cells that vanish give an empty (0, 2) array.

    (shapely's mitred negative buffer, used before, returns an empty polygon for some cells
    whose F_i is not empty, a cell with a short edge near a sharp corner among them.)
    """
    from covcomm.halfspaces import halfspace_polygons  # not in a Robotarium submission

    if not (np.isfinite(rho_m) and rho_m >= 0):
        raise ValueError(f"rho_m must be non-negative, got {rho_m}")
    d = tess.edge_end - tess.edge_start  # counter-clockwise: the outward normal is (d_y, −d_x)
    normal = np.column_stack([d[:, 1], -d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None]
    offset = np.einsum("ij,ij->i", normal, tess.edge_start) - rho_m
    return halfspace_polygons(normal, offset, tess.cell_start)
