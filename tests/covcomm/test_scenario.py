"""Tests of covcomm.scenario: defaults, built-ins, TOML round trip, overrides, validation."""

from __future__ import annotations

import copy
import dataclasses
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from covcomm.arena import Arena
from covcomm.channel import Channel
from covcomm.density import GaussianMixture, Sensing
from covcomm.scenario import (
    BUILTINS,
    MotionConfig,
    RobotsConfig,
    Scenario,
    ScenarioError,
    apply_overrides,
    builtin_scenario,
    check_feasible_start,
    check_speed_supported,
    dump_toml,
    from_dict,
    load_scenario,
    parse_override,
    to_dict,
)

REPO = Path(__file__).resolve().parents[2]

# The paper scenario's values, plus the testbed's keys (with their stated defaults).
SPEC_DEFAULTS = {
    "name": "paper-slow",
    "seed": 0,
    "controller": "paper",
    "arena": {"vertices": [[0, 0], [2, 0], [2, 2], [0, 2]]},
    "density": {
        "scale": 0.25,
        "normalized": False,
        "weights": [0.5, 0.5],
        "means": [[2, 2], [0.1, 0.1]],
        "covariances": [[[2, 0], [0, 2]], [[2, 0], [0, 9]]],
    },
    "sensing": {"width_m": 1.0},
    "channel": {"inner_m": 0.3, "outer_m": 0.6},
    "access_points": {"positions": [[0.6, 1.0], [1.4, 1.0]], "radius_m": 0.03},
    "robots": {"count": 14, "ring_radius_m": 0.2, "start_jitter_m": 0.0, "layout": "rings"},
    "routing": {
        "weight": 1.0,
        "step_rule": "scaled",
        "step_size": 1.0,
        "iterations_per_step": 1,
        "margin": 0.0,
    },
    "motion": {
        "speed_mps": 0.1,
        "control_period_s": 0.01,
        "trust_region_m": 0.001,
        "safety_margin_m": 0.08,
        "protect_neighbours": False,
        "ap_keepout_m": 0.105,
        "recovery": False,
        "braking_margin": False,
        "braking_friction_limited": False,
        "latency_margin": False,
        "localization_margin_sigmas": 0.0,
        "predict_latency": False,
        "resume_threshold": 0.0,
        "move_tolerance": 0.0,
        "hessian_min": 1e-2,
        "hessian_max": 1e2,
    },
    "robot": {
        "preset": "epuck-fast",
        "lookahead_m": 0.03,
        "body_radius_m": 0.035,
        "allow_unsafe_margin": False,
    },
    "tracking": {"feedback_gain": 0.0, "predict_heading": False},
    "localization": {"noise_std_m": 0.0, "heading_noise_std_rad": 0.0},
    "actuation": {"latency_s": 0.0, "wheel_noise_std_radps": 0.0, "wheel_radius_mismatch": 0.0},
    "physics": {"timestep_s": 0.002, "friction": 1.0},
    "run": {
        "duration_s": 60.0,
        "stop_when_converged": True,
        "convergence_step_m": 1e-5,
        "convergence_window_s": 1.0,
    },
    "trace": {"stride": 1, "enabled": True},
    "comms": {
        "loss": "none",
        "loss_probability": 0.0,
        "burst_start_probability": 0.0,
        "burst_end_probability": 0.1,
        "burst_loss_probability": 1.0,
        "delay_steps": 0,
        "update_period_s": 0.0,
        "stale_after_s": 0.25,
        "dual_damping": False,
    },
    "faults": {"robot_failures": "", "ap_outages": ""},
    "traffic": {"enabled": False, "link_rate_hz": 1000.0},
    "verdict": {"transient_s": 1.0, "violation_fraction": 0.1},
}


def test_defaults_equal_spec() -> None:
    s = Scenario()
    assert to_dict(s) == SPEC_DEFAULTS
    assert s.robots.positions is None and s.robots.headings_rad is None
    assert isinstance(s.motion.speed_mps, float) and isinstance(s.robots.count, int)
    assert s.physics_steps_per_control == 5


