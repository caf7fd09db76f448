"""``irregular``: random convex polygons of 5–8 vertices, 2–4 APs, 12–24 robots (area and
∫φ per robot as the paper's), a random Gaussian mixture; the grid start grown from the APs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from covcomm.scenario.families import register
from covcomm.scenario.families.build import PAPER_AREA_PER_ROBOT_M2, convex_polygon, feasible_draw
from covcomm.scenario.families.teams import team_data
from covcomm.scenario.schema import Scenario

__all__ = ["IrregularFamily", "draw"]


@dataclass(frozen=True, kw_only=True)
class IrregularFamily:
    """Parameters of the ``irregular`` family.

    Attributes
    ----------
    vertices : (int, int)
        Range of the polygon's vertex count. Default (5, 8).
    access_points : (int, int)
        Range of K. Default (2, 4).
    robots : (int, int)
        Range of N. Default (12, 24).
    layout : str
        robots.layout ("grid" or "random"). Default "grid".
    speed_mps : float, m/s
        α. Default 0.5.
    """

    vertices: tuple[int, int] = (5, 8)
    access_points: tuple[int, int] = (2, 4)
    robots: tuple[int, int] = (12, 24)
    layout: str = "grid"
    speed_mps: float = 0.5

    def __post_init__(self) -> None:
        for name in ("vertices", "access_points", "robots"):
            lo, hi = getattr(self, name)
            if not 1 <= lo <= hi:
                raise ValueError(f"{name}={list(getattr(self, name))} must be 1 <= low <= high")
        if self.vertices[0] < 3:
            raise ValueError(f"vertices={list(self.vertices)}: a polygon has at least 3")


#: The family's parameters when none are given.
_DEFAULTS = IrregularFamily()


@register("irregular", description="convex polygons of 5-8 vertices, 2-4 APs, 12-24 robots",
          params=IrregularFamily)  # fmt: skip
def draw(seed: int, params: IrregularFamily = _DEFAULTS) -> Scenario:
    """One polygonal arena (module docstring)."""

    def build(rng: np.random.Generator) -> dict[str, Any]:
        n = int(rng.integers(params.robots[0], params.robots[1] + 1))
        k = int(rng.integers(params.access_points[0], params.access_points[1] + 1))
        m = int(rng.integers(params.vertices[0], params.vertices[1] + 1))
        vertices = convex_polygon(rng, m, n * PAPER_AREA_PER_ROBOT_M2)
        return team_data(rng, n, k, vertices, (2, 4), params.layout, params.speed_mps)

    return feasible_draw("irregular", seed, build)
