"""The built-in scenarios: the paper's two runs, faithful, and the same with the remedies."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from covcomm.scenario.overrides import _set_path
from covcomm.scenario.schema import Scenario, from_dict
from covcomm.scenario.values import ScenarioError, _suggest

__all__ = ["BUILTINS", "Builtin", "builtin_scenario"]


@dataclass(frozen=True, kw_only=True)
class Builtin:
    """A built-in scenario: overrides of the defaults (dotted paths) and a one-line summary."""

    description: str
    overrides: Mapping[str, Any]


_FAITHFUL = {
    "routing.margin": 0.0,
    "routing.iterations_per_step": 1,
    "motion.protect_neighbours": False,
    "motion.recovery": False,
    "motion.braking_margin": False,
}

#: The remedies of the guarded-* scenarios (beyond the paper), chosen by measurement in the
#: kinematic world (30 s runs, max violation after the first step at which all robots were
#: feasible):
#: margin 0.002 with 1 primal–dual iteration per step gave 6.7e-3 (slow) / 1.9e-2 (fast) —
#: the dual iteration lags the moving network; 3 iterations 7.7e-4 / 5.8e-3; 5 iterations
#: 7.3e-4 / 2.0e-3 and convergence in 9.4 s / 3.3 s; margin 0.005 or 0.01 did not help.
_GUARDED = {
    "routing.margin": 0.002,
    "routing.iterations_per_step": 5,
    "motion.protect_neighbours": True,
    "motion.recovery": True,
    "motion.braking_margin": True,
    "motion.resume_threshold": 0.0,
}

#: The built-ins, the one place their values live.
BUILTINS: dict[str, Builtin] = {
    "paper-slow": Builtin(
        description="the paper's slow run: alpha=0.1 m/s, sigma=1 mm, 60 s; faithful",
        overrides={"motion.speed_mps": 0.1, "motion.trust_region_m": 1e-3, **_FAITHFUL},
    ),
    "paper-fast": Builtin(
        description="the paper's fast run: alpha=0.5 m/s, sigma=5 mm, 30 s; faithful",
        overrides={
            "motion.speed_mps": 0.5,
            "motion.trust_region_m": 5e-3,
            "run.duration_s": 30.0,
            **_FAITHFUL,
        },
    ),
    "guarded-slow": Builtin(
        description="paper-slow + routing margin, 5 dual iterations/step, neighbour protection, "
        "recovery, braking margin",
        overrides={"motion.speed_mps": 0.1, "motion.trust_region_m": 1e-3, **_GUARDED},
    ),
    "guarded-fast": Builtin(
        description="paper-fast + routing margin, 5 dual iterations/step, neighbour protection, "
        "recovery, braking margin",
        overrides={
            "motion.speed_mps": 0.5,
            "motion.trust_region_m": 5e-3,
            "run.duration_s": 30.0,
            **_GUARDED,
        },
    ),
}


def builtin_scenario(name: str) -> Scenario:
    """The built-in scenario ``name`` (see :data:`BUILTINS`).

    Raises
    ------
    ScenarioError
        Unknown name, with the closest built-in.
    """
    if name not in BUILTINS:
        raise ScenarioError(
            f"unknown scenario {name!r}{_suggest(name, BUILTINS)} "
            f"(built-ins: {', '.join(BUILTINS)}; or a .toml path)",
            path=None,
        )
    data: dict[str, Any] = {"name": name}
    for path, value in BUILTINS[name].overrides.items():
        _set_path(data, path, value)
    return from_dict(data)
