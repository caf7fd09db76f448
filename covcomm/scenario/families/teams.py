"""``teams``: larger teams, 20–60 robots and one AP per about 7, in a square arena whose area
grows with N (the paper's 4 m² per 14 robots), over a random Gaussian mixture with the paper's
∫φ per robot; the start is the grid layout grown from the APs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from covcomm.scenario.families import register
from covcomm.scenario.families.build import (
    PAPER_AREA_PER_ROBOT_M2,
    feasible_draw,
    lattice_points,
    random_mixture,
    square,
)
from covcomm.scenario.schema import Scenario

__all__ = ["TeamsFamily", "draw"]


@dataclass(frozen=True, kw_only=True)
class TeamsFamily:
    """Parameters of the ``teams`` family.

    Attributes
    ----------
    robots : (int, int)
        Range of N, inclusive. Default (20, 60).
    robots_per_ap : float
        K = round(N / this), at least 1. Default 7.
    components : (int, int)
        Range of the mixture's component count. Default (2, 4).
    layout : str
        robots.layout of the start ("grid" or "random"). Default "grid".
    speed_mps : float, m/s
        α (σ = α Δt). Default 0.5.
    """

    robots: tuple[int, int] = (20, 60)
    robots_per_ap: float = 7.0
    components: tuple[int, int] = (2, 4)
    layout: str = "grid"
    speed_mps: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = self.robots
        if not 1 <= lo <= hi:
            raise ValueError(f"robots={list(self.robots)} must be 1 <= low <= high")
        if not self.robots_per_ap > 0:
            raise ValueError(f"robots_per_ap={self.robots_per_ap} must be > 0")
        if self.layout not in ("grid", "random"):
            raise ValueError(f"layout={self.layout!r} must be grid or random")


def team_data(
    rng: np.random.Generator,
    n: int,
    k: int,
    vertices: np.ndarray,
    components: tuple[int, int],
    layout: str,
    speed_mps: float,
) -> dict[str, Any]:
    """The overrides of a drawn team: arena, mixture, K APs spread over it, start layout."""
    aps = lattice_points(vertices, k, inset_m=0.3)
    aps = aps + rng.uniform(-0.05, 0.05, size=aps.shape)  # no two draws alike
    return {
        "arena": {"vertices": np.asarray(vertices).round(6).tolist()},
        "density": random_mixture(rng, np.asarray(vertices), n, components),
        "access_points": {"positions": aps.round(6).tolist()},
        "robots": {"count": n, "layout": layout},
        "motion": {"speed_mps": speed_mps},
        "run": {"duration_s": 30.0},
    }


#: The family's parameters when none are given.
_DEFAULTS = TeamsFamily()


@register("teams", description="20-60 robots, one AP per about 7, area and ∫φ scaled with N",
          params=TeamsFamily)  # fmt: skip
def draw(seed: int, params: TeamsFamily = _DEFAULTS) -> Scenario:
    """One team of ``params.robots`` robots (module docstring)."""

    def build(rng: np.random.Generator) -> dict[str, Any]:
        n = int(rng.integers(params.robots[0], params.robots[1] + 1))
        k = max(1, round(n / params.robots_per_ap))
        vertices = np.array(square(n * PAPER_AREA_PER_ROBOT_M2))
        return team_data(rng, n, k, vertices, params.components, params.layout, params.speed_mps)

    return feasible_draw("teams", seed, build)