def test_paper_slow_is_the_defaults() -> None:
    assert load_scenario("paper-slow") == Scenario()


@pytest.mark.parametrize("name", list(BUILTINS))
def test_builtins_load_and_validate(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name
    fast = name.endswith("-fast")
    assert s.motion.speed_mps == (0.5 if fast else 0.1)
    assert s.motion.trust_region_m == (5e-3 if fast else 1e-3)
    assert s.run.duration_s == (30.0 if fast else 60.0)
    assert s.motion.trust_region_m <= s.motion.speed_mps * s.motion.control_period_s + 1e-15
    guarded = name.startswith(("guarded-", "robust-"))  # robust runs the guarded remedies
    assert s.controller == ("robust" if name.startswith("robust-") else "paper")
    m = s.motion
    assert (m.protect_neighbours, m.recovery, m.braking_margin) == (guarded,) * 3
    assert (s.routing.margin > 0) == guarded
    assert m.resume_threshold == 0.0
    assert BUILTINS[name].description and "\n" not in BUILTINS[name].description


def test_builtin_values_live_in_the_builtins_dict() -> None:
    assert BUILTINS["guarded-slow"].overrides["routing.margin"] == 0.002
    assert builtin_scenario("guarded-fast").routing.margin == 0.002
    assert builtin_scenario("guarded-fast").routing.iterations_per_step == 5
    assert builtin_scenario("paper-fast").routing.iterations_per_step == 1
    # The guarded ones differ from their faithful twins only by the remedies.
    for speed in ("slow", "fast"):
        a, b = to_dict(load_scenario(f"paper-{speed}")), to_dict(load_scenario(f"guarded-{speed}"))
        del a["name"], b["name"]
        for d in (a, b):
            d["routing"].pop("margin")
            d["routing"].pop("iterations_per_step")
            for k in (
                "protect_neighbours",
                "recovery",
                "braking_margin",
                "resume_threshold",
                "braking_friction_limited",
                "latency_margin",
                "localization_margin_sigmas",
                "predict_latency",
            ):
                d["motion"].pop(k)
            d["tracking"].pop("predict_heading")
        assert a == b


def _custom() -> Scenario:
    return apply_overrides(
        Scenario(),
        [
            "name=custom.1",
            "seed=7",
            "arena.vertices=[[0, 0], [3, 0], [0, 3]]",
            "density.normalized=true",
            "density.weights=[1]",
            "density.means=[[0.5, 0.5]]",
            "density.covariances=[[[1, 0.2], [0.2, 0.5]]]",
            "robots.positions=[[0.8, 1.2], [1.1, 0.4], [0.3, 0.3]]",
            "robots.headings_rad=[0.1, -2.5, 3.0]",
            "routing.step_rule=fixed",
            "routing.step_size=0.25",
            "motion.speed_mps=0.3",
            "motion.trust_region_m=1e-3",
            "run.convergence_step_m=3.3e-7",
            "trace.enabled=false",
        ],
    )


@pytest.mark.parametrize("make", [*(lambda n=n: load_scenario(n) for n in BUILTINS), _custom])
def test_dump_load_round_trip(make) -> None:
    s = make()
    text = dump_toml(s)
    back = from_dict(tomllib.loads(text))
    assert back == s
    assert dump_toml(back) == text


def test_dump_writes_every_key() -> None:
    data = tomllib.loads(dump_toml(Scenario()))
    assert data == SPEC_DEFAULTS  # unset positions/headings are comments only
    assert "# positions = [" in dump_toml(Scenario())


def test_default_start_geometry() -> None:
    s = Scenario()
    x, h, ap = s.initial_positions(), s.initial_headings(), s.access_points()
    assert x.shape == (14, 2) and h.shape == (14,)
    own = np.repeat([0, 1], 7)
    radial = x - ap[own]
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), 0.2, atol=1e-12)
    # Heading outward: along the radial direction.
    np.testing.assert_allclose(np.column_stack([np.cos(h), np.sin(h)]), radial / 0.2, atol=1e-12)
    # Evenly spaced: consecutive neighbours on a ring 2 r sin(pi/7) = 0.1736 apart > 2 rho.
    spacing = np.linalg.norm(x[1:7] - x[:6], axis=1)
    np.testing.assert_allclose(spacing, 2 * 0.2 * math.sin(math.pi / 7), atol=1e-12)
    d = np.linalg.norm(x[:, None] - x[None], axis=-1) + np.eye(14)
    assert d.min() == pytest.approx(0.17355, abs=1e-5)
    assert d.min() > 2 * s.motion.safety_margin_m


