"""Tests of the covcomm command line: bad input exits 2 with one line and creates nothing."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
import types
from pathlib import Path
from typing import Any

import pytest

from covcomm.cli import main
from covcomm.run import RunFailed
from covcomm.rundir import claim, default_run_dir
from covcomm.scenario import BUILTINS, ScenarioError, from_dict, load_scenario

REPO = Path(__file__).resolve().parents[2]

# (file contents, a pattern the one error line must contain)
BAD_FILES = [
    ("[motoin]\nspeed_mps = 0.2\n", r"unknown section \[motoin\]; did you mean \[motion\]"),
    ("[motion]\nsped_mps = 0.2\n", r"unknown key motion\.sped_mps; did you mean motion\.speed_mps"),
    ("nmae = 'x'\n", r"unknown key nmae; did you mean name"),
    ("[motion]\nspeed_mps = 'fast'\n", r'motion\.speed_mps="fast" must be a number'),
    ("[motion]\nprotect_neighbours = 1\n", r"motion\.protect_neighbours=1 must be true or false"),
    ("[motion]\nspeed_mps = -0.1\n", r"motion\.speed_mps=-0\.1 must be > 0"),
    (
        "[motion]\ntrust_region_m = 0.01\n",
        r"motion\.trust_region_m=0\.01 exceeds motion\.speed_mps",
    ),
    (
        "[physics]\ntimestep_s = 0.003\n",
        r"motion\.control_period_s=0\.01 is not an integer multiple",
    ),
    ("[robots]\ncount = 0\n", r"robots\.count=0 must be >= 1"),
    ("[robots]\ncount = 2.5\n", r"robots\.count=2\.5 must be an integer"),
    ("[density]\nweights = [0.5, -0.5]\n", r"density\.weights\[1\]=-0\.5 must be > 0"),
    (
        "[density]\ncovariances = [[[2, 0], [0, 2]], [[2, 0], [0, -9]]]\n",
        r"density\.covariances\[1\]=.* positive definite",
    ),
    ("[arena]\nvertices = [[0, 0], [0, 2], [2, 2], [2, 0]]\n", r"arena\.vertices.*clockwise"),
    ("[arena]\nvertices = [[0, 0], [2, 0], [1, 1], [2, 2], [0, 2]]\n", r"arena\.vertices.*convex"),
    ("[channel]\nouter_m = 0.2\n", r"channel\.outer_m=0\.2 must exceed channel\.inner_m=0\.3"),
    ("[trace]\nstride = 0\n", r"trace\.stride=0 must be >= 1"),
    (
        "[robots]\ncount = 3\npositions = [[0.5, 0.5], [1.5, 1.5]]\n",
        r"robots\.positions=.* has 2 entries, robots\.count=3",
    ),
    (
        "[robots]\npositions = [[0.5, 0.5], [0.55, 0.5]]\n",
        r"robots\.positions\[0\]=\[0\.5, 0\.5\] and robots\.positions\[1\]=\[0\.55, 0\.5\] are "
        r"0\.05 m apart",
    ),
    ("[robots]\npositions = [[0.5, 0.5], [2.5, 0.5]]\n", r"robots\.positions\[1\].*outside"),
    ("[robots]\npositions = [[0.62, 1.0]]\n", r"robots\.positions\[0\].*motion\.ap_keepout_m"),
    ("[motion]\nsafety_margin_m = 0.05\n", r"motion\.safety_margin_m=0\.05 is less than robot\."),
    ("[routing]\nstep_rule = 'newton'\n", r'routing\.step_rule="newton" must be one of'),
    ("[motion]\nspeed_mps = \n", r"bad\.toml: invalid TOML"),
    ("motion = 3\n", r"motion=3 must be a table \[motion\]"),
]

# (--set values, pattern)
BAD_SETS = [
    (["motion.speed_mps=0"], r"motion\.speed_mps=0 must be > 0"),
    (["motion.speed_mps=abc"], r'motion\.speed_mps="abc" must be a number'),
    (["motion.speed_mps"], r"--set 'motion\.speed_mps' must be section\.key=value"),
    (["=1"], r"must be section\.key=value"),
    (["motion.speedmps=1"], r"unknown key motion\.speedmps; did you mean motion\.speed_mps"),
    (["physic.timestep_s=0.001"], r"unknown section \[physic\]; did you mean \[physics\]"),
    (["arena.vertices=[[0,0],[3,0]]"], r"arena\.vertices must be \(M>=3, 2\)"),
    (["arena.vertices=[[0,0],[0,3],[3,0]]"], r"arena\.vertices must be counter-clockwise"),
    (["robots.headings_rad=[0.0]"], r"robots\.headings_rad=\[0\] has 1 entries"),
    (["robots.count=30"], r"robot 0 and robot 1 in the default start .* apart"),
    (
        ["motion.speed_mps=0.5", "motion.trust_region_m=0.001", "motion.speed_mps=0.05"],
        r"trust_region_m=0\.001 exceeds",
    ),
    (["trace.enabled=yes"], r'trace\.enabled="yes" must be true or false'),
    (["seed=1.5"], r"seed=1\.5 must be an integer"),
    (["motion=1"], r"names the section \[motion\]"),
]


def _assert_one_error_line(err: str, pattern: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert re.search(pattern, lines[0]), (pattern, lines[0])
    assert "Traceback" not in err


@pytest.fixture
def workdir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("COVCOMM_DEBUG", raising=False)
    return tmp_path


@pytest.fixture
def fake_run(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """Replace covcomm.run by a recorder; the real one is not needed for CLI tests."""
    calls: list[dict[str, Any]] = []
    module = types.ModuleType("covcomm.run")

    def run_scenario(
        scenario: Any, *, world: str, out_dir: Path | None, runs_root: Path, force: bool,
        progress: bool, figures: bool, sinks: Any = (),
    ) -> Any:  # fmt: skip
        calls.append(
            dict(scenario=scenario, world=world, out_dir=out_dir, runs_root=runs_root,
                 force=force, progress=progress, figures=figures, sinks=list(sinks))
        )  # fmt: skip
        if out_dir is None:
            out_dir, _ = default_run_dir(runs_root, scenario.name, world)
        else:
            claim(out_dir, force=force)
        summary = {"scenario": scenario.name, "status": "complete"}
        return types.SimpleNamespace(summary=summary, out_dir=out_dir)

    module.run_scenario = run_scenario  # type: ignore[attr-defined]
    module.RunFailed = RunFailed  # type: ignore[attr-defined]
    monkeypatch.setattr("covcomm.summary.summary_table", lambda s: f"table of {s['scenario']}")
    monkeypatch.setitem(sys.modules, "covcomm.run", module)
    return calls


@pytest.mark.parametrize(("text", "pattern"), BAD_FILES)
def test_bad_scenario_file_exits_2(
    workdir: Path, text: str, pattern: str, capsys: pytest.CaptureFixture[str], fake_run: list
) -> None:
    (workdir / "bad.toml").write_text(text)
    rc = main(["run", "bad.toml", "--world", "kinematic", "--out", "out"])
    assert rc == 2
    _assert_one_error_line(capsys.readouterr().err, pattern)
    assert sorted(p.name for p in workdir.iterdir()) == ["bad.toml"]
    assert not fake_run


@pytest.mark.parametrize(("sets", "pattern"), BAD_SETS)
def test_bad_set_exits_2(
    workdir: Path, sets: list[str], pattern: str, capsys: pytest.CaptureFixture[str], fake_run: list
) -> None:
    argv = ["run", "paper-slow", "--world", "kinematic"]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 2
    _assert_one_error_line(capsys.readouterr().err, pattern)
    assert list(workdir.iterdir()) == []  # no runs/ directory
    assert not fake_run


@pytest.mark.parametrize(
    ("argv", "pattern"),
    [
        (["run", "paper-slwo"], r"unknown scenario 'paper-slwo'; did you mean paper-slow\?"),
        (["run", "missing.toml"], r"scenario file not found: missing\.toml"),
        (["run", "paper-slow", "--world", "gazebo"], r"invalid choice: 'gazebo'"),
        (["run", "paper-slow", "--duration", "soon"], r"--duration: invalid float value"),
        (["run", "paper-slow", "--duration", "-5"], r"run\.duration_s=-5 must be > 0"),
        (["run", "paper-slow", "--duration", "0"], r"run\.duration_s=0 must be > 0"),
        (["run", "paper-slow", "--bogus"], r"unrecognized arguments: --bogus"),
        (["run"], r"required: SCENARIO"),
        ([], r"required: COMMAND"),
        (["report", "no-such-run"], r"RUN_DIR no-such-run is not a directory"),
    ],
)
def test_bad_arguments_exit_2(
    workdir: Path, argv: list[str], pattern: str, capsys: pytest.CaptureFixture[str], fake_run: list
) -> None:
    assert main(argv) == 2
    _assert_one_error_line(capsys.readouterr().err, pattern)
    assert list(workdir.iterdir()) == []
    assert not fake_run


def test_out_dir_is_checked_before_anything(
    workdir: Path, capsys: pytest.CaptureFixture[str], fake_run: list
) -> None:
    (workdir / "full").mkdir()
    (workdir / "full" / "summary.json").write_text("{}")
    assert main(["run", "paper-slow", "--out", "full"]) == 2
    _assert_one_error_line(capsys.readouterr().err, r"--out full exists and is not empty")
    (workdir / "afile").write_text("")
    assert main(["run", "paper-slow", "--out", "afile"]) == 2
    _assert_one_error_line(capsys.readouterr().err, r"--out afile exists and is not a directory")
    assert main(["run", "paper-slow", "--out", "afile/sub"]) == 2
    _assert_one_error_line(capsys.readouterr().err, r"afile exists and is not a directory")
    assert not fake_run


def test_run_passes_resolved_scenario_and_defaults(
    workdir: Path, capsys: pytest.CaptureFixture[str], fake_run: list
) -> None:
    assert main(["run", "paper-fast"]) == 0
    (call,) = fake_run
    assert call["world"] == "mujoco"  # the default world
    assert call["scenario"] == load_scenario("paper-fast")
    assert call["progress"] is False  # stderr is not a TTY under capsys
    assert call["out_dir"] is None and call["runs_root"] == Path("runs")
    assert call["figures"] is True
    assert call["sinks"] == []  # no --live: nothing streamed
    (out,) = (workdir / "runs").iterdir()
    assert re.fullmatch(r"paper-fast-mujoco-\d{8}-\d{6}", out.name)
    # the result table, then the run directory on the last line
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed == ["table of paper-fast", str(out.relative_to(workdir))]
    # The same second again: a fresh directory, never the existing one.
    assert main(["run", "paper-fast"]) == 0
    assert len(list((workdir / "runs").iterdir())) == 2


def test_live_adds_the_streaming_sink(workdir: Path, fake_run: list) -> None:
    from covcomm.sinks import LiveTraceSink

    assert main(["run", "paper-fast", "--out", "a", "--quiet", "--live"]) == 0
    argv = ["run", "paper-fast", "--out", "b", "--quiet", "--set", "trace.stride=5"]
    assert main([*argv, "--live", "rerun+http://10.0.0.2:9876/proxy"]) == 0
    spawned, remote = (call["sinks"] for call in fake_run)
    assert [type(s) for s in spawned + remote] == [LiveTraceSink, LiveTraceSink]
    assert (spawned[0].target, spawned[0].stride) == ("spawn", 1)
    assert (remote[0].target, remote[0].stride) == ("rerun+http://10.0.0.2:9876/proxy", 5)


def test_set_precedence(workdir: Path, fake_run: list) -> None:
    (workdir / "s.toml").write_text("[motion]\nspeed_mps = 0.2\n[run]\nduration_s = 5.0\n")
    argv = ["run", "s.toml", "--world", "kinematic", "--out", "o1", "--quiet"]
    argv += ["--set", "motion.speed_mps=0.3", "--set", "motion.speed_mps=0.4"]
    argv += ["--set", "run.duration_s=7", "--duration", "2.5"]
    assert main(argv) == 0
    s = fake_run[0]["scenario"]
    assert s.name == "s"
    assert s.motion.speed_mps == 0.4  # file < --set, later --set wins
    assert s.run.duration_s == 2.5  # --duration wins over --set
    assert fake_run[0]["world"] == "kinematic" and fake_run[0]["out_dir"] == Path("o1")


def test_progress_only_on_a_tty_and_not_quiet(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, fake_run: list
) -> None:
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["run", "paper-slow", "--out", "a"]) == 0
    assert main(["run", "paper-slow", "--out", "b", "--quiet"]) == 0
    assert [c["progress"] for c in fake_run] == [True, False]


def test_no_figures(workdir: Path, fake_run: list) -> None:
    assert main(["run", "paper-slow", "--out", "a", "--no-figures"]) == 0
    assert fake_run[0]["figures"] is False


def test_no_figures_then_report(workdir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A real run without figures: nothing is missing; ``covcomm report`` draws them later."""
    import json

    argv = ["run", "paper-slow", "--world", "kinematic", "--duration", "0.3", "--out", "r"]
    assert main([*argv, "--no-figures", "--quiet"]) == 0
    assert not (workdir / "r" / "figures").exists()
    summary = json.loads((workdir / "r" / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["missing"] == []
    assert main(["report", "r"]) == 0
    assert len(list((workdir / "r" / "figures").glob("*.png"))) == 7


def test_empty_out_dir_is_accepted(workdir: Path, fake_run: list) -> None:
    (workdir / "empty").mkdir()
    assert main(["run", "paper-slow", "--out", "empty"]) == 0


def test_failure_exits_1_with_hint(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    module = types.ModuleType("covcomm.run")

    def boom(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("solver exploded\nsecond line")

    module.run_scenario = boom  # type: ignore[attr-defined]
    module.RunFailed = RunFailed  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "covcomm.run", module)
    assert main(["run", "paper-slow", "--out", "o"]) == 1
    _assert_one_error_line(
        capsys.readouterr().err, r"RuntimeError: solver exploded .*COVCOMM_DEBUG=1"
    )
    monkeypatch.setenv("COVCOMM_DEBUG", "1")
    with pytest.raises(RuntimeError, match="solver exploded"):
        main(["run", "paper-slow", "--out", "o2"])


def test_scenario_error_from_the_run_module_exits_2(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    module = types.ModuleType("covcomm.run")

    def infeasible(*args: Any, **kwargs: Any) -> None:
        raise ScenarioError("robots.ring_radius_m=0.2: start is not routing-feasible")

    module.run_scenario = infeasible  # type: ignore[attr-defined]
    module.RunFailed = RunFailed  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "covcomm.run", module)
    assert main(["run", "paper-slow", "--out", "o"]) == 2
    _assert_one_error_line(capsys.readouterr().err, r"not routing-feasible")


def test_interrupt_exits_130(
    workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    module = types.ModuleType("covcomm.run")

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    module.run_scenario = interrupted  # type: ignore[attr-defined]
    module.RunFailed = RunFailed  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "covcomm.run", module)
    assert main(["run", "paper-slow", "--out", "o"]) == 130
    assert "interrupted" in capsys.readouterr().err


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(BUILTINS)
    assert all(len(line.split(maxsplit=1)) == 2 for line in lines)


def test_show_prints_resolved_toml(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["show", "guarded-fast", "--set", "robots.count=4"]) == 0
    s = from_dict(tomllib.loads(capsys.readouterr().out))
    assert s.name == "guarded-fast" and s.robots.count == 4 and s.motion.protect_neighbours


def test_help_exits_0(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--help"]) == 0
    assert "run" in capsys.readouterr().out


def test_report(workdir: Path, monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    from covcomm.report import FigureReport, Omission

    calls: list[tuple[list[Path], Path]] = []
    omitted = (Omission("safety.png", "no min_body_gap in timeseries.npz", None),)

    def make_figures(run_dirs: list[Path], out_dir: Path) -> FigureReport:
        calls.append((run_dirs, out_dir))
        return FigureReport(written=(out_dir / "coverage.png",), omitted=omitted)

    module = types.ModuleType("covcomm.report")
    module.make_figures = make_figures  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "covcomm.report", module)
    (workdir / "r1").mkdir()
    (workdir / "r2").mkdir()
    assert main(["report", "r1"]) == 0
    assert calls[-1] == ([Path("r1")], Path("r1/figures"))
    captured = capsys.readouterr()
    (note,) = FigureReport(written=(), omitted=omitted).lines()
    assert captured.err.strip().splitlines() == [f"note: {note}"]  # what was not drawn, why
    assert captured.out.strip() == "r1/figures"
    assert main(["report", "r1", "r2", "--out", "figs"]) == 0
    assert calls[-1] == ([Path("r1"), Path("r2")], Path("figs"))
    assert main(["report", "r1", "r2"]) == 0
    assert re.fullmatch(r"runs/report-\d{8}-\d{6}", calls[-1][1].as_posix())


def test_report_of_a_directory_that_is_no_run_exits_2(
    workdir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (workdir / "empty").mkdir()
    assert main(["report", "empty"]) == 2
    _assert_one_error_line(capsys.readouterr().err, r"empty")
    assert list((workdir / "empty").iterdir()) == []


# A few through a real interpreter: the entry point, exit codes and stderr as a user sees them.
def _covcomm(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("COVCOMM_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "covcomm", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    ("args", "toml", "pattern"),
    [
        (["run", "bad.toml"], "[motion]\nspeed_mps = true\n", r"motion\.speed_mps=true must be"),
        (["run", "bad.toml"], "[robots]\nconut = 3\n", r"unknown key robots\.conut; did you mean"),
        (["run", "paper-slow", "--set", "trace.stride=0"], None, r"trace\.stride=0 must be >= 1"),
        (
            [
                "run",
                "paper-slow",
                "--set",
                "arena.vertices=[[0,0],[3,0],[0,3]]",
                "--set",
                "robots.count=0",
            ],
            None,
            r"robots\.count=0",
        ),
        (["run", "nonsense"], None, r"unknown scenario 'nonsense'"),
    ],
)
def test_subprocess_bad_input(
    tmp_path: Path, args: list[str], toml: str | None, pattern: str
) -> None:
    if toml is not None:
        (tmp_path / "bad.toml").write_text(toml)
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = _covcomm(*args, "--world", "kinematic", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    _assert_one_error_line(proc.stderr, pattern)
    assert proc.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_subprocess_list(tmp_path: Path) -> None:
    proc = _covcomm("list", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert [line.split()[0] for line in proc.stdout.splitlines()] == list(BUILTINS)
