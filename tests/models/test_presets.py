"""The robot presets: each model file carries its published numbers, agrees with the preset
table, and is calibrated (reachable isotropic speed, 0 → v time, braking distances); and the
contacts are stiff enough that a head-on crash at 2 × 0.5 m/s penetrates at most 3 mm.

The measured numbers (listed in models/README.md) are printed with ``pytest -s``.
"""

import math

import mujoco
import numpy as np
import pytest

from covcomm.models import MODEL_DIR
from covcomm.scenario import PRESETS, ScenarioError, apply_overrides, load_scenario
from covcomm.sim.mujoco_world import MujocoWorld

#: Published numbers per preset (sources in models/README.md): chassis radius, wheel radius,
#: axle, wheel speed limit (rad/s), mass (kg).
PUBLISHED = {
    "epuck-fast": (0.035, 0.0205, 0.053, 40.0, 0.192),
    "epuck": (0.037, 0.0205, 0.053, 2 * math.pi, 0.152),
    "gritsbot": (0.055, 0.016, 0.105, 0.2 / 0.016, 0.242),
    "gternal": (0.055, 0.016, 0.11, 0.2 / 0.016, 0.242),
}


def world(name: str, n: int = 1, **kwargs) -> MujocoWorld:  # noqa: ANN003
    return MujocoWorld(n, robot_file=PRESETS[name].model_file, **kwargs)


@pytest.mark.parametrize("name", list(PRESETS))
def test_model_file_has_the_published_numbers(name: str) -> None:
    w = world(name)
    radius, wheel, axle, w_max, mass = PUBLISHED[name]
    assert w.body_radius_m == pytest.approx(radius) == PRESETS[name].body_radius_m
    assert w.lookahead_m == pytest.approx(PRESETS[name].lookahead_m)
    assert (w.wheel_radius_m, w.axle_m) == (pytest.approx(wheel), pytest.approx(axle))
    assert w.max_wheel_speed_radps == pytest.approx(w_max)
    assert w.robot_mass_kg == pytest.approx(mass)
    spec = mujoco.MjSpec.from_file(str(MODEL_DIR / PRESETS[name].model_file))
    for cls in ("wheel", "caster", "visual", "collision", "wheel_motor"):
        assert spec.find_default(cls) is not None, cls


def test_isotropic_speeds() -> None:
    speeds = {name: world(name).max_isotropic_speed_mps for name in PRESETS}
    listed = ", ".join(f"{k} {v:.4f} m/s" for k, v in speeds.items())
    print(f"\nreachable in every direction: {listed}")
    assert speeds["epuck-fast"] == pytest.approx(0.6146, abs=1e-4)
    assert speeds["epuck"] == pytest.approx(0.0965, abs=1e-4)
    assert speeds["gritsbot"] == pytest.approx(0.1379, abs=1e-4)
    assert speeds["gternal"] == pytest.approx(0.1345, abs=1e-4)


@pytest.mark.parametrize("name", list(PRESETS))
def test_scenario_presets_build_their_worlds(name: str) -> None:
    sets = [f"robot.preset={name}", "motion.safety_margin_m=0.12", "motion.ap_keepout_m=0.16"]
    sets += ["robots.ring_radius_m=0.3", "motion.speed_mps=0.09", "motion.trust_region_m=0.0009"]
    s = apply_overrides(load_scenario("paper-slow"), sets)
    w = MujocoWorld.from_scenario(s)
    assert w.body_radius_m == s.robot.body_radius_m
    too_fast = apply_overrides(s, ["motion.speed_mps=0.7", "motion.trust_region_m=0.007"])
    with pytest.raises(ScenarioError, match=rf'robot\.preset="{name}" reaches in every direction'):
        MujocoWorld.from_scenario(too_fast)


def _rise_time(w: MujocoWorld, speed: float) -> float:
    """Time for the point to reach 90 % of ``speed`` along the heading, from rest, s."""
    w.reset(np.array([[0.4, 1.0]]), np.zeros(1))
    u = np.array([[speed, 0.0]])
    for k in range(100):
        report = w.advance(u, w.control_period_s)
        if report.point_speed[0] >= 0.9 * speed:
            return (k + 1) * w.control_period_s
    raise AssertionError(f"{speed} m/s not reached within 1 s")


def _braking(w: MujocoWorld, wheels: float | None, speed: float) -> tuple[float, float]:
    """(speed reached, braking distance) driving straight at ``speed`` (point command) or
    with both wheels at ``wheels`` rad/s, then braking with u = 0."""
    w.reset(np.array([[0.15, 1.0]]), np.zeros(1))
    for _ in range(60):
        if wheels is None:
            w.advance(np.array([[speed, 0.0]]), w.control_period_s)
        else:
            w.drive_wheels(np.full((1, 2), wheels), w.control_period_s)
    v = float(w.snapshot().body_speed[0])
    c0 = w.body_positions()[0]
    for _ in range(80):
        w.advance(np.zeros((1, 2)), w.control_period_s)
    return v, float(np.linalg.norm(w.body_positions()[0] - c0))


@pytest.mark.parametrize("name", list(PRESETS))
def test_calibration(name: str) -> None:
    w = world(name)
    v_iso = w.max_isotropic_speed_mps
    rise = _rise_time(w, v_iso)
    v_top, stop_top = _braking(w, w.max_wheel_speed_radps, 0.0)
    v_a, stop_iso = _braking(w, None, v_iso)
    a = w.braking_deceleration_mps2
    print(
        f"\n{name}: isotropic {v_iso:.4f} m/s, 0 -> 90 % of it in {rise:.2f} s; braking from "
        f"the top speed {v_top:.3f} m/s: {1e3 * stop_top:.1f} mm "
        f"(v²/2a {1e3 * v_top**2 / 2 / a:.1f} mm), from {v_a:.4f} m/s: {1e3 * stop_iso:.2f} mm "
        f"(v²/2a {1e3 * v_a**2 / 2 / a:.2f} mm);"
        f" a = {a:.2f} m/s², tyres carry {w.tyre_load_share[0]:.1%} of the weight"
    )
    assert v_top == pytest.approx(w.wheel_radius_m * w.max_wheel_speed_radps, rel=0.02)
    assert v_a == pytest.approx(v_iso, rel=0.02)
    assert rise < 0.3
    for v, stop in ((v_top, stop_top), (v_a, stop_iso)):
        assert stop == pytest.approx(v * v / (2 * a), rel=0.15)


@pytest.mark.parametrize(
    ("what", "positions", "headings", "aps"),
    [
        ("head-on", [[0.6, 1.0], [1.4, 1.0]], [0.0, math.pi], ()),
        ("head-on, offset", [[0.6015, 1.0], [1.4, 1.0]], [0.0, math.pi], ()),
        ("wall", [[1.6, 1.0]], [0.0], ()),
        ("mast", [[1.2, 1.0]], [0.0], [[1.5, 1.0]]),
    ],
)
def test_crashes_at_half_a_metre_per_second_penetrate_at_most_3_mm(
    what: str, positions: list, headings: list, aps: tuple
) -> None:
    w = MujocoWorld(len(positions), access_points=aps)
    w.reset(np.array(positions), np.array(headings))
    wheels = np.full((len(positions), 2), 0.5 / w.wheel_radius_m)
    depth = 0.0
    for _ in range(120):
        report = w.drive_wheels(wheels, w.control_period_s)
        depth = max([depth] + [c.penetration_m for c in report.contacts])
    print(f"\n{what} at 0.5 m/s: deepest penetration {1e3 * depth:.2f} mm")
    assert 0 < depth <= 3e-3