@pytest.mark.parametrize(
    ("count", "radius", "aps", "sizes"),
    [
        (15, 0.25, "[[0.6, 1.0], [1.4, 1.0]]", [8, 7]),  # 8 on r = 0.2 would be 0.153 apart
        (5, 0.2, "[[0.5, 0.5], [1.5, 0.5], [1.0, 1.5]]", [2, 2, 1]),
        (1, 0.2, "[[0.6, 1.0], [1.4, 1.0]]", [1, 0]),
    ],
)
def test_default_start_distributes_remainder(
    count: int, radius: float, aps: str, sizes: list[int]
) -> None:
    s = apply_overrides(
        Scenario(),
        [
            f"robots.count={count}",
            f"robots.ring_radius_m={radius}",
            f"access_points.positions={aps}",
        ],
    )
    x, ap = s.initial_positions(), s.access_points()
    dist = np.linalg.norm(x[:, None] - ap[None], axis=-1)
    nearest = np.argmin(dist, axis=1)
    assert np.bincount(nearest, minlength=len(ap)).tolist() == sizes
    np.testing.assert_allclose(dist.min(axis=1), radius, atol=1e-12)
    assert s.initial_headings().shape == (count,)


def test_explicit_positions_and_heading_default() -> None:
    s = apply_overrides(Scenario(), ["robots.positions=[[0.6, 1.3], [1.1, 0.3]]"])
    assert s.robots.count == 2  # inferred from positions
    np.testing.assert_allclose(s.initial_headings(), [np.pi / 2, np.arctan2(-0.7, -0.3)])
    f = from_dict({"robots": {"positions": [[0.6, 1.3], [1.1, 0.3]]}})
    assert f == dataclasses.replace(s, name="paper-slow")


def test_set_precedence_and_single_validation() -> None:
    s = apply_overrides(Scenario(), ["motion.speed_mps=0.2", "motion.speed_mps=0.3"])
    assert s.motion.speed_mps == 0.3
    # Each alone is invalid with the defaults; together, in either order, valid.
    pair = ["motion.trust_region_m=0.01", "motion.speed_mps=1"]
    assert apply_overrides(Scenario(), pair) == apply_overrides(Scenario(), pair[::-1])
    assert apply_overrides(Scenario(), []) == Scenario()


def test_override_values_parse_as_toml() -> None:
    assert parse_override("arena.vertices=[[0,0],[3,0],[0,3]]") == (
        "arena.vertices",
        [[0, 0], [3, 0], [0, 3]],
    )
    assert parse_override("motion.protect_neighbours=true") == ("motion.protect_neighbours", True)
    assert parse_override(" routing.step_rule = fixed ") == ("routing.step_rule", "fixed")
    assert parse_override('name="x-1"') == ("name", "x-1")
    s = apply_overrides(Scenario(), ["arena.vertices=[[0,0],[3,0],[0,3]]", "motion.speed_mps=1"])
    assert s.arena().area == pytest.approx(4.5)
    assert s.motion.speed_mps == 1.0 and isinstance(s.motion.speed_mps, float)


