"""Physics-step monitors: separations, body gaps, speeds and contact classification.

Everything here is vectorised numpy on arrays a world extracts from its state once per physics
step; nothing imports MuJoCo, so the kinematic world can reuse :class:`IntervalMonitor` too.

- :class:`IntervalMonitor` keeps the extrema of one control interval: the largest point and
  chassis speed per robot, the smallest distance between controlled points, and the smallest
  chassis–chassis, chassis–wall and chassis–mast clearance (chassis and masts are discs; walls
  are the arena's edge lines). Small teams compare every pair at every physics step; larger ones
  only the pairs that can hold the interval's minimum, found with k-d trees
  (:mod:`covcomm.proximity`) and kept as neighbour lists (Verlet lists: every pair within the
  needed radius plus a skin, reused while no robot has moved far enough from where the list was
  made for an unlisted pair to come closer): O(N log N) when a list is made, O(N) when it is
  reused, the same minima bit for bit.
- :class:`ContactClassifier` turns a physics engine's contact list (pairs of geom ids with
  penetration depths) into :class:`~covcomm.sim.world.ContactEvent` objects, keeping only
  robot–robot, robot–wall and robot–AP pairs (wheel/caster–floor contacts are normal).
"""

from __future__ import annotations

import enum
from collections.abc import Callable

import numpy as np

from covcomm import proximity
from covcomm.sim.world import ContactEvent, ContactKind

__all__ = [
    "ContactClassifier",
    "GeomRole",
    "IntervalMonitor",
    "ap_clearance",
    "min_pair_distance",
    "wall_clearance",
]


_MATMUL_MAX_ROBOTS = 48
#: Above this many robots the pairs come from k-d trees (measured crossover of an interval of
#: 6 states, scaled paper family: N = 40 every pair 0.18 ms vs trees 0.33, N = 48 0.51 vs 0.28,
#: N = 100 4.5 vs 0.72).
_ALL_PAIRS_MAX = 44
#: Robot–mast tables (robots × masts) up to this many entries are compared whole.
_DENSE_AP_MAX = 4096
#: Skin of the candidate lists, in chassis radii: pairs are listed out to the radius the
#: interval needs plus the skin, and the list serves the following intervals until the robots
#: have moved far enough for an unlisted pair to matter (half the skin, for robot pairs).
_SKIN_BODY_RADII = 4.0


def min_pair_distance(points: np.ndarray) -> float:
    """Smallest distance between two of the points, m (``inf`` for fewer than two).

    Parameters
    ----------
    points : (N, 2) array, m

    Examples
    --------
    >>> min_pair_distance(np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]]))
    1.0
    """
    x = np.asarray(points, dtype=float)
    n = x.shape[0]
    if n < 2:
        return float("inf")
    if n <= _ALL_PAIRS_MAX or not np.isfinite(x).all():
        i, j = np.triu_indices(n, 1)
    else:  # the pairs within the nearest pair's distance (the same minimum)
        t = proximity.tree(x)
        d_nn, _ = t.query(x, k=2)
        i, j = proximity.pairs_within_self(x, float(d_nn[:, 1].min()), tree_x=t)
    d = x[i] - x[j]
    return float(np.sqrt(np.einsum("ij,ij->i", d, d).min()))


def wall_clearance(
    centres: np.ndarray, normals: np.ndarray, offsets: np.ndarray, radius_m: float
) -> np.ndarray:
    """Clearance of each disc to the nearest edge line of a convex polygon, (N,) m.

    For a point inside the polygon ``{x : nₖ·x ≤ bₖ}`` the distance to the boundary is
    ``minₖ (bₖ − nₖ·x)``; the clearance subtracts the disc radius (negative = through a wall).

    Parameters
    ----------
    centres : (N, 2) array, m
    normals : (M, 2) array
        Outward unit normals ``nₖ`` of the edges.
    offsets : (M,) array, m
        ``bₖ = nₖ·vₖ``.
    radius_m : float
        Disc radius, m.

    Examples
    --------
    >>> n = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
    >>> wall_clearance(np.array([[0.5, 1.0]]), n, np.array([0.0, 2.0, 2.0, 0.0]), 0.1).tolist()
    [0.4]
    """
    return (offsets[None, :] - centres @ normals.T).min(axis=1) - radius_m


