"""``robots``: the paper's scenario driven by each robot preset, with an α it reaches in every
direction (90 % of it, at most 0.5 m/s), σ = α Δt, and ρ and the AP keep-out its chassis and
look-ahead need (the default's 15 mm and 10 mm of room); the start jittered per seed."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from covcomm.scenario.families import register
from covcomm.scenario.families.build import feasible_draw
from covcomm.scenario.presets import preset
from covcomm.scenario.schema import Scenario

__all__ = ["PRESET_SPEED_MPS", "RobotsFamily", "draw"]

#: The speed each preset reaches in every direction with its default look-ahead, m/s
#: (models/README.md; the MuJoCo world checks it against the compiled model).
PRESET_SPEED_MPS = {"epuck-fast": 0.615, "epuck": 0.0966, "gritsbot": 0.138}


@dataclass(frozen=True, kw_only=True)
class RobotsFamily:
    """Parameters of the ``robots`` family.

    Attributes
    ----------
    presets : tuple of str
        The presets drawn from, one per seed in turn (seed mod their number). Default the
        three of :data:`PRESET_SPEED_MPS` (the ``gternal``, the Robotarium's V2 robot, is a
        preset too but not drawn by default: its speed in every direction is not measured
        here, and adding it would change every draw of the committed ensembles).
    speed_fraction : float
        α as this fraction of the preset's speed in every direction, in (0, 1]. Default 0.9.
    start_jitter_m : float, m
        Default 0.001.
    """

    presets: tuple[str, ...] = tuple(PRESET_SPEED_MPS)
    speed_fraction: float = 0.9
    start_jitter_m: float = 0.001

    def __post_init__(self) -> None:
        for p in self.presets:
            preset(p)
            if p not in PRESET_SPEED_MPS:
                raise ValueError(
                    f"presets: {p!r} has no measured speed (one of {', '.join(PRESET_SPEED_MPS)})"
                )
        if not self.presets:
            raise ValueError("presets must name at least one preset")
        if not 0 < self.speed_fraction <= 1:
            raise ValueError(f"speed_fraction={self.speed_fraction} must be in (0, 1]")


#: The family's parameters when none are given.
_DEFAULTS = RobotsFamily()


@register("robots", description="the paper's scenario with each robot preset",
          params=RobotsFamily)  # fmt: skip
def draw(seed: int, params: RobotsFamily = _DEFAULTS) -> Scenario:
    """The preset of ``seed`` (module docstring)."""
    name = params.presets[seed % len(params.presets)]
    p = preset(name)

    def build(rng: np.random.Generator) -> dict[str, Any]:  # noqa: ARG001
        alpha = math.floor(min(0.5, params.speed_fraction * PRESET_SPEED_MPS[name]) * 1e3) / 1e3
        reach = p.body_radius_m + p.lookahead_m
        return {
            "robot": {"preset": name},
            "motion": {
                "speed_mps": alpha,
                "safety_margin_m": round(max(0.08, reach + 0.015), 6),
                "ap_keepout_m": round(max(0.105, 0.03 + reach + 0.01), 6),
            },
            "robots": {
                "start_jitter_m": params.start_jitter_m,
                "ring_radius_m": round(max(0.2, 2.6 * (reach + 0.015)), 6),
            },  # fmt: skip
            "run": {"duration_s": 30.0},
        }

    return feasible_draw("robots", seed, build)