def test_builders() -> None:
    s = Scenario()
    a, phi, f, ch = s.arena(), s.density(), s.sensing(), s.channel()
    assert isinstance(a, Arena) and a.area == pytest.approx(4.0)
    assert isinstance(phi, GaussianMixture) and isinstance(f, Sensing)
    assert isinstance(ch, Channel) and (ch.inner_m, ch.outer_m) == (0.3, 0.6)
    n = 400
    g = (np.arange(n) + 0.5) * 2.0 / n
    q = np.stack(np.meshgrid(g, g), axis=-1)
    assert phi(q).sum() * (2.0 / n) ** 2 == pytest.approx(0.644, abs=1e-3)  # the paper's 0.64
    assert s.access_points().shape == (2, 2)


def test_sections_are_frozen_keyword_only_and_validate_on_replace() -> None:
    s = Scenario()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.motion.speed_mps = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        MotionConfig(0.2)  # type: ignore[misc]
    with pytest.raises(ScenarioError, match=r"motion\.speed_mps=-1 must be > 0"):
        dataclasses.replace(s.motion, speed_mps=-1)
    with pytest.raises(ScenarioError, match=r"motion\.trust_region_m=0\.01 exceeds"):
        dataclasses.replace(s, motion=dataclasses.replace(s.motion, trust_region_m=0.01))
    fast = dataclasses.replace(s, motion=dataclasses.replace(s.motion, speed_mps=0.5))
    assert fast.motion.speed_mps == 0.5 and s.motion.speed_mps == 0.1
    assert hash(s) == hash(Scenario())


def test_numpy_inputs_are_normalised() -> None:
    r = RobotsConfig(count=2, positions=np.array([[0.5, 0.5], [1.5, 1.5]]))
    assert r.positions == ((0.5, 0.5), (1.5, 1.5))
    assert isinstance(r.positions[0][0], float)


def test_from_dict_does_not_mutate_input() -> None:
    data = {"robots": {"positions": [[0.6, 1.3], [1.0, 0.3]]}, "motion": {"speed_mps": 0.2}}
    before = copy.deepcopy(data)
    from_dict(data)
    assert data == before


def test_unsafe_margin_needs_opt_in() -> None:
    with pytest.raises(ScenarioError, match=r"allow_unsafe_margin"):
        apply_overrides(Scenario(), ["motion.safety_margin_m=0.05"])
    s = apply_overrides(
        Scenario(), ["motion.safety_margin_m=0.05", "robot.allow_unsafe_margin=true"]
    )
    assert s.motion.safety_margin_m == 0.05


