"""What the families share: arenas scaled with the team, AP placement, random mixtures, and
the retry of a draw whose start is not routing-feasible."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from covcomm import seeding
from covcomm.density import GaussianMixture, phi_mass
from covcomm.scenario.checks import check_feasible_start
from covcomm.scenario.schema import Scenario, from_dict
from covcomm.scenario.values import ScenarioError

__all__ = [
    "PAPER_AREA_PER_ROBOT_M2",
    "PAPER_PHI_PER_ROBOT",
    "convex_polygon",
    "feasible_draw",
    "lattice_points",
    "random_mixture",
    "scenario_from",
]

#: The paper scenario: 4 m² for 14 robots, and ∫φ = 0.644 for 14 robots.
PAPER_AREA_PER_ROBOT_M2 = 4.0 / 14.0
PAPER_PHI_PER_ROBOT = 0.6443258628219063 / 14.0
#: Draws tried per seed before the family gives up (each from its own sub-stream).
MAX_ATTEMPTS = 20


def feasible_draw(
    family: str, seed: int, build: Callable[[np.random.Generator], dict[str, Any]]
) -> Scenario:
    """``from_dict(build(rng))`` for the first attempt whose scenario is valid and whose start
    is routing-feasible; attempt a draws from ``seeding.rng(seed, f"family:{family}:{a}")``."""
    last: ScenarioError | None = None
    for attempt in range(MAX_ATTEMPTS):
        rng = seeding.rng(seed, f"family:{family}:{attempt}")
        try:
            s = scenario_from(build(rng), name=f"{family}-{seed}", seed=seed)
            check_feasible_start(s)
            return s
        except ScenarioError as e:
            last = e
    raise ScenarioError(
        f"family {family!r}, seed={seed}: no valid scenario in {MAX_ATTEMPTS} draws; the "
        f"last: {last}",
        path="family",
    )


def scenario_from(data: dict[str, Any], *, name: str, seed: int) -> Scenario:
    """The scenario of nested overrides ``data`` (plain lists, TOML-ready)."""
    return from_dict({"name": name, "seed": seed, **data})


def square(area_m2: float) -> list[list[float]]:
    """A square [0, L]² of the given area, counter-clockwise."""
    side = math.sqrt(area_m2)
    return [[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]]


def convex_polygon(rng: np.random.Generator, n_vertices: int, area_m2: float) -> np.ndarray:
    """A random convex polygon of ``n_vertices`` and the given area, counter-clockwise, with
    its lower-left bounding-box corner at the origin: vertices at sorted random angles (no gap
    wider than 1.5 × even) on an ellipse of random aspect in [1, 1.6], so every one is a
    corner."""
    while True:
        gaps = rng.uniform(0.5, 1.5, size=n_vertices)
        angles = np.cumsum(gaps / gaps.sum() * 2.0 * np.pi) + rng.uniform(0, 2 * np.pi)
        aspect = rng.uniform(1.0, 1.6)
        p = np.column_stack([aspect * np.cos(angles), np.sin(angles)])
        x, y = p[:, 0], p[:, 1]
        a = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
        if a > 0:
            break
    p *= math.sqrt(area_m2 / a)
    return p - p.min(axis=0)


def lattice_points(vertices: np.ndarray, count: int, inset_m: float) -> np.ndarray:
    """``count`` points spread over a convex polygon: the centres of a k-means-like
    relaxation (20 Lloyd iterations on a fine sample, deterministic), kept ``inset_m`` inside
    the walls."""
    lo, hi = vertices.min(0), vertices.max(0)
    g = np.linspace(0.0, 1.0, 60)
    q = lo + (hi - lo) * np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    edges = np.roll(vertices, -1, axis=0) - vertices
    normals = np.column_stack([edges[:, 1], -edges[:, 0]])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.einsum("ij,ij->i", normals, vertices)
    inside = (q @ normals.T - offsets <= -inset_m).all(axis=1)
    q = q[inside]
    centres = q[np.linspace(0, len(q) - 1, count).astype(int)]
    for _ in range(20):
        owner = np.argmin(((q[:, None] - centres[None]) ** 2).sum(-1), axis=1)
        centres = np.array([q[owner == k].mean(0) if (owner == k).any() else centres[k]
                            for k in range(count)])  # fmt: skip
    return centres


def random_mixture(
    rng: np.random.Generator, vertices: np.ndarray, n_robots: int, components: tuple[int, int]
) -> dict[str, Any]:
    """A random Gaussian mixture over the polygon ([density] keys): 2–4 components (the
    range given) with means in the bounding box, covariances of standard deviations 0.15–0.6 ×
    the arena's extent at a random orientation, weights in [0.5, 1.5]; ``scale`` makes
    ∫_A φ = N × the paper's ∫φ per robot."""
    m = int(rng.integers(components[0], components[1] + 1))
    lo, hi = vertices.min(0), vertices.max(0)
    extent = float((hi - lo).max())
    means = lo + (hi - lo) * rng.uniform(0.0, 1.0, size=(m, 2))
    covs = []
    for _ in range(m):
        sd = extent * rng.uniform(0.15, 0.6, size=2)
        t = rng.uniform(0, np.pi)
        r = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        covs.append((r @ np.diag(sd**2) @ r.T).round(12).tolist())
    weights = rng.uniform(0.5, 1.5, size=m).round(6).tolist()
    means_l = means.round(6).tolist()
    from covcomm.arena import Arena

    unit = GaussianMixture(weights, means_l, covs, normalized=False, scale=1.0)
    mass = phi_mass(Arena(np.asarray(vertices, dtype=float)), unit)
    return {
        "scale": float(n_robots * PAPER_PHI_PER_ROBOT / mass),
        "normalized": False,
        "weights": weights,
        "means": means_l,
        "covariances": covs,
    }
