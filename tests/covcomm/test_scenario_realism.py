"""Tests of the realism keys of a scenario: robot presets, [localization], [actuation], the
[physics] friction and ranges, the remedies; defaults that change nothing; one-line errors."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from covcomm.cli import main
from covcomm.scenario import (
    PRESETS,
    Scenario,
    ScenarioError,
    apply_overrides,
    dump_toml,
    from_dict,
    load_scenario,
    to_dict,
)


def test_defaults_are_off() -> None:
    s = Scenario()
    assert s.robot.preset == "epuck-fast"
    assert (s.robot.lookahead_m, s.robot.body_radius_m) == (0.03, 0.035)
    assert s.localization.noise_std_m == 0 and s.localization.heading_noise_std_rad == 0
    assert not s.localization.enabled
    assert s.actuation.latency_s == 0 and s.actuation.tracker_period_s is None
    assert s.actuation.wheel_noise_std_radps == 0 and s.actuation.wheel_radius_mismatch == 0
    assert s.physics.friction == 1.0 and not s.physics.randomized
    m = s.motion
    assert not (m.latency_margin or m.braking_friction_limited or m.predict_latency)
    assert m.localization_margin_sigmas == 0 and not s.tracking.predict_heading


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_give_their_geometry(name: str) -> None:
    p = PRESETS[name]
    s = from_dict(
        {
            "robot": {"preset": name},
            "motion": {"safety_margin_m": 0.12, "ap_keepout_m": 0.16},
            "robots": {"ring_radius_m": 0.3},
        }
    )
    assert (s.robot.lookahead_m, s.robot.body_radius_m) == (p.lookahead_m, p.body_radius_m)
    again = from_dict(tomllib.loads(dump_toml(s)))
    assert again == s and again.robot.preset == name


def test_preset_values_can_be_overridden() -> None:
    s = from_dict({"robot": {"preset": "epuck", "lookahead_m": 0.035}})
    assert (s.robot.lookahead_m, s.robot.body_radius_m) == (0.035, 0.037)


def test_set_preset_rederives_geometry_unless_set_too() -> None:
    base = load_scenario("paper-slow")
    s = apply_overrides(base, ["robot.preset=epuck"])
    assert (s.robot.preset, s.robot.body_radius_m, s.robot.lookahead_m) == ("epuck", 0.037, 0.03)
    kept = apply_overrides(base, ["robot.preset=epuck", "robot.body_radius_m=0.036"])
    assert kept.robot.body_radius_m == 0.036
    custom = apply_overrides(base, ["robot.lookahead_m=0.035"])
    assert apply_overrides(custom, ["robot.preset=epuck"]).robot.lookahead_m == 0.035
    back = apply_overrides(s, ["robot.preset=epuck-fast"])
    assert back == base


def test_unknown_preset_is_one_line() -> None:
    with pytest.raises(ScenarioError, match=r'robot\.preset="epuk" must be one of epuck-fast, '
                       r"epuck, gritsbot, gternal; did you mean epuck\?") as e:  # fmt: skip
        apply_overrides(load_scenario("paper-slow"), ["robot.preset=epuk"])
    assert e.value.path == "robot.preset"


def test_gritsbot_needs_a_larger_margin_and_says_so() -> None:
    with pytest.raises(
        ScenarioError,
        match=r"motion\.safety_margin_m=0\.08 is less than robot\.body_radius_m\+"
        r'robot\.lookahead_m=0\.105 \(robot\.preset="gritsbot"\)',
    ):
        apply_overrides(load_scenario("paper-slow"), ["robot.preset=gritsbot"])


@pytest.mark.parametrize(
    ("sets", "pattern"),
    [
        (
            ["actuation.latency_s=0.003"],
            r"actuation\.latency_s=0\.003 is not a multiple of "
            r"physics\.timestep_s=0\.002",
        ),  # fmt: skip
        (["actuation.latency_s=-0.01"], r"actuation\.latency_s=-0\.01 must be >= 0"),
        (["actuation.latency_s=2.0"], r"actuation\.latency_s=2(\.0)? must be <= 1"),
        (
            ["actuation.tracker_period_s=0.033"],
            r"actuation\.tracker_period_s=0\.033 is not a "
            r"multiple",
        ),  # fmt: skip
        (["actuation.tracker_period_s=0"], r"actuation\.tracker_period_s=0 must be > 0"),
        (["actuation.wheel_radius_mismatch=0.3"], r"wheel_radius_mismatch=0\.3 must be in"),
        (["localization.noise_std_m=-1e-3"], r"localization\.noise_std_m=-0\.001 must be >= 0"),
        (["physics.friction=0"], r"physics\.friction=0 must be in \[0\.05, 2\]"),
        (["physics.friction_range=[0.6]"], r"physics\.friction_range=\[0\.6\] must be \[lo, hi\]"),
        (["physics.friction_range=[0.8, 0.4]"], r"friction_range=\[0\.8, 0\.4\] must be"),
        (["physics.mass_scale_range=[0.1, 1]"], r"mass_scale_range=\[0\.1, 1\] must be"),
        (["physics.caster_friction_range=[-1, 0.1]"], r"caster_friction_range=\[-1, 0\.1\]"),
        (["motion.localization_margin_sigmas=-1"], r"localization_margin_sigmas=-1 must be >= 0"),
        (
            ["actuation.latency=0.01"],
            r"unknown key actuation\.latency; did you mean "
            r"actuation\.latency_s\?",
        ),  # fmt: skip
    ],
)
def test_bad_values_are_one_line(sets: list[str], pattern: str) -> None:
    with pytest.raises(ScenarioError, match=pattern):
        apply_overrides(load_scenario("guarded-fast"), sets)


def test_new_sections_round_trip() -> None:
    s = apply_overrides(
        load_scenario("guarded-fast"),
        [
            "actuation.latency_s=0.03",
            "actuation.tracker_period_s=0.034",
            "localization.noise_std_m=0.001",
            "physics.friction_range=[0.4, 0.8]",
            "physics.caster_friction_range=[0, 0.05]",
            "motion.latency_margin=true",
        ],
    )
    assert from_dict(tomllib.loads(dump_toml(s))) == s
    assert "tracker_period_s" not in to_dict(load_scenario("guarded-fast"))["actuation"]


# ---------------------------------------------------------------- the speed check, end to end


def _one_line(err: str) -> str:
    lines = [line for line in err.strip().splitlines() if line]
    assert len(lines) == 1, err
    return lines[0]


def test_epuck_cannot_run_paper_slow(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["run", "paper-slow", "--set", "robot.preset=epuck", "--out", "out"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert 'robot.preset="epuck"' in line
    assert "motion.speed_mps=0.1 exceeds 0.09654 m/s" in line
    assert not (tmp_path / "out").exists()


def test_epuck_runs_at_its_reachable_speed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["run", "paper-slow", "--set", "robot.preset=epuck", "--set", "motion.speed_mps=0.09"]
    argv += ["--set", "motion.trust_region_m=0.0009", "--set", "trace.enabled=false"]
    assert main([*argv, "--duration", "0.1", "--out", "out", "--quiet"]) == 0
    scenario = tomllib.loads((tmp_path / "out" / "scenario.toml").read_text())
    assert scenario["robot"] == {
        "preset": "epuck",
        "lookahead_m": 0.03,
        "body_radius_m": 0.037,
        "allow_unsafe_margin": False,
    }