ERRORS = [
    (["motion.sped_mps=1"], r"unknown key motion\.sped_mps; did you mean motion\.speed_mps\?"),
    (["motoin.speed_mps=1"], r"unknown section \[motoin\]; did you mean \[motion\]\?"),
    (["motion.inner_m=1"], r"did you mean channel\.inner_m\?"),
    (["motion.speed_mps=true"], r"motion\.speed_mps=true must be a number, got boolean"),
    (["motion.speed_mps=[1]"], r"motion\.speed_mps=\[1\] must be a number, got list"),
    (["motion.protect_neighbours=1"], r"protect_neighbours=1 must be true or false"),
    (["robots.count=2.0"], r"robots\.count=2\.0 must be an integer, got float"),
    (["motion.speed_mps=0"], r"motion\.speed_mps=0 must be > 0"),
    (["motion.control_period_s=-0.01"], r"motion\.control_period_s=-0\.01 must be > 0"),
    (["channel.inner_m=0"], r"channel\.inner_m=0 must be > 0"),
    (["channel.outer_m=0.3"], r"channel\.outer_m=0\.3 must exceed channel\.inner_m=0\.3"),
    (["robots.count=0"], r"robots\.count=0 must be >= 1"),
    (["density.weights=[0.5, 0]"], r"density\.weights\[1\]=0 must be > 0"),
    (["density.covariances=[[[1,2],[2,1]],[[2,0],[0,9]]]"], r"covariances\[0\].*positive def"),
    (["density.covariances=[[[1,0],[1,1]],[[2,0],[0,9]]]"], r"covariances\[0\].*symmetric"),
    (["trace.stride=0"], r"trace\.stride=0 must be >= 1"),
    (["arena.vertices=[[0,0],[0,2],[2,2],[2,0]]"], r"arena\.vertices must be counter-clockwise"),
    (["arena.vertices=[[0,0],[2,0],[1,0.5],[2,2],[0,2]]"], r"arena\.vertices.*convex"),
    (
        ["motion.trust_region_m=0.002"],
        r"^motion\.trust_region_m=0\.002 exceeds motion\.speed_mps\*motion\.control_period_s"
        r"=0\.001$",
    ),
    (
        ["physics.timestep_s=0.003"],
        r"control_period_s=0\.01 is not an integer multiple of "
        r"physics\.timestep_s=0\.003",
    ),
    (["physics.timestep_s=0.004"], r"not an integer multiple"),
    (
        ["robots.count=3", "robots.positions=[[0.5,0.5],[1.5,1.5]]"],
        r"robots\.positions.*has 2 "
        r"entries, robots\.count=3",
    ),
    (["robots.headings_rad=[0, 1]"], r"robots\.headings_rad=\[0, 1\] has 2 entries"),
    (
        ["robots.positions=[[0.5,0.5],[2.5,1.5]]"],
        r"robots\.positions\[1\]=\[2\.5, 1\.5\] is "
        r"outside the arena",
    ),
    (["robots.positions=[[0.5,0.5],[1.5,0.05]]"], r"robots\.positions\[1\].* from a wall"),
    (
        ["robots.positions=[[0.5,0.5],[0.6,0.55]]"],
        r"robots\.positions\[0\]=\[0\.5, 0\.5\] and "
        r"robots\.positions\[1\]=\[0\.6, 0\.55\] are 0\.1118 m apart, less than 2\*motion\."
        r"safety_margin_m=0\.16",
    ),
    (
        ["robots.positions=[[0.5,0.5],[1.45,1.0]]"],
        r"robots\.positions\[1\].* from access "
        r"point 1, inside motion\.ap_keepout_m=0\.105",
    ),
    (["robots.count=30"], r"robot 0 and robot 1 in the default start \(robots\.count=30"),
    (["robots.ring_radius_m=0.1"], r"robots\.ring_radius_m=0\.1\).* inside motion\.ap_keepout"),
    (
        ["motion.safety_margin_m=0.06"],
        r"motion\.safety_margin_m=0\.06 is less than robot\."
        r"body_radius_m\+robot\.lookahead_m=0\.065",
    ),
    (["motion.ap_keepout_m=0.09"], r"motion\.ap_keepout_m=0\.09 is less than"),
    (
        ["routing.step_rule=scaeld"],
        r'routing\.step_rule="scaeld" must be one of fixed, scaled; '
        r"did you mean scaled\?",
    ),
    (["access_points.positions=[]"], r"access_points\.positions=\[\] must hold at least one"),
    (["access_points.positions=[[0.6, 1.0], [1.99, 1.0]]"], r"access_points\.positions\[1\]"),
    (["motion.hessian_max=1e-3"], r"motion\.hessian_max=0\.001 must be >= motion\.hessian_min"),
    (["run.duration_s=nan"], r"run\.duration_s=nan must be finite"),
    (["name=a/b"], r'name="a/b" must be letters'),
    (["seed=-1"], r"seed=-1 must be >= 0"),
    (["motion.speed_mps"], r"must be section\.key=value"),
    (["motion=1"], r"names the section \[motion\]"),
    (["a.b.c=1"], r"must be section\.key=value"),
]


@pytest.mark.parametrize(("overrides", "pattern"), ERRORS)
def test_bad_values_raise_one_line_scenario_error(overrides: list[str], pattern: str) -> None:
    with pytest.raises(ScenarioError, match=pattern) as info:
        apply_overrides(Scenario(), overrides)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


def test_error_carries_path() -> None:
    with pytest.raises(ScenarioError) as info:
        apply_overrides(Scenario(), ["motion.speed_mps=-2"])
    assert info.value.path == "motion.speed_mps"


