"""``sparse``: few APs, one per 12–15 robots, so most robots reach an AP only through others
(relays needed); a square arena of the paper's area per robot, a random mixture."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from covcomm.scenario.families import register
from covcomm.scenario.families.build import PAPER_AREA_PER_ROBOT_M2, feasible_draw, square
from covcomm.scenario.families.teams import team_data
from covcomm.scenario.schema import Scenario

__all__ = ["SparseFamily", "draw"]


@dataclass(frozen=True, kw_only=True)
class SparseFamily:
    """Parameters of the ``sparse`` family.

    Attributes
    ----------
    robots_per_ap : (float, float)
        Range of N / K. Default (12, 15).
    access_points : (int, int)
        Range of K. Default (1, 3).
    speed_mps : float, m/s
        α. Default 0.5.
    """

    robots_per_ap: tuple[float, float] = (12.0, 15.0)
    access_points: tuple[int, int] = (1, 3)
    speed_mps: float = 0.5

    def __post_init__(self) -> None:
        lo, hi = self.robots_per_ap
        if not 1 <= lo <= hi:
            raise ValueError(f"robots_per_ap={list(self.robots_per_ap)} must be 1 <= low <= high")
        lo, hi = self.access_points
        if not 1 <= lo <= hi:
            raise ValueError(f"access_points={list(self.access_points)} must be 1 <= low <= high")


#: The family's parameters when none are given.
_DEFAULTS = SparseFamily()


@register("sparse", description="one AP per 12-15 robots: relays needed", params=SparseFamily)
def draw(seed: int, params: SparseFamily = _DEFAULTS) -> Scenario:
    """One sparse network (module docstring)."""

    def build(rng: np.random.Generator) -> dict[str, Any]:
        k = int(rng.integers(params.access_points[0], params.access_points[1] + 1))
        n = int(round(k * rng.uniform(*params.robots_per_ap)))
        vertices = np.array(square(n * PAPER_AREA_PER_ROBOT_M2))
        return team_data(rng, n, k, vertices, (2, 4), "grid", params.speed_mps)

    return feasible_draw("sparse", seed, build)
