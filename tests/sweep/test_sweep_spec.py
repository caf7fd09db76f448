"""The sweep file: one-line errors before anything runs, run ids, and the runs it plans."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from covcomm.cli import main
from covcomm.scenario import apply_overrides, load_scenario
from covcomm.sweep import SweepError, load_sweep, parse_sweep
from covcomm.sweep.ids import key_labels, value_tokens
from covcomm.sweep.spec import toml_value

HEAD = 'scenario = "paper-slow"\nworld = "kinematic"\n'

# (sweep file text, a pattern the one error line must contain)
BAD = [
    (HEAD + "seeds = 0\n", r"seeds=0 must be a count >= 1"),
    (HEAD + "seeds = []\n", r"seeds=\[\] must be a count >= 1 or a non-empty list"),
    (HEAD + "seeds = [1, 1]\n", r"seeds=\[1, 1\] must be .* distinct"),
    (HEAD + "seeds = [-1]\n", r"seeds=\[-1\] must be"),
    (HEAD + "seeds = 2.5\n", r"seeds=2\.5 must be"),
    (HEAD + "seeds = true\n", r"seeds=true must be"),
    (HEAD + "sedes = 3\n", r"unknown key sedes; did you mean seeds\?"),
    ('world = "kinematic"\n', r"scenario is missing"),
    ('scenario = "paper-slow"\n', r"world is missing"),
    (HEAD.replace("kinematic", "gazebo"), r'world="gazebo" must be one of kinematic, mujoco'),
    (HEAD.replace("paper-slow", "paper-slwo"), r"unknown scenario 'paper-slwo'; did you mean"),
    (HEAD.replace("paper-slow", "nothere.toml"), r"scenario file not found: .*nothere\.toml"),
    (HEAD + "duration_s = -1\n", r"duration_s=-1 must be a positive number"),
    (HEAD + 'duration_s = "5"\n', r'duration_s="5" must be a positive number'),
    (HEAD + '[grid]\n"motion.sped_mps" = [0.1]\n', r"\[grid\] unknown key motion\.sped_mps"),
    (HEAD + '[grid]\n"motoin.speed_mps" = [0.1]\n', r"unknown section \[motoin\]"),
    (HEAD + '[grid]\n"motion.speed_mps" = []\n', r"motion\.speed_mps=\[\] must be a non-empty"),
    (HEAD + '[grid]\n"motion.speed_mps" = 0.1\n', r"motion\.speed_mps=0\.1 must be a non-empty"),
    (HEAD + '[grid]\n"motion.speed_mps" = [0.1, 0.1]\n', r"motion\.speed_mps lists 0\.1 twice"),
    (HEAD + "[grid]\nseed = [1, 2]\n", r"\[grid\] seed: seeds are given by seeds"),
    (HEAD + "[set]\nseed = 3\n", r"\[set\] seed: seeds are given by seeds"),
    (
        HEAD
        + '[grid]\n"motion.speed_mps" = [0.1, 0.05]\n[set]\n"motion.trust_region_m" = 0.0008\n',
        r"\[grid\] point motion\.speed_mps=0\.05: motion\.trust_region_m=0\.0008 exceeds "
        r"motion\.speed_mps",
    ),
    (
        HEAD + '[grid]\n"motion.protect_neighbours" = [true, 1]\n',
        r"point motion\.protect_neighbours=1: motion\.protect_neighbours=1 must be true or false",
    ),
    (HEAD + '[set]\n"motion.speed_mps" = "fast"\n', r'\[set\]: motion\.speed_mps="fast" must be'),
    (
        HEAD + '[grid]\n"routing.margin" = [0.0]\n[set]\n"routing.margin" = 0.1\n',
        r"routing\.margin is in both \[grid\] and \[set\]",
    ),
    (
        HEAD + 'duration_s = 2\n[set]\n"run.duration_s" = 3.0\n',
        r"run\.duration_s is in \[set\] and given as duration_s",
    ),
    (
        HEAD + '[grid]\n"motion.speed_mps" = [0.1]\n[grid.motion]\nspeed_mps = [0.2]\n',
        r"\[grid\] motion\.speed_mps is given twice",
    ),
    (HEAD + "[grid]\nmotion = 3\n", r"\[grid\] motion names the section \[motion\]; give"),
    (HEAD + "[set]\nmotion = 3\n", r"\[set\] motion names the section \[motion\]; give"),
    (HEAD + "grid = 3\n", r"grid=3 must be a table"),
    (HEAD + '[grid]\n"robots.count" = [1979-05-27]\n', r"1979-05-27 is not a scenario value"),
    (HEAD + "x = [\n", r"invalid TOML"),
]


@pytest.mark.parametrize(("text", "pattern"), BAD)
def test_a_bad_sweep_file_exits_2_with_one_line_and_writes_nothing(
    text: str, pattern: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    sweep = tmp_path / "bad.toml"
    sweep.write_text(text)
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--quiet"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"error: {sweep}: ")
    assert re.search(pattern, lines[0]), lines[0]
    assert not out.exists()


def test_bad_options_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep = tmp_path / "ok.toml"
    sweep.write_text(HEAD)
    out = tmp_path / "o"

    def error(*args: str) -> str:
        assert main(["sweep", *args]) == 2
        lines = capsys.readouterr().err.splitlines()
        assert len(lines) == 1, lines
        return lines[0]

    assert "argument --workers: 0 must be >= 1" in error(str(sweep), "--workers", "0")
    assert "--workers is for local workers" in error(
        str(sweep), "--out", str(out), "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"
    )
    assert "--scheduler localhost must be an address tcp://HOST:PORT" in error(
        str(sweep), "--out", str(out), "--scheduler", "localhost"
    )
    assert f"sweep file {tmp_path / 'missing.toml'} not found" in error(
        str(tmp_path / "missing.toml"), "--out", str(out)
    )
    assert not out.exists()
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert "exists and is not a sweep directory" in error(str(sweep), "--out", str(busy))
    assert sorted(p.name for p in busy.iterdir()) == ["notes.txt"]


def test_a_scenario_path_is_relative_to_the_sweep_file(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text("[motion]\ntrust_region_m = 0.0005\n")
    (tmp_path / "sub" / "s.toml").write_text('scenario = "mine.toml"\nworld = "mujoco"\n')
    sweep = load_sweep(tmp_path / "sub" / "s.toml")
    (run,) = sweep.runs
    assert run.id == "seed=0" and run.scenario.name == "mine"
    assert run.scenario.motion.trust_region_m == 0.0005


def test_every_run_is_the_base_then_set_then_duration_then_grid_then_seed() -> None:
    text = HEAD + (
        "duration_s = 2.5\nseeds = [7, 3]\n"
        '[grid]\n"motion.speed_mps" = [0.2, 0.1]\n'
        '[grid.routing]\nstep_rule = ["fixed", "scaled"]\n'
        '[set]\n"run.stop_when_converged" = false\n"trace.enabled" = false\n'
    )
    sweep = parse_sweep(text)
    assert sweep.grid_keys == ("motion.speed_mps", "routing.step_rule")
    assert [r.id for r in sweep.runs] == [
        f"speed_mps={v},step_rule={rule},seed={s}"
        for v in ("0.2", "0.1")
        for rule in ("fixed", "scaled")
        for s in (7, 3)
    ]
    base = load_scenario("paper-slow")
    for run in sweep.runs:
        grid = dict(run.grid)
        want = apply_overrides(
            base,
            [
                "run.stop_when_converged=false",
                "trace.enabled=false",
                "run.duration_s=2.5",
                f"motion.speed_mps={grid['motion.speed_mps']}",
                f"routing.step_rule={grid['routing.step_rule']}",
                f"seed={run.seed}",
            ],
        )
        assert run.scenario == want
    assert len({r.id for r in sweep.runs}) == len(sweep.runs) == 8


def test_run_ids_are_filesystem_safe_unique_and_stable() -> None:
    assert key_labels(["motion.speed_mps", "robot.speed_mps", "seed_x.y"]) == {
        "motion.speed_mps": "motion.speed_mps",
        "robot.speed_mps": "robot.speed_mps",
        "seed_x.y": "y",
    }
    tokens = value_tokens([0.1, 1, 1.0, -0.5, 1e-05, False, "a b", "a/b", "x" * 40, [[0, 1]]])
    assert tokens[:6] == ["0.1", "1", "1.0", "-0.5", "1e-05", "false"]
    # "a b" and "a/b" would both be "a-b": both get a digest of their value
    assert tokens[6].startswith("a-b~") and tokens[7].startswith("a-b~") and tokens[6] != tokens[7]
    assert tokens[8].startswith("h") and len(tokens[8]) == 9
    assert tokens[9].startswith("h") and len(tokens[9]) == 9
    assert len(set(tokens)) == len(tokens)
    for t in tokens:
        assert all(c.isalnum() or c in "._+-~" for c in t), t
    # stable: a value's text does not depend on its neighbours or its place
    assert value_tokens([[[0, 1]], 3])[0] == tokens[9]
    a = parse_sweep(HEAD + '[grid]\n"routing.margin" = [0.0, 0.002]\n')
    b = parse_sweep(HEAD + '[grid]\n"routing.margin" = [0.005, 0.002, 0.0]\n')
    assert {r.id for r in a.runs} <= {r.id for r in b.runs}


def test_toml_value_round_trips() -> None:
    for v in (0.1, 1e-05, -3, True, 'fi"x\\ed\n', [[0.5, 1.0], [2, 3]], float("inf")):
        assert tomllib.loads(f"v = {toml_value(v)}")["v"] == v


def test_no_run_is_started_for_a_bad_grid_point(tmp_path: Path) -> None:
    # the bad value is the last grid point: it is still found before any run starts
    text = (
        HEAD
        + '[grid]\n"motion.speed_mps" = [0.1, 0.2, 0.05]\n[set]\n"motion.trust_region_m" = 0.0008\n'
    )
    with pytest.raises(SweepError, match=r"point motion\.speed_mps=0\.05") as e:
        parse_sweep(text, source="s.toml")
    assert e.value.path == "motion.trust_region_m"  # the field the scenario's check blames


@pytest.mark.parametrize(
    "path", sorted((Path(__file__).resolve().parents[2] / "benchmarks" / "sweeps").glob("*.toml"))
)
def test_committed_sweep_files_load(path: Path) -> None:
    """The sweeps behind the README's tables are valid: every grid point over seeds of a 1 mm
    start jitter, each seed its own start — ten for the built-ins' ensembles, five for the
    other grids (realism, communication, the tracker period), as many as the file says for the
    robust controller's verdict (docs/robust.md states each cell's count); the generalisation
    sweeps draw a scenario and start per seed from a family (ten seeds), the kinematic ones
    with packet traffic on; the robust controller's family sweeps are the MuJoCo ones' draws."""
    sweep = load_sweep(path)
    # a scenario family: a draw per seed (the robust controller's family sweeps draw the same)
    family = path.name.startswith(("generalisation-", "robust-family-"))
    if family:
        seeds = 10
        kinematic = path.stem.endswith("-kinematic")
        assert all(run.scenario.traffic.enabled == kinematic for run in sweep.runs)
    else:
        seeds = 10 if path.name.startswith(("paper-", "guarded-")) else 5
    if path.name.startswith("robust-"):
        seeds = len(sweep.seeds)
        assert seeds >= 2
    points = len(sweep.runs) // seeds
    assert len(sweep.runs) == points * seeds and points >= 1
    starts = {run.scenario.initial_positions().tobytes() for run in sweep.runs}
    assert len(starts) == seeds  # every seed its own start, the same at every grid point
    if not family:
        assert all(run.scenario.robots.start_jitter_m == 0.001 for run in sweep.runs)


@pytest.mark.parametrize("family", ["paper", "robots", "irregular", "teams", "sparse"])
def test_robust_family_sweeps_draw_the_generalisation_scenarios(family: str) -> None:
    """docs/robust.md compares robust with guarded seed by seed: the same draws."""
    root = Path(__file__).resolve().parents[2] / "benchmarks" / "sweeps"
    robust = load_sweep(root / f"robust-family-{family}-mujoco.toml")
    other = load_sweep(root / f"generalisation-{family}-mujoco.toml")
    theirs = {run.seed: run.scenario for run in other.runs}
    assert sorted(run.seed for run in robust.runs) == sorted(theirs)
    for run in robust.runs:
        assert run.scenario.controller == "robust"
        mine, same = run.scenario, theirs[run.seed]
        np.testing.assert_array_equal(mine.initial_positions(), same.initial_positions())
        np.testing.assert_array_equal(mine.arena().vertices, same.arena().vertices)
        np.testing.assert_array_equal(mine.access_points(), same.access_points())
        assert mine.run.duration_s == same.run.duration_s and mine.n_robots == same.n_robots