def test_file_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[motion]\nspeed_mps = \n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: invalid TOML"):
        load_scenario(bad)
    bad.write_text("[motoin]\nspeed_mps = 0.2\n")
    with pytest.raises(ScenarioError, match=r"unknown section \[motoin\]"):
        load_scenario(str(bad))
    bad.write_text("speed_mps = 0.2\n")
    with pytest.raises(ScenarioError, match=r"unknown key speed_mps; did you mean motion\."):
        load_scenario(bad)
    bad.write_text("motion = 0.2\n")
    with pytest.raises(ScenarioError, match=r"motion=0\.2 must be a table \[motion\]"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match=r"scenario file not found: .*nope\.toml"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match=r"is a directory"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError, match=r"unknown scenario 'guarded-slwo'; did you mean "):
        load_scenario("guarded-slwo")


def test_file_overrides_defaults_and_is_named_after_stem(tmp_path: Path) -> None:
    f = tmp_path / "my run.toml"
    f.write_text("[motion]\nspeed_mps = 0.2\n[robots]\ncount = 10\n")
    s = load_scenario(f)
    assert s.name == "my-run" and s.motion.speed_mps == 0.2 and s.robots.count == 10
    assert dataclasses.replace(s, name="paper-slow") == apply_overrides(
        Scenario(), ["motion.speed_mps=0.2", "robots.count=10"]
    )


def test_check_speed_supported() -> None:
    # e-puck wheels (r = 20.5 mm, b = 53 mm), d = 30 mm, 40 rad/s: 0.6147 m/s in any direction.
    s = load_scenario("paper-fast")
    kw = dict(wheel_radius_m=0.0205, wheel_speed_max_radps=40.0, axle_m=0.053)
    v = check_speed_supported(s, **kw)
    assert v == pytest.approx(0.0205 * 40 / math.sqrt(1 + (0.053 / 0.06) ** 2))
    with pytest.raises(ScenarioError, match=r"motion\.speed_mps=0\.5 exceeds"):
        check_speed_supported(s, **{**kw, "wheel_speed_max_radps": 30.0})


def test_feasible_start_accepts_the_paper_start() -> None:
    check_feasible_start(Scenario())


def test_feasible_start_names_an_isolated_robot() -> None:
    # robot 2 is 1.2 m from everybody: no link, so no route to an AP
    s = from_dict({"robots": {"positions": [[0.45, 1.0], [0.75, 1.0], [1.85, 1.85]]}})
    with pytest.raises(ScenarioError, match=r"robots\.positions.*robots \[2\]"):
        check_feasible_start(s)


def test_scenario_imports_neither_mujoco_nor_rerun() -> None:
    code = (
        "import sys, covcomm.scenario, covcomm.cli; "
        "bad = {'mujoco', 'rerun'} & set(sys.modules); assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


def test_a_new_speed_keeps_the_papers_trust_region() -> None:
    """σ = αΔt (the paper's choice) follows --set motion.speed_mps or control_period_s."""
    slow = load_scenario("paper-slow")
    assert apply_overrides(slow, ["motion.speed_mps=0.09"]).motion.trust_region_m == (
        pytest.approx(0.0009, rel=1e-12)
    )
    fast = apply_overrides(load_scenario("paper-fast"), ["motion.control_period_s=0.02"])
    assert fast.motion.trust_region_m == pytest.approx(0.5 * 0.02, rel=1e-12)
    both = apply_overrides(slow, ["motion.trust_region_m=0.0005", "motion.speed_mps=0.09"])
    assert both.motion.trust_region_m == 0.0005  # set with it: the given σ
    smaller = apply_overrides(slow, ["motion.trust_region_m=0.0005"])
    assert apply_overrides(smaller, ["motion.speed_mps=0.2"]).motion.trust_region_m == 0.0005
    with pytest.raises(ScenarioError, match=r"motion\.trust_region_m=0\.001 exceeds"):
        apply_overrides(smaller, ["motion.trust_region_m=0.001", "motion.speed_mps=0.09"])