def ap_clearance(
    centres: np.ndarray, access_points: np.ndarray, radius_m: float, ap_radius_m: float
) -> np.ndarray:
    """Clearance of each disc to the nearest AP mast, (N,) m (``inf`` without APs).

    Parameters
    ----------
    centres : (N, 2) array, m
    access_points : (K, 2) array, m
    radius_m, ap_radius_m : float, m
        Disc and mast radii.
    """
    if access_points.shape[0] == 0:
        return np.full(centres.shape[0], np.inf)
    d = centres[:, None, :] - access_points[None, :, :]
    return np.sqrt(np.einsum("nkj,nkj->nk", d, d).min(axis=1)) - (radius_m + ap_radius_m)


class IntervalMonitor:
    """Extrema over the physics steps of one control interval.

    Parameters
    ----------
    n_robots : int
        N.
    body_radius_m : float, m
        Chassis radius.
    wall_normals : (M, 2) array
        Outward unit normals of the arena edges.
    wall_offsets : (M,) array, m
        Edge offsets ``nₖ·vₖ``.
    access_points : (K, 2) array, m
        Mast centres (K may be 0).
    access_point_radius_m : float, m
        Mast radius.

    Examples
    --------
    >>> mon = IntervalMonitor(2, body_radius_m=0.1, wall_normals=np.array([[1.0, 0.0]]),
    ...                       wall_offsets=np.array([1.0]), access_points=np.zeros((0, 2)),
    ...                       access_point_radius_m=0.03)
    >>> mon.begin()
    >>> x = np.array([[[0.0, 0.0], [0.5, 0.0]]])  # one physics step
    >>> v = np.array([[0.1, 0.2]])
    >>> mon.observe_many(x, x, v, v)
    >>> round(mon.min_point_separation_m, 12), round(mon.min_robot_gap_m, 12)
    (0.5, 0.3)
    >>> round(mon.min_wall_gap_m, 12)
    0.4
    """

    def __init__(
        self,
        n_robots: int,
        *,
        body_radius_m: float,
        wall_normals: np.ndarray,
        wall_offsets: np.ndarray,
        access_points: np.ndarray,
        access_point_radius_m: float,
    ) -> None:
        if int(n_robots) < 1:
            raise ValueError(f"n_robots={n_robots} must be >= 1")
        self.n_robots = n = int(n_robots)
        self.body_radius_m = float(body_radius_m)
        self._normals_t = np.ascontiguousarray(np.asarray(wall_normals, dtype=float).T)
        self._offsets = np.asarray(wall_offsets, dtype=float)
        if self._normals_t.shape != (2, self._offsets.shape[0]):
            raise ValueError(
                f"wall_normals must be (M, 2) and wall_offsets (M,), got "
                f"{np.shape(wall_normals)} and {self._offsets.shape}"
            )
        self._aps = np.asarray(access_points, dtype=float).reshape(-1, 2)
        self._ap_reach = self.body_radius_m + float(access_point_radius_m)
        # Pair differences as one small matmul (exact: entries are 0 and ±1); for more robots
        # the (P, N) matrix outgrows the gather, and for many the pairs come from k-d trees.
        self._incidence: np.ndarray | None = None
        self._pairs: tuple[np.ndarray, np.ndarray] | None = None
        if n <= _ALL_PAIRS_MAX:
            i, j = self._pairs = np.triu_indices(n, 1)
            if n <= _MATMUL_MAX_ROBOTS:
                self._incidence = np.zeros((i.size, n))
                self._incidence[np.arange(i.size), i] = 1.0
                self._incidence[np.arange(i.size), j] = -1.0
        self._ap_tree = (
            proximity.tree(self._aps) if n * self._aps.shape[0] > _DENSE_AP_MAX else None
        )
        skin = _SKIN_BODY_RADII * self.body_radius_m
        self._list_points = _VerletList(skin, reach=2.0)
        self._list_centres = _VerletList(skin, reach=2.0)
        self._list_ap = _VerletList(skin, reach=1.0)
        # The closest pairs of the last interval (k-d tree paths): they bound the next minima.
        self._hint_points: tuple[int, int] | None = None
        self._hint_centres: tuple[int, int] | None = None
        self._hint_ap: tuple[int, int] | None = None
        self._two_r = 2.0 * self.body_radius_m
        self.max_point_speed = np.zeros(n)
        self.max_body_speed = np.zeros(n)
        self.begin()

    def begin(self) -> None:
        """Start a new interval."""
        self.max_point_speed[:] = 0.0
        self.max_body_speed[:] = 0.0
        self._min_sep2 = np.inf
        self._min_cc2 = np.inf
        self._min_wall = np.inf
        self._min_ap2 = np.inf

    def observe_many(
        self,
        points: np.ndarray,
        centres: np.ndarray,
        point_speed: np.ndarray,
        body_speed: np.ndarray,
    ) -> None:
        """Fold in S physics steps at once (the extrema over all of them).

        Parameters
        ----------
        points : (S, N, 2) array, m
            Controlled points at each step.
        centres : (S, N, 2) array, m
            Chassis centres.
        point_speed, body_speed : (S, N) arrays, m/s
        """
        if points.shape[0] == 0:
            return
        np.maximum(self.max_point_speed, point_speed.max(axis=0), out=self.max_point_speed)
        np.maximum(self.max_body_speed, body_speed.max(axis=0), out=self.max_body_speed)
        finite = self._pairs is not None and self._ap_tree is None
        finite = finite or bool(np.isfinite(points).all() and np.isfinite(centres).all())
        if self.n_robots > 1:
            if self._pairs is None and finite:
                sep2, self._hint_points = _min_pair_distance2(
                    points, self._hint_points, self._list_points
                )
                cc2, self._hint_centres = _min_pair_distance2(
                    centres, self._hint_centres, self._list_centres
                )
            else:
                s = np.concatenate([points, centres], axis=2)
                if self._incidence is not None:
                    d = self._incidence @ s
                else:
                    i, j = np.triu_indices(self.n_robots, 1) if self._pairs is None else self._pairs
                    d = s[:, i] - s[:, j]
                d *= d
                sep2 = (d[..., 0] + d[..., 1]).min()
                cc2 = (d[..., 2] + d[..., 3]).min()
            if sep2 < self._min_sep2:
                self._min_sep2 = sep2
            if cc2 < self._min_cc2:
                self._min_cc2 = cc2
        flat = centres.reshape(-1, 2)
        wall = (self._offsets - flat @ self._normals_t).min()
        if wall < self._min_wall:
            self._min_wall = wall
        if self._aps.shape[0]:
            if self._ap_tree is None or not finite:
                da = flat[:, None, :] - self._aps
            else:
                # A robot–mast distance of the last state (the previous interval's closest
                # pair, or the nearest pair) bounds the minimum; the list holds every pair
                # below it at any state of the interval.
                last = centres[-1]
                if self._hint_ap is None:
                    bound = proximity.nearest_distance(last, self._ap_tree)
                else:
                    a, k = self._hint_ap
                    bound = float(np.sqrt(((last[a] - self._aps[k]) ** 2).sum()))
                rob, mast = self._list_ap.pairs(
                    centres,
                    bound,
                    lambda x, r: proximity.pairs_within(x, self._aps, r, tree_b=self._ap_tree),
                )
                da = centres[:, rob] - self._aps[mast]
            da *= da
            d2 = da[..., 0] + da[..., 1]
            ap2 = d2.min()
            if self._ap_tree is not None and finite:
                c = int(d2.argmin()) % rob.size
                self._hint_ap = (int(rob[c]), int(mast[c]))
            if ap2 < self._min_ap2:
                self._min_ap2 = ap2

    @property
    def min_point_separation_m(self) -> float:
        """Smallest distance between controlled points so far, m."""
        return float(np.sqrt(self._min_sep2))

    @property
    def min_robot_gap_m(self) -> float:
        """Smallest chassis–chassis clearance so far, m."""
        return float(np.sqrt(self._min_cc2) - self._two_r)

    @property
    def min_wall_gap_m(self) -> float:
        """Smallest chassis–wall clearance so far, m."""
        return float(self._min_wall - self.body_radius_m)

    @property
    def min_ap_gap_m(self) -> float:
        """Smallest chassis–mast clearance so far, m."""
        return float(np.sqrt(self._min_ap2) - self._ap_reach)


