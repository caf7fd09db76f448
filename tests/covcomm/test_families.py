"""Scenario families: valid, seeded draws; covcomm show --family; sweep files with a family."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from covcomm.cli import main
from covcomm.density import phi_mass
from covcomm.scenario import ScenarioError, check_feasible_start, from_dict, load_scenario
from covcomm.scenario.families import draw_family, family, family_names
from covcomm.sweep import parse_sweep


def test_builtin_families_registered() -> None:
    assert set(family_names()) >= {"paper", "teams", "irregular", "sparse", "robots"}


@pytest.mark.parametrize("name", ["paper", "teams", "irregular", "sparse", "robots"])
def test_draws_are_valid_seeded_and_within_the_ranges(name: str) -> None:
    for seed in (0, 1, 2):
        s = draw_family(name, seed)
        assert s == draw_family(name, seed) and s.seed == seed
        check_feasible_start(s)  # routes with every c_i >= 0 at the start
        n, k = s.n_robots, s.n_access_points
        if name == "teams":
            assert 20 <= n <= 60 and k == max(1, round(n / 7))
            area = s.arena().area
            assert area == pytest.approx(n * 4.0 / 14.0, rel=1e-6)
        elif name == "irregular":
            assert 12 <= n <= 24 and 2 <= k <= 4 and 5 <= len(s.arena.vertices) <= 8
        elif name == "sparse":
            assert 12 <= n / k <= 15
        if name in ("teams", "irregular", "sparse"):  # the paper's ∫φ per robot
            assert phi_mass(s.arena(), s.density()) / n == pytest.approx(0.6443258628 / 14, 1e-6)
    assert draw_family(name, 0) != draw_family(name, 1)


def test_robots_family_cycles_the_presets_with_a_supported_speed() -> None:
    presets = [draw_family("robots", seed).robot.preset for seed in range(3)]
    assert presets == ["epuck-fast", "epuck", "gritsbot"]
    grits = draw_family("robots", 2)
    assert grits.motion.speed_mps <= 0.138 and grits.motion.safety_margin_m >= 0.105


def test_family_parameters_checked() -> None:
    with pytest.raises(ScenarioError, match=r"unknown key family.robts of family 'teams'; did "):
        draw_family("teams", 0, {"robts": [20, 30]})
    s = draw_family("teams", 0, {"robots": [20, 22]})
    assert 20 <= s.n_robots <= 22
    with pytest.raises(ScenarioError, match=r'family="team" is not a scenario family; did you'):
        family("team")


def test_show_family_prints_toml_that_runs(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    assert main(["show", "--family", "irregular", "--seed", "4"]) == 0
    text = capsys.readouterr().out
    assert from_dict(tomllib.loads(text)) == draw_family("irregular", 4)
    f = tmp_path / "drawn.toml"
    f.write_text(text)
    assert load_scenario(f) == draw_family("irregular", 4)
    out = tmp_path / "run"
    assert main(["run", str(f), "--world", "kinematic", "--duration", "0.05", "--out", str(out),
                 "--no-figures", "--quiet"]) == 0  # fmt: skip
    assert main(["show"]) == 2


def test_sweep_file_with_a_family_draws_one_scenario_per_seed() -> None:
    sweep = parse_sweep(
        'family = "teams"\nworld = "kinematic"\nduration_s = 0.5\nseeds = 3\n'
        '[grid]\ncontroller = ["guarded", "lloyd"]\n'
    )
    assert len(sweep.runs) == 6 and sweep.scenario == "family teams"
    lloyd = {r.seed: r.scenario for r in sweep.runs if dict(r.grid)["controller"] == "lloyd"}
    for seed, s in lloyd.items():
        drawn = draw_family("teams", seed)
        assert (s.arena, s.density, s.access_points) == (drawn.arena, drawn.density,
                                                         drawn.access_points)  # fmt: skip
        assert np.array_equal(s.initial_positions(), drawn.initial_positions())
        assert s.controller == "lloyd" and s.run.duration_s == 0.5
    assert lloyd[0].arena != lloyd[1].arena
    with_params = parse_sweep(
        'world = "kinematic"\nseeds = 2\n[family]\nname = "teams"\nrobots = [20, 21]\n'
    )
    assert all(20 <= r.scenario.n_robots <= 21 for r in with_params.runs)
    with pytest.raises(ScenarioError, match="give scenario or family, not both"):
        parse_sweep('scenario = "paper-slow"\nfamily = "teams"\nworld = "kinematic"\n')
    with pytest.raises(ScenarioError, match=r"unknown key family.robts of family 'teams'"):
        parse_sweep('world = "kinematic"\n[family]\nname = "teams"\nrobts = [20, 21]\n')
