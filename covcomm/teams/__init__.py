"""Team controllers as plug-ins: one module per controller, registered by name.

A team controller plans every robot's step from what the robots measured: it implements the
:class:`~covcomm.loop.Controller` protocol (``reset(n_robots)``, ``plan(positions, *,
previous, timings=None) -> ControlStep``) and builds itself from a scenario with the
classmethod ``from_scenario(scenario, world)``. The scenario's top-level key ``controller``
(``covcomm run … --controller``) names it: a registered name, or ``module:Class`` for a class
of the user's, imported through the same door as the built-ins.

Registered here: ``paper`` (:mod:`covcomm.teams.paper`, Algorithm 1 as the scenario
configures it), ``guarded`` (:mod:`covcomm.teams.guarded`, the same with the guarded-*
remedies) and ``robust`` (:mod:`covcomm.teams.robust`, guarded with a speed governor, capped
multipliers and feasibility restoration). Whatever the controller, the testbed scores the run
from what happened (:mod:`covcomm.sinks.stats`), never from what the controller reports.

Examples
--------
>>> controller_class("paper").__name__
'PaperController'
>>> controller_class("covcomm.loop.controller:PaperController") is controller_class("paper")
True
>>> "guarded" in controller_names()
True
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

from covcomm.scenario.values import ScenarioError, _suggest

if TYPE_CHECKING:
    from covcomm.loop.controller import Controller
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World

__all__ = ["build_controller", "controller_class", "controller_names", "register"]

_T = TypeVar("_T", bound=type)
_REGISTRY: dict[str, type] = {}
#: The modules of the built-in controllers, imported on the first lookup.
_BUILTIN_MODULES = (
    "covcomm.teams.paper",
    "covcomm.teams.guarded",
    "covcomm.teams.lloyd",
    "covcomm.teams.robust",
)
_loaded = False


def register(name: str) -> Callable[[_T], _T]:
    """Class decorator: register a team controller under ``name``.

    The class must have ``reset``, ``plan`` and the classmethod ``from_scenario``.

    Raises
    ------
    ValueError
        ``name`` already taken by another class, or a class without those methods.
    """

    def decorate(cls: _T) -> _T:
        missing = [m for m in ("reset", "plan", "from_scenario") if not hasattr(cls, m)]
        if missing:
            raise ValueError(
                f"controller {name!r}: class {cls.__qualname__} lacks {', '.join(missing)}"
            )
        held = _REGISTRY.get(name)
        if held is not None and held is not cls:
            raise ValueError(f"controller {name!r} is registered already ({held.__qualname__})")
        _REGISTRY[name] = cls
        return cls

    return decorate


def _load_builtins() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for module in _BUILTIN_MODULES:
            importlib.import_module(module)


def controller_names() -> tuple[str, ...]:
    """The registered names, sorted."""
    _load_builtins()
    return tuple(sorted(_REGISTRY))


def controller_class(spec: str) -> type:
    """The controller class a scenario's ``controller`` names.

    Parameters
    ----------
    spec : str
        A registered name (:func:`controller_names`) or ``module:Class``.

    Raises
    ------
    ScenarioError
        (path ``controller``) An unknown name, a module that does not import, a missing
        class, or a class that is not a team controller; the message names ``spec``.
    """
    _load_builtins()
    if spec in _REGISTRY:
        return _REGISTRY[spec]
    if ":" not in spec:
        raise ScenarioError(
            f"controller={spec!r} is not a registered controller{_suggest(spec, _REGISTRY)} "
            f"(registered: {', '.join(sorted(_REGISTRY))}; or module:Class)",
            path="controller",
        )
    module_name, _, class_name = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as e:  # any import failure of the user's module is bad input
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise ScenarioError(
            f"controller={spec!r}: module {module_name!r} does not import "
            f"({type(e).__name__}{': ' + first if first else ''})",
            path="controller",
        ) from None
    cls: Any = getattr(module, class_name, None)
    if not isinstance(cls, type):
        raise ScenarioError(
            f"controller={spec!r}: module {module_name!r} has no class {class_name!r}",
            path="controller",
        )
    missing = [m for m in ("reset", "plan", "from_scenario") if not callable(getattr(cls, m, None))]
    if missing:
        raise ScenarioError(
            f"controller={spec!r}: class {class_name} is not a team controller "
            f"(no {', '.join(missing)}; see covcomm.loop.Controller)",
            path="controller",
        )
    return cls


def build_controller(scenario: Scenario, world: World) -> Controller:
    """The scenario's controller (its ``controller`` key) built for ``world``."""
    return controller_class(scenario.controller).from_scenario(scenario, world)
