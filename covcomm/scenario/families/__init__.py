"""Scenario families: seeded generators of valid scenarios, one module per family.

A family is a module with a frozen, keyword-only dataclass of parameters and
``draw(seed, params) -> Scenario``; :func:`register` makes it known by name. Every seed draws
one scenario and one start, reproducibly (the draws come from ``covcomm.seeding.rng(seed,
"family:<name>")``), and every drawn scenario is valid by construction: the start is a layout
of :mod:`covcomm.scenario.layouts`, grown from the APs, and routing-feasible
(:func:`~covcomm.scenario.check_feasible_start`; a draw whose start is not is drawn again from
the next sub-stream, deterministically).

Built-in families (``covcomm show --family NAME --seed K`` prints a draw as TOML):

- ``paper`` (:mod:`.paper`): a built-in scenario, its start jittered per seed;
- ``teams`` (:mod:`.teams`): 20–60 robots, one AP per about 7, a square arena whose area grows
  with N, a random Gaussian mixture with the paper's ∫φ / N;
- ``irregular`` (:mod:`.irregular`): random convex polygons of 5–8 vertices, 2–4 APs,
  12–24 robots;
- ``sparse`` (:mod:`.sparse`): one AP per 12–15 robots, so most robots relay through others;
- ``robots`` (:mod:`.robots`): the paper's scenario with each robot preset (epuck-fast,
  epuck, gritsbot) and an α, σ and ρ it supports.

Examples
--------
>>> s = draw_family("teams", 3)
>>> 20 <= s.n_robots <= 60, s.name
(True, 'teams-3')
>>> draw_family("teams", 3) == s
True
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from covcomm.scenario.values import ScenarioError, _fmt, _suggest

if TYPE_CHECKING:
    from covcomm.scenario.schema import Scenario

__all__ = ["Family", "draw_family", "family", "family_names", "family_params", "register"]

_BUILTIN = ("paper", "teams", "irregular", "sparse", "robots")


@dataclass(frozen=True)
class Family:
    """A registered family: its name, a one-line description, its parameters' class and draw."""

    name: str
    description: str
    params: type
    draw: Callable[[int, Any], Scenario]


_REGISTRY: dict[str, Family] = {}


def register(
    name: str, *, description: str, params: type
) -> Callable[[Callable[[int, Any], Scenario]], Callable[[int, Any], Scenario]]:
    """Decorator of a family's ``draw(seed, params)``: register it under ``name``."""

    def decorate(draw: Callable[[int, Any], Scenario]) -> Callable[[int, Any], Scenario]:
        _REGISTRY[name] = Family(name=name, description=description, params=params, draw=draw)
        return draw

    return decorate


def _load() -> None:
    for module in _BUILTIN:
        importlib.import_module(f"covcomm.scenario.families.{module}")


def family_names() -> tuple[str, ...]:
    """The registered families."""
    _load()
    return tuple(_REGISTRY)


def family(name: str) -> Family:
    """The family called ``name``.

    Raises
    ------
    ScenarioError
        Unknown name (path ``family``), with the closest one.
    """
    _load()
    if name not in _REGISTRY:
        raise ScenarioError(
            f"family={_fmt(name)} is not a scenario family{_suggest(name, _REGISTRY)} "
            f"(families: {', '.join(_REGISTRY)})",
            path="family",
        )
    return _REGISTRY[name]


def family_params(name: str, table: Mapping[str, Any] | None = None) -> Any:
    """The parameters of family ``name`` with ``table`` (a sweep file's ``[family]``) applied.

    Raises
    ------
    ScenarioError
        An unknown key (path ``family.<key>``) or a bad value.
    """
    fam = family(name)
    table = dict(table or {})
    names = [f.name for f in dataclasses.fields(fam.params)]
    for key in table:
        if key not in names:
            raise ScenarioError(
                f"unknown key family.{key} of family {name!r}{_suggest(key, names)} "
                f"(keys: {', '.join(names)})",
                path=f"family.{key}",
            )
    try:
        return fam.params(**{k: _tupled(v) for k, v in table.items()})
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"family {name!r}: {e}", path="family") from None


def _tupled(v: Any) -> Any:
    return tuple(_tupled(x) for x in v) if isinstance(v, list) else v


def draw_family(name: str, seed: int, table: Mapping[str, Any] | None = None) -> Scenario:
    """Draw the scenario of ``seed`` from family ``name`` (parameters from ``table``)."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"seed={_fmt(seed)} must be an integer >= 0", path="seed")
    return family(name).draw(seed, family_params(name, table))