def _max_move(x: np.ndarray, ref: np.ndarray) -> float:
    """Largest distance of any point of (S, N, 2) ``x`` from where it is in (N, 2) ``ref``, m."""
    d = x - ref
    d *= d
    return float(np.sqrt((d[..., 0] + d[..., 1]).max()))


class _VerletList:
    """Candidate pairs for a smallest distance, kept while the robots move little (a Verlet
    list).

    The list holds every pair within ``radius`` of each other in a reference state; when the
    robots have since moved at most ``D`` from it, every pair within ``bound`` of each other in
    any later state is listed as long as ``bound + reach · D ≤ radius`` (triangle inequality;
    ``reach`` 2 for robot pairs, whose both ends move, 1 for robot–mast pairs: the masts do
    not). A new list is made from the interval's last state out to the needed radius plus
    ``skin_m`` only when that fails.
    """

    def __init__(self, skin_m: float, *, reach: float) -> None:
        self._skin = float(skin_m)
        self._reach = float(reach)
        self._ref: np.ndarray | None = None
        self._radius = -np.inf
        self._pairs: tuple[np.ndarray, np.ndarray] = (np.zeros(0, np.intp), np.zeros(0, np.intp))
        self.builds = 0

    def pairs(
        self,
        x: np.ndarray,
        bound: float,
        build: Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray]],
    ) -> tuple[np.ndarray, np.ndarray]:
        """Index pairs holding every pair within ``bound`` in some row s of (S, N, 2) ``x`` (a
        superset); ``build(last, radius)`` lists the pairs within ``radius`` in the last state
        (:func:`covcomm.proximity.pairs_within_self` or :func:`~covcomm.proximity.pairs_within`)."""
        if self._ref is not None and bound + self._reach * _max_move(x, self._ref) <= self._radius:
            return self._pairs
        last = x[-1]
        self._radius = bound + self._reach * _max_move(x, last) + self._skin
        self._pairs = build(last, self._radius)
        self._ref = last.copy()
        self.builds += 1
        return self._pairs


