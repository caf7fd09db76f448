"""``paper``: a built-in scenario with its start jittered per seed (the paper's own setting,
drawn again)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from covcomm.scenario.builtin import BUILTINS, builtin_scenario
from covcomm.scenario.families import register
from covcomm.scenario.schema import Scenario
from covcomm.scenario.values import ScenarioError

__all__ = ["PaperFamily", "draw"]


@dataclass(frozen=True, kw_only=True)
class PaperFamily:
    """Parameters of the ``paper`` family.

    Attributes
    ----------
    scenario : str
        The built-in drawn from (``covcomm list``). Default "paper-fast" (the controller key
        chooses the remedies).
    start_jitter_m : float, m
        robots.start_jitter_m of every draw, > 0. Default 0.001 (1 mm, as the README's
        ensembles).
    """

    scenario: str = "paper-fast"
    start_jitter_m: float = 0.001

    def __post_init__(self) -> None:
        if self.scenario not in BUILTINS:
            raise ValueError(
                f"scenario={self.scenario!r} is not a built-in ({', '.join(BUILTINS)})"
            )
        if not self.start_jitter_m > 0:
            raise ValueError(f"start_jitter_m={self.start_jitter_m} must be > 0")


#: The family's parameters when none are given.
_DEFAULTS = PaperFamily()


@register(
    "paper", description="a built-in scenario, its start jittered per seed", params=PaperFamily
)
def draw(seed: int, params: PaperFamily = _DEFAULTS) -> Scenario:
    """The built-in ``params.scenario`` with ``seed`` and the start jitter."""
    base = builtin_scenario(params.scenario)
    try:
        return replace(
            base,
            name=f"paper-{seed}",
            seed=seed,
            robots=replace(base.robots, start_jitter_m=params.start_jitter_m),
        )
    except ScenarioError:
        raise
