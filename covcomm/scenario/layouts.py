"""Start layouts of the team (``robots.layout``): rings, a grid or a random cluster, each
feasible by construction.

Every layout places the controlled points

- inside the arena by the safety margin ρ (``motion.safety_margin_m``),
- outside every AP keep-out (``motion.ap_keepout_m``),
- pairwise at least ``robots.spacing_m`` apart (default 2.25 ρ, more than the 2ρ the safe
  cells need),

and **grows the team outward from the APs**, so that every robot is within radio range of an
AP or of a robot placed before it: ``grid`` takes the lattice points (spacing
``robots.spacing_m``, which must not exceed the channel's full-reliability range
``channel.inner_m``, so lattice neighbours link with R = 1) nearest to an AP first; ``random``
adds one robot at a time at a random distance in [spacing, inner_m] from a random node placed
before it (an AP or a robot), drawn from the named stream
``covcomm.seeding.rng(seed, "layout")``. Either way the team is a connected relay network
rooted at the APs, which is what the routing feasibility of the start (c_i ≥ 0 for some routes,
checked by :func:`covcomm.scenario.check_feasible_start` before a run) needs. ``rings`` is the
paper's start (SPEC §1): N/K robots on a ring of ``robots.ring_radius_m`` around each AP.

A request no layout can meet is refused in one line naming the constraint and how to fix it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from covcomm import seeding
from covcomm.scenario.values import _TOL, ScenarioError, _fmt

if TYPE_CHECKING:
    from covcomm.scenario.schema import Scenario

__all__ = ["LAYOUTS", "SPACING_PER_MARGIN", "grid_start", "layout_spacing_m", "random_start"]

#: The registered layouts.
LAYOUTS = ("rings", "grid", "random")
#: Default robots.spacing_m in units of ρ.
SPACING_PER_MARGIN = 2.25
#: Tries per robot of the random layout before it gives up.
_TRIES_PER_ROBOT = 400


def layout_spacing_m(scenario: Scenario) -> float:
    """robots.spacing_m, or its default 2.25 ρ."""
    s = scenario.robots.spacing_m
    return SPACING_PER_MARGIN * scenario.motion.safety_margin_m if s is None else s


def _check_spacing(scenario: Scenario, spacing: float) -> None:
    rho, inner = scenario.motion.safety_margin_m, scenario.channel.inner_m
    given = scenario.robots.spacing_m is not None
    what = "robots.spacing_m" if given else f"robots.spacing_m (default {SPACING_PER_MARGIN}ρ)"
    if spacing < 2 * rho * (1 - _TOL):
        raise ScenarioError(
            f"{what}={spacing:.4g} is less than 2*motion.safety_margin_m={_fmt(2 * rho)}: "
            "the robots would start closer than their safe cells allow",
            path="robots.spacing_m",
        )
    if spacing > inner * (1 + _TOL):
        raise ScenarioError(
            f"{what}={spacing:.4g} exceeds channel.inner_m={_fmt(inner)}: neighbours would not "
            "link reliably, so the start could not relay to the APs; lower robots.spacing_m "
            "(>= 2*motion.safety_margin_m) or raise channel.inner_m",
            path="robots.spacing_m",
        )


def _admissible(scenario: Scenario, points: np.ndarray, spacing: float) -> np.ndarray:
    """(P,) bool: inside the arena by ρ and outside every AP keep-out (with the spacing's
    slack beyond ρ kept as clearance, so jitter of up to that much stays valid)."""
    rho = scenario.motion.safety_margin_m
    slack = 0.5 * (spacing - 2 * rho)
    ok = scenario.arena().wall_distance(points) >= rho + slack
    ap = scenario.access_points()
    if ap.size:
        d, _ = cKDTree(ap).query(points)
        ok &= d >= scenario.motion.ap_keepout_m + slack
    return ok


def _too_few(scenario: Scenario, kind: str, placed: int, spacing: float, detail: str) -> None:
    n = scenario.robots.count
    raise ScenarioError(
        f"robots.layout={_fmt(kind)} fits only {placed} of robots.count={n} robots {detail} "
        f"(spacing {spacing:.4g} m, inside the arena by motion.safety_margin_m="
        f"{_fmt(scenario.motion.safety_margin_m)}, outside the AP keep-outs "
        f"motion.ap_keepout_m={_fmt(scenario.motion.ap_keepout_m)}); lower robots.count or "
        "robots.spacing_m, enlarge arena.vertices, or add access_points.positions",
        path="robots.count",
    )


def grid_start(scenario: Scenario) -> np.ndarray:
    """The N admissible points of a square lattice nearest to an AP, (N, 2) m.

    The lattice (spacing ``robots.spacing_m``) is anchored at the first AP; points are taken in
    order of their distance to the nearest AP (ties: lower y, then lower x), and only points
    linked (within spacing · √2) to an AP keep-out ring or to a point already taken join, so
    the team is one relay network rooted at the APs.
    """
    spacing = layout_spacing_m(scenario)
    _check_spacing(scenario, spacing)
    n = scenario.robots.count
    v = np.array(scenario.arena.vertices, dtype=float)
    ap = scenario.access_points()
    anchor = ap[0]
    lo = np.floor((v.min(0) - anchor) / spacing).astype(int)
    hi = np.ceil((v.max(0) - anchor) / spacing).astype(int)
    if (hi - lo + 1).prod() > 50 * (n + 100) + 10**6:
        _too_few(scenario, "grid", 0, spacing, "(the lattice would be too fine for the arena)")
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    pts = anchor + spacing * np.column_stack([gx.ravel(), gy.ravel()])
    pts = pts[_admissible(scenario, pts, spacing)]
    d_ap, _ = cKDTree(ap).query(pts)
    order = np.lexsort((pts[:, 0], pts[:, 1], np.round(d_ap, 9)))
    pts, d_ap = pts[order], d_ap[order]
    # Grow: a point joins once it is within reach of an AP or of a point taken before it.
    reach = spacing * math.sqrt(2) * (1 + 1e-9)
    first_ring = d_ap <= scenario.motion.ap_keepout_m + reach
    taken = np.zeros(pts.shape[0], dtype=bool)
    tree = cKDTree(pts)
    frontier = list(np.flatnonzero(first_ring))
    chosen: list[int] = []
    import heapq

    heap = [(round(float(d_ap[i]), 9), int(i)) for i in frontier]
    heapq.heapify(heap)
    for _, i in heap:
        taken[i] = True
    while heap and len(chosen) < n:
        _, i = heapq.heappop(heap)
        chosen.append(i)
        for j in tree.query_ball_point(pts[i], reach):
            if not taken[j]:
                taken[j] = True
                heapq.heappush(heap, (round(float(d_ap[j]), 9), int(j)))
    if len(chosen) < n:
        _too_few(scenario, "grid", len(chosen), spacing, "on the lattice grown from the APs")
    return pts[np.array(chosen)]


def random_start(scenario: Scenario) -> np.ndarray:
    """N points grown at random from the APs (module docstring), (N, 2) m, seeded by ``seed``
    (stream ``"layout"``)."""
    spacing = layout_spacing_m(scenario)
    _check_spacing(scenario, spacing)
    n = scenario.robots.count
    rng = seeding.rng(scenario.seed, "layout")
    ap = scenario.access_points()
    keep = scenario.motion.ap_keepout_m
    slack = 0.5 * (spacing - 2 * scenario.motion.safety_margin_m)
    r_lo = max(spacing, keep + slack)
    r_hi = max(scenario.channel.inner_m, r_lo)
    nodes = [p for p in ap]  # grow from the APs and every robot placed
    placed: list[np.ndarray] = []
    tries = 0
    limit = _TRIES_PER_ROBOT * n
    while len(placed) < n and tries < limit:
        batch = 64
        tries += batch
        parent = np.array(nodes)[rng.integers(len(nodes), size=batch)]
        radius = rng.uniform(r_lo, r_hi, size=batch)
        angle = rng.uniform(0.0, 2.0 * np.pi, size=batch)
        cand = parent + radius[:, None] * np.column_stack([np.cos(angle), np.sin(angle)])
        ok = _admissible(scenario, cand, spacing)
        for c in cand[ok]:
            if placed:
                d = np.min(np.linalg.norm(np.array(placed) - c, axis=1))
                if d < spacing:
                    continue
            placed.append(c)
            nodes.append(c)
            if len(placed) == n:
                break
    if len(placed) < n:
        _too_few(
            scenario, "random", len(placed), spacing,
            f"in {limit} random draws grown from the APs (seed={scenario.seed})",
        )  # fmt: skip
    return np.array(placed)