def _min_pair_distance2(
    x: np.ndarray, hint: tuple[int, int] | None, pair_list: _VerletList
) -> tuple[float, tuple[int, int]]:
    """min over rows s and pairs i < j of ‖x_si − x_sj‖² for (S, N, 2) ``x``, and the pair.

    Any pair's distance in the last row bounds the minimum (``hint``, the pair of the previous
    interval: robots move little; without one, the last row's nearest pair from its k-d tree);
    ``pair_list`` gives the pairs that can be below the bound anywhere. Only those pairs are
    compared: the same number as over every pair (the same arithmetic on a superset of the
    pairs that can hold it).
    """
    last = x[-1]
    t = None
    if hint is None:
        t = proximity.tree(last)
        d_nn, _ = t.query(last, k=2)
        bound = float(d_nn[:, 1].min())
    else:
        bound = float(np.sqrt(((last[hint[0]] - last[hint[1]]) ** 2).sum()))
    i, j = pair_list.pairs(x, bound, lambda y, r: proximity.pairs_within_self(y, r, tree_x=t))
    d = x[:, i] - x[:, j]
    d *= d
    d2 = d[..., 0] + d[..., 1]
    best = int(d2.argmin())
    c = best % i.size
    return d2.flat[best], (int(i[c]), int(j[c]))


class GeomRole(enum.IntEnum):
    """What a collision geom is, for contact classification."""

    IGNORED = 0
    CHASSIS = 1
    WALL = 2
    ACCESS_POINT = 3


_KIND_OF_OTHER = {
    GeomRole.CHASSIS: ContactKind.ROBOT_ROBOT,
    GeomRole.WALL: ContactKind.ROBOT_WALL,
    GeomRole.ACCESS_POINT: ContactKind.ROBOT_AP,
}
_OTHER_NAME = {GeomRole.CHASSIS: "robot", GeomRole.WALL: "wall", GeomRole.ACCESS_POINT: "ap"}


