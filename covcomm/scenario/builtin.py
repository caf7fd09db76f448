"""The built-in scenarios: the paper's two runs, faithful, and the same with the remedies."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from covcomm.scenario.overrides import _set_path
from covcomm.scenario.schema import Scenario, from_dict, to_dict
from covcomm.scenario.values import ScenarioError, _suggest

__all__ = ["BUILTINS", "GUARDED_REMEDIES", "Builtin", "builtin_scenario", "with_overrides"]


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

#: The remedies for imperfect robots (docs/realism.md), in the guarded-* scenarios. Each does
#: nothing without its imperfection (no latency, no noise, μ = 1: the same numbers as without
#: them). Chosen by measurement (guarded-fast, MuJoCo, 15 s, 5 jittered starts; median [range]):
#: at 30 ms latency the margin τ·v took the time outside the safe cells from 0.27 [0.17–0.62]
#: to 0 [0–0.18] robot·s and planning from the predicted positions the violation after
#: feasibility from 0.35 [0.05–0.44] to 0.016 [0.010–0.032], together 0 [0–0] and
#: 0.018 [0.006–0.036]; at 3 mm noise a margin of 4σ took the time outside from 0.41 [0.23–0.51]
#: to 0 [0–0] (2σ: 0.03 [0–0.11]); at μ = 0.4 friction-limited braking took it from
#: 0.41 [0.35–0.60] to 0.05 [0–0.19]. Predicting the heading in the tracker
#: (tracking.predict_heading) did not help: it raised the largest point speed from 1.08α to
#: 1.12α and let robots touch a mast in 2 of 5 runs; it is not used.
_REALISM = {
    "motion.latency_margin": True,
    "motion.predict_latency": True,
    "motion.localization_margin_sigmas": 4.0,
    "motion.braking_friction_limited": True,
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
    **_REALISM,
}

#: The remedies of the ``guarded`` controller (:mod:`covcomm.teams.guarded`), the same values
#: as the guarded-* built-ins.
GUARDED_REMEDIES: Mapping[str, Any] = dict(_GUARDED)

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
        "recovery, braking margin; latency, noise and friction remedies",
        overrides={"motion.speed_mps": 0.1, "motion.trust_region_m": 1e-3, **_GUARDED},
    ),
    "guarded-fast": Builtin(
        description="paper-fast + routing margin, 5 dual iterations/step, neighbour protection, "
        "recovery, braking margin; latency, noise and friction remedies",
        overrides={
            "motion.speed_mps": 0.5,
            "motion.trust_region_m": 5e-3,
            "run.duration_s": 30.0,
            **_GUARDED,
        },
    ),
    "robust-slow": Builtin(
        description="guarded-slow run by the robust controller: speed governor, capped "
        "multipliers, feasibility restoration",
        overrides={
            "motion.speed_mps": 0.1,
            "motion.trust_region_m": 1e-3,
            **_GUARDED,
            "controller": "robust",
        },
    ),
    "robust-fast": Builtin(
        description="guarded-fast run by the robust controller: speed governor, capped "
        "multipliers, feasibility restoration",
        overrides={
            "motion.speed_mps": 0.5,
            "motion.trust_region_m": 5e-3,
            "run.duration_s": 30.0,
            **_GUARDED,
            "controller": "robust",
        },
    ),
}


def with_overrides(scenario: Scenario, overrides: Mapping[str, Any]) -> Scenario:
    """``scenario`` with ``overrides`` (dotted paths → values) applied and validated again."""
    data = to_dict(scenario)
    for path, value in overrides.items():
        _set_path(data, path, value)
    return from_dict(data)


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
