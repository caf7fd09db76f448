"""The registry of worlds: every name the CLI, the run driver, the trace and the report accept.

A world kind is a name, a one-line description, whether its robots have chassis distinct from
their controlled points (rigid bodies with headings and speeds of their own, which the outputs
then record), and a builder from a :class:`~covcomm.scenario.Scenario`. Builders import their
simulator lazily, so listing the worlds never imports MuJoCo.

Examples
--------
>>> world_names()
('kinematic', 'mujoco', 'robotarium')
>>> world_kind("kinematic").rigid_bodies
False
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World

__all__ = ["WorldKind", "build_world", "register_world", "world_kind", "world_names"]


@dataclass(frozen=True, kw_only=True)
class WorldKind:
    """A registered world.

    Attributes
    ----------
    name : str
        What ``--world`` and ``Simulation.from_scenario(world=...)`` take.
    description : str
        One line, for ``--help``.
    rigid_bodies : bool
        The robots have chassis of their own (headings, chassis positions and speeds differ
        from the controlled points'); the outputs record them.
    build : callable
        ``build(scenario) -> World``, not yet reset.
    model_file : str or None
        The world's own model file, written into the run directory (the world then has
        ``save_scene(path)``); None for a world without one.
    models_actuation : bool
        The world models ``[actuation]`` itself, physics step by physics step (latency of the
        wheel commands, tracker rate, wheel noise); otherwise a latency is imposed by
        delaying its velocity commands (:class:`covcomm.sim.wrappers.CommandDelay`).
    """

    name: str
    description: str
    rigid_bodies: bool
    build: Callable[[Scenario], World]
    model_file: str | None = None
    models_actuation: bool = False


_REGISTRY: dict[str, WorldKind] = {}


def register_world(
    name: str,
    build: Callable[[Scenario], World],
    *,
    description: str,
    rigid_bodies: bool,
    model_file: str | None = None,
    models_actuation: bool = False,
) -> WorldKind:
    """Register a world under ``name`` (a name already taken is an error)."""
    if not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"world name {name!r} must be letters, digits, '-' or '_'")
    if name in _REGISTRY:
        raise ValueError(f"world {name!r} is already registered")
    kind = WorldKind(
        name=name,
        description=description,
        rigid_bodies=rigid_bodies,
        build=build,
        model_file=model_file,
        models_actuation=models_actuation,
    )
    _REGISTRY[name] = kind
    return kind


def world_names() -> tuple[str, ...]:
    """The registered names, in registration order."""
    return tuple(_REGISTRY)


def world_kind(name: str) -> WorldKind:
    """The world registered as ``name``.

    Raises
    ------
    ValueError
        Unknown name, listing the registered ones.
    """
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"world={name!r} must be one of {list(_REGISTRY)}") from None


def build_world(scenario: Scenario, name: str) -> World:
    """A world of kind ``name`` for the scenario, not yet reset."""
    return world_kind(name).build(scenario)


def _kinematic(scenario: Scenario) -> World:
    from covcomm.sim.kinematic import KinematicWorld

    return KinematicWorld.from_scenario(scenario)


def _mujoco(scenario: Scenario) -> World:
    from covcomm.sim.mujoco_world import MujocoWorld

    return MujocoWorld.from_scenario(scenario)


def _robotarium(scenario: Scenario) -> World:
    from covcomm.sim.robotarium_world import RobotariumWorld

    return RobotariumWorld.from_scenario(scenario)


register_world(
    "kinematic",
    _kinematic,
    description="the paper's idealisation: single integrators, exact",
    rigid_bodies=False,
)
register_world(
    "mujoco",
    _mujoco,
    description="differential-drive rigid bodies in MuJoCo, tracked by the look-ahead controller",
    rigid_bodies=True,
    model_file="scene.xml",
    models_actuation=True,
)
register_world(
    "robotarium",
    _robotarium,
    description="the Robotarium's published model: unicycles, Euler at 0.033 s, wheels clipped, "
    "its collision and boundary rules counted (robot.preset gritsbot or gternal)",
    rigid_bodies=True,
)