class ContactClassifier:
    """Select and label robot–robot, robot–wall and robot–AP contacts.

    Parameters
    ----------
    geom_role : (G,) int array
        :class:`GeomRole` of every geom of the model.
    geom_owner : (G,) int array
        Robot, wall or AP index of each geom (ignored for ``IGNORED`` geoms).

    Examples
    --------
    Geoms: 0 floor, 1 and 2 two chassis, 3 a wall.

    >>> clf = ContactClassifier(geom_role=np.array([0, 1, 1, 2]),
    ...                         geom_owner=np.array([0, 0, 1, 0]))
    >>> ev = clf(np.array([[0, 1], [3, 2], [1, 2]]), np.array([-1e-4, -2e-3, -1e-3]),
    ...          np.zeros((3, 3)), time_s=0.5, duration_s=0.002)
    >>> [(str(e.kind), e.robot, e.other, e.penetration_m) for e in ev]
    [('robot_wall', 1, 'wall0', 0.002), ('robot_robot', 0, 'robot1', 0.001)]
    """

    def __init__(self, *, geom_role: np.ndarray, geom_owner: np.ndarray) -> None:
        role = np.asarray(geom_role, dtype=np.int64)
        owner = np.asarray(geom_owner, dtype=np.int64)
        if role.shape != owner.shape or role.ndim != 1:
            raise ValueError(
                f"geom_role and geom_owner must be (G,), got {role.shape} and {owner.shape}"
            )
        self._role = role
        self._owner = owner
        self._chassis = role == GeomRole.CHASSIS
        # interesting[a, b]: a contact between roles a and b is reported.
        self._interesting = np.zeros((len(GeomRole), len(GeomRole)), dtype=bool)
        for other in (GeomRole.CHASSIS, GeomRole.WALL, GeomRole.ACCESS_POINT):
            self._interesting[GeomRole.CHASSIS, other] = True
            self._interesting[other, GeomRole.CHASSIS] = True

    def any_candidate(self, geom_pairs: np.ndarray) -> bool:
        """Whether a contact might be reported: a chassis takes part (cheaper than `select`).

        Parameters
        ----------
        geom_pairs : (C, 2) int array
            Geom ids of each contact.
        """
        return bool(np.count_nonzero(self._chassis[geom_pairs]))

    def select(self, geom_pairs: np.ndarray) -> np.ndarray:
        """Indices of the contacts to report, (C',) int.

        Parameters
        ----------
        geom_pairs : (C, 2) int array
            Geom ids of each contact.
        """
        r = self._role[geom_pairs]
        return np.flatnonzero(self._interesting[r[:, 0], r[:, 1]])

    def __call__(
        self,
        geom_pairs: np.ndarray,
        dist: np.ndarray,
        positions: np.ndarray,
        *,
        time_s: float,
        duration_s: float,
    ) -> list[ContactEvent]:
        """Events for the reported contacts, the deepest point of each pair.

        Parameters
        ----------
        geom_pairs : (C, 2) int array
            Geom ids of each contact.
        dist : (C,) array, m
            Signed distance (negative = penetration).
        positions : (C, 3) array, m
            Contact points.
        time_s : float, s
            Time of the state.
        duration_s : float, s
            Time each event stands for.
        """
        hits = self.select(geom_pairs)
        if hits.size == 0:
            return []
        best: dict[tuple[ContactKind, int, str], tuple[float, int, int]] = {}
        for c in hits.tolist():
            g0, g1 = int(geom_pairs[c, 0]), int(geom_pairs[c, 1])
            r0, r1 = GeomRole(self._role[g0]), GeomRole(self._role[g1])
            if r0 != GeomRole.CHASSIS or (
                r1 == GeomRole.CHASSIS and self._owner[g1] < self._owner[g0]
            ):
                g0, g1, r0, r1 = g1, g0, r1, r0
            robot, other_index = int(self._owner[g0]), int(self._owner[g1])
            kind = _KIND_OF_OTHER[r1]
            key = (kind, robot, f"{_OTHER_NAME[r1]}{other_index}")
            depth = max(0.0, -float(dist[c]))
            if key not in best or depth > best[key][0]:
                best[key] = (depth, c, other_index)
        return [
            ContactEvent(
                time_s=float(time_s),
                kind=kind,
                robot=robot,
                other=other,
                other_index=other_index,
                position=(float(positions[c, 0]), float(positions[c, 1])),
                penetration_m=depth,
                duration_s=float(duration_s),
            )
            for (kind, robot, other), (depth, c, other_index) in best.items()
        ]
