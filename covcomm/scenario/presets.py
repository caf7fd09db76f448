"""Robot presets (``robot.preset``): which robot model a scenario drives, and what the
controller must know of it without the physics engine.

Each preset names one MJCF robot file of ``models/`` (the MuJoCo world attaches it once per
robot and reads every physical parameter back from the compiled model) and states the two
numbers the scenario's own checks need before any world exists: the chassis radius (the
robots' discs, also in the kinematic world) and the default look-ahead distance d. A test
(``tests/models/test_presets.py``) checks that both agree with the model file. Where the
numbers come from is cited in ``models/README.md``.

Examples
--------
>>> preset("epuck").model_file
'epuck.xml'
>>> [p for p in PRESETS]
['epuck-fast', 'epuck', 'gritsbot', 'gternal']
"""

from __future__ import annotations

from dataclasses import dataclass

from covcomm.scenario.values import ScenarioError, _fmt, _suggest

__all__ = ["DEFAULT_PRESET", "PRESETS", "RobotPreset", "preset"]


@dataclass(frozen=True, kw_only=True)
class RobotPreset:
    """One robot model.

    Attributes
    ----------
    name : str
        What ``robot.preset`` takes.
    description : str
        One line.
    model_file : str
        The robot's MJCF file in ``models/`` (its body ``chassis`` has the free joint).
    body_radius_m : float, m
        Chassis radius, the default of ``robot.body_radius_m``.
    lookahead_m : float, m
        Default look-ahead distance d (``robot.lookahead_m``): a controller choice, not a
        physical part, so a scenario may set another.
    """

    name: str
    description: str
    model_file: str
    body_radius_m: float
    lookahead_m: float


#: The presets, in the order ``covcomm`` lists them; the first is the default.
PRESETS: dict[str, RobotPreset] = {
    p.name: p
    for p in (
        RobotPreset(
            name="epuck-fast",
            description="a hypothetical e-puck-sized robot with 40 rad/s motors (0.615 m/s in "
            "every direction): the paper's alpha = 0.5 is reachable",
            model_file="diffdrive.xml",
            body_radius_m=0.035,
            lookahead_m=0.03,
        ),
        RobotPreset(
            name="epuck",
            description="the e-puck 2: 74 mm, 0.15 kg, wheels 20.5 mm on a 53 mm axle, "
            "6.28 rad/s (0.0966 m/s in every direction with d = 30 mm)",
            model_file="epuck.xml",
            body_radius_m=0.037,
            lookahead_m=0.03,
        ),
        RobotPreset(
            name="gritsbot",
            description="the Robotarium's GRITSbot X: 110 mm, wheels 16 mm on a 105 mm base, "
            "0.2 m/s (0.138 m/s in every direction with the Robotarium's d = 50 mm)",
            model_file="gritsbot.xml",
            body_radius_m=0.055,
            lookahead_m=0.05,
        ),
        RobotPreset(
            name="gternal",
            description="the Robotarium's GTernal (its simulator V2): 110 mm, wheels 16 mm on a "
            "110 mm base, 0.2 m/s (0.1345 m/s in every direction with d = 50 mm)",
            model_file="gternal.xml",
            body_radius_m=0.055,
            lookahead_m=0.05,
        ),
    )
}

DEFAULT_PRESET = "epuck-fast"


def preset(name: str) -> RobotPreset:
    """The preset called ``name``.

    Raises
    ------
    ScenarioError
        Unknown name, listing the presets (path ``robot.preset``).
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise ScenarioError(
            f"robot.preset={_fmt(name)} must be one of {', '.join(PRESETS)}"
            f"{_suggest(name, PRESETS)}",
            path="robot.preset",
        ) from None
