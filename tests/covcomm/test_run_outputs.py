"""End to end: the real run loop through the real CLI writes the run directory (README's contract).

Short kinematic runs (1 s simulated) carry most checks; one 1 s MuJoCo run checks the MuJoCo
extras; two subprocess runs are interrupted with SIGINT and SIGTERM.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rerun as rr
from rrd_reading import column, read_entities

from covcomm.cli import main  # noqa: E402
from covcomm.scenario import apply_overrides, load_scenario  # noqa: E402
from covcomm.trace import COMMS_ENTITIES, ENTITIES  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
N, K = 14, 2  # the paper scenario's robots and access points
STRIDE = 2
PAPER_PHI_MASS = 0.644  # ∫_A φ of the paper density (eq. 57, unnormalised reading)

FIGURES = {"network", "coverage", "constraint", "rates", "multipliers", "stationary", "safety"}
OVERLAY_FIGURES = {"coverage", "constraint", "stationary"}

# summary.json: "at least" these keys (a set: leaves; a dict: nested tables).
SUMMARY_KEYS: dict[str, Any] = {
    "scenario": None,
    "world": None,
    "steps": None,
    "sim_time_s": None,
    "wall_time_s": None,
    "coverage": {"initial", "final", "phi_mass", "final_ratio"},
    "communication": {
        "min_constraint",
        "max_violation",
        "max_violation_after_feasible",
        "first_feasible_s",
        "violation_time_fraction",
    },
    "stationary_fraction": None,
    "safety": {
        "contacts": {"robot_robot", "robot_wall", "robot_ap"},
        "min_point_separation_m": None,
        "two_rho_m": None,
        "min_body_gap_m": None,
    },
    "speed": {"alpha_mps", "max_point_speed_mps", "max_body_speed_mps"},
    "tracking": {"max_error_m"},
    "solver": {"qp_failures", "qp_infeasible"},
    "timing_ms_per_step": None,
    "timing_ms_mean_per_step": None,
    "incomplete": None,
}


def _missing(spec: dict[str, Any] | set[str], data: Any, prefix: str = "") -> list[str]:
    """Dotted keys of ``spec`` absent from ``data``."""
    if not isinstance(data, dict):
        return [prefix.rstrip(".") or "<root>"]
    out = []
    for key in spec:
        if key not in data:
            out.append(prefix + key)
        elif isinstance(spec, dict) and isinstance(spec[key], dict | set):
            out += _missing(spec[key], data[key], f"{prefix}{key}.")
    return out


def _summary(run: Path) -> dict[str, Any]:
    return json.loads((run / "summary.json").read_text())


def _series(run: Path) -> dict[str, np.ndarray]:
    with np.load(run / "timeseries.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _cli(*argv: str) -> None:
    rc = main(list(argv))
    assert rc == 0, f"covcomm {' '.join(argv)} exited {rc}"


@pytest.fixture(scope="module")
def kin_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("kin") / "guarded-fast"
    _cli("run", "guarded-fast", "--world", "kinematic", "--duration", "1", "--out", str(out),
         "--set", f"trace.stride={STRIDE}")  # fmt: skip
    return out


@pytest.fixture(scope="module")
def kin_run2(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("kin2") / "paper-fast"
    _cli("run", "paper-fast", "--world", "kinematic", "--duration", "0.5", "--out", str(out),
         "--set", "trace.enabled=false", "--quiet")  # fmt: skip
    return out


@pytest.fixture(scope="module")
def mj_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mj") / "guarded-fast"
    _cli("run", "guarded-fast", "--world", "mujoco", "--duration", "1", "--out", str(out))
    return out


def _files(run: Path) -> set[str]:
    return {p.relative_to(run).as_posix() for p in run.rglob("*") if p.is_file()}


def _assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000, path


# ---------------------------------------------------------------------- kinematic run


def test_run_directory_has_every_file(kin_run: Path) -> None:
    expected = {"scenario.toml", "summary.json", "timeseries.npz", "trace.rrd"}
    expected |= {f"figures/{name}.png" for name in FIGURES}
    assert _files(kin_run) == expected  # nothing missing, no partial or temporary leftovers
    for name in FIGURES:
        _assert_png(kin_run / "figures" / f"{name}.png")


def test_summary_has_every_spec_key(kin_run: Path) -> None:
    s = _summary(kin_run)
    assert _missing(SUMMARY_KEYS, s) == []
    assert (s["scenario"], s["world"], s["incomplete"]) == ("guarded-fast", "kinematic", False)
    assert s["steps"] == 100 and s["sim_time_s"] == pytest.approx(1.0)
    assert 0 < s["wall_time_s"] < 60
    assert len(s["stationary_fraction"]) == N
    assert all(0.0 <= f <= 1.0 for f in s["stationary_fraction"])
    cov = s["coverage"]
    assert cov["phi_mass"] == pytest.approx(PAPER_PHI_MASS, abs=5e-4)
    assert cov["final_ratio"] == pytest.approx(cov["final"] / cov["phi_mass"])
    assert 0 < cov["initial"] < cov["final"] < cov["phi_mass"]
    assert s["safety"]["two_rho_m"] == pytest.approx(0.16)
    assert s["speed"]["alpha_mps"] == 0.5
    # The kinematic world integrates u = δ/Δt exactly: the paper's guarantees hold to rounding.
    assert s["safety"]["contacts"] == {"robot_robot": 0, "robot_wall": 0, "robot_ap": 0}
    assert s["safety"]["min_point_separation_m"] >= 0.16 * (1 - 1e-9)
    assert s["speed"]["max_point_speed_mps"] <= 0.5 * (1 + 1e-9)
    assert s["tracking"]["max_error_m"] < 1e-9
    timing = s["timing_ms_per_step"]
    assert {"total", "world", "trace"} <= set(timing)
    assert all(v > 0 for v in timing.values())
    mean = s["timing_ms_mean_per_step"]
    assert set(mean) == set(timing) and all(v > 0 for v in mean.values())
    # Every phase is a part of the step: the means of the parts add up to at most the total.
    assert sum(v for k, v in mean.items() if k != "total") <= mean["total"] * (1 + 1e-12)


def test_timeseries_has_every_spec_array(kin_run: Path) -> None:
    z, s = _series(kin_run), _summary(kin_run)
    steps = s["steps"]
    shapes = {
        "t": (steps,),
        "positions": (steps, N, 2),
        "targets": (steps, N, 2),
        "moving": (steps, N),
        "coverage": (steps,),
        "rates": (steps, N),
        "constraint": (steps, N),
        "multipliers": (steps, N),
        "access_points": (K, 2),
        "routing_final": (N, N + K),
        "phi_mass": (),
    }
    assert {k: z[k].shape for k in shapes if k in z} == shapes
    assert z["moving"].dtype == np.bool_
    for mujoco_only in ("headings", "body_positions", "point_speed", "body_speed"):
        assert mujoco_only not in z
    np.testing.assert_allclose(z["t"], 0.01 * np.arange(steps), atol=1e-12)
    scenario = load_scenario(kin_run / "scenario.toml")
    np.testing.assert_array_equal(z["access_points"], scenario.access_points())
    np.testing.assert_allclose(z["positions"][0], scenario.initial_positions(), atol=1e-12)
    assert float(z["phi_mass"]) == pytest.approx(PAPER_PHI_MASS, abs=5e-4)
    # the summary is the series' summary
    assert float(z["phi_mass"]) == s["coverage"]["phi_mass"]
    assert (z["coverage"][0], z["coverage"][-1]) == (
        s["coverage"]["initial"],
        s["coverage"]["final"],
    )
    assert z["constraint"].min() == pytest.approx(s["communication"]["min_constraint"])
    np.testing.assert_allclose(1 - z["moving"].mean(axis=0), s["stationary_fraction"])
    assert np.all(z["routing_final"] >= 0) and np.all(np.diag(z["routing_final"][:, :N]) == 0)


def test_scenario_toml_reloads_equal(kin_run: Path) -> None:
    expected = apply_overrides(
        load_scenario("guarded-fast"),
        [f"trace.stride={STRIDE}", "run.duration_s=1.0", "world=kinematic"],
    )  # the run's world recorded: running the file repeats the run
    assert load_scenario(kin_run / "scenario.toml") == expected


def test_trace_reads_back(kin_run: Path) -> None:
    data = read_entities(kin_run / "trace.rrd")
    optional = {"robots/chassis", "contacts", "plots/queues", *COMMS_ENTITIES}
    assert set(ENTITIES) - optional <= set(data)
    assert not optional & set(data)  # no empty entities
    logged = column(data["robots/points"], "step")
    assert logged[0] == 0 and logged == sorted(set(logged))
    for entity in ("cells/voronoi", "cells/safe", "links", "plots/coverage", "plots/constraint"):
        assert column(data[entity], "step") == logged, entity
    sim_time = [t.total_seconds() for t in column(data["plots/coverage"], "sim_time")]
    np.testing.assert_allclose(sim_time, 0.01 * np.array(logged), atol=1e-9)
    # the logged values are the recorded ones, step for step
    z = _series(kin_run)
    h = [row[0] for row in column(data["plots/coverage"], "Scalars:scalars")]
    np.testing.assert_allclose(h, z["coverage"][logged], rtol=1e-6)
    c = np.array(column(data["plots/constraint"], "Scalars:scalars"))
    np.testing.assert_allclose(c, z["constraint"][logged], rtol=1e-5, atol=1e-7)
    points = np.array(column(data["robots/points"], "Points2D:positions"))
    np.testing.assert_allclose(points, z["positions"][logged], atol=1e-6)
    cells = column(data["cells/voronoi"], "LineStrips2D:strips")
    assert all(len(frame) == N for frame in cells)


def test_trace_logs_every_stride_th_step(kin_run: Path) -> None:
    steps = _summary(kin_run)["steps"]
    logged = column(read_entities(kin_run / "trace.rrd")["robots/points"], "step")
    assert len(logged) == steps // STRIDE
    assert logged == list(range(0, steps, STRIDE))


# ---------------------------------------------------------------------- MuJoCo run


def test_mujoco_run_writes_its_extras(mj_run: Path) -> None:
    assert {"figures/safety.png"} | {f"figures/{n}.png" for n in FIGURES} <= _files(mj_run)
    _assert_png(mj_run / "figures" / "safety.png")
    s, z = _summary(mj_run), _series(mj_run)
    assert _missing(SUMMARY_KEYS, s) == []
    assert s["world"] == "mujoco" and not s["incomplete"]
    steps = s["steps"]
    assert steps == 100
    shapes = {
        "headings": (steps, N),
        "body_positions": (steps, N, 2),
        "point_speed": (steps, N),
        "body_speed": (steps, N),
    }
    assert {k: z[k].shape for k in shapes if k in z} == shapes
    # Row speeds are states at t_k; the summary's maxima are over every physics step.
    assert z["point_speed"].max() <= s["speed"]["max_point_speed_mps"]
    assert z["point_speed"][0].max() < 1e-3  # at rest at t_0
    assert s["speed"]["max_body_speed_mps"] > 0
    # Every array of row k is at t_k: the controlled point is the look-ahead point of that
    # row's chassis, p = c + d (cos θ, sin θ), up to the chassis' tilt (the point is
    # projected on the floor): tilt ≪ 1 mrad, so 1e-4 m.
    d = load_scenario(mj_run / "scenario.toml").robot.lookahead_m
    h = z["headings"]
    ahead = z["body_positions"] + d * np.stack([np.cos(h), np.sin(h)], axis=-1)
    np.testing.assert_allclose(z["positions"], ahead, atol=1e-4)
    assert np.linalg.norm(z["targets"] - z["positions"], axis=-1).max() > 1e-3  # they moved
    assert "robots/chassis" in read_entities(mj_run / "trace.rrd")


# ---------------------------------------------------------------------- report


def test_report_overlays_two_runs(kin_run: Path, kin_run2: Path, tmp_path: Path) -> None:
    out = tmp_path / "compare"
    _cli("report", str(kin_run), str(kin_run2), "--out", str(out))
    assert _files(out) == {f"{name}.png" for name in OVERLAY_FIGURES}
    for name in OVERLAY_FIGURES:
        _assert_png(out / f"{name}.png")


def test_report_rebuilds_a_runs_figures(kin_run2: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    _cli("report", str(kin_run2), "--out", str(out))
    assert _files(out) == {f"{name}.png" for name in FIGURES}


@pytest.mark.parametrize(
    ("content", "pattern"),
    [
        ({"summary.json": "{}"}, "run directory {d} has no timeseries.npz"),
        ({"timeseries.npz": ""}, "{d}/timeseries.npz is unreadable (an empty file)"),
        (
            {"timeseries.npz": "not a zip"},
            "{d}/timeseries.npz is unreadable (not a complete zip archive",
        ),
    ],
)
def test_report_on_bad_run_data_exits_2_naming_it(
    tmp_path: Path, content: dict[str, str], pattern: str, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "broken"
    d.mkdir()
    for name, text in content.items():
        (d / name).write_text(text)
    assert main(["report", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")
    assert pattern.format(d=d) in err[0]
    assert "Traceback" not in err[0]
    assert not (d / "figures").exists()


# ---------------------------------------------------------------------- interruption


def _spawn(argv: list[str], **kwargs: Any) -> subprocess.Popen[str]:
    """Popen with SIGINT not ignored in the child.

    A child inherits an ignored SIGINT (a test runner started in the background ignores it),
    and Python then never raises KeyboardInterrupt; a handled signal is reset to the default
    on exec, so handle it here while the child starts.
    """
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(argv, **kwargs)
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize(("signum", "quiet"), [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_interrupted_run_leaves_readable_outputs(
    tmp_path: Path, signum: signal.Signals, quiet: bool
) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("COVCOMM_DEBUG", None)
    argv = [sys.executable, "-m", "covcomm", "run", "paper-slow", "--world", "kinematic"]
    argv += ["--out", str(out)] + (["--quiet"] if quiet else [])
    proc = _spawn(
        argv, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 60
        # The recorder appends its first block of rows after 512 steps: the loop is running.
        while not any((out / ".timeseries.partial").glob("*.bin")):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert stdout.strip().splitlines()[-1] == str(out)
    assert "interrupted" in stderr and "Traceback" not in stderr
    if not quiet:
        assert "INTERRUPTED" in stdout  # the result table, marked

    s = _summary(out)
    assert s["incomplete"] is True and s["steps"] > 0
    assert _missing(SUMMARY_KEYS, s) == []
    assert s["sim_time_s"] == pytest.approx(0.01 * s["steps"])
    z = _series(out)
    assert z["t"].shape == (s["steps"],) and z["positions"].shape == (s["steps"], N, 2)
    assert z["coverage"][-1] == s["coverage"]["final"]
    chunks = list(rr.chunk.RrdReader(out / "trace.rrd").stream().to_chunks())
    assert len(chunks) >= 1
    assert not (out / ".timeseries.partial").exists()
    # An interrupted run ends at once: no figures (5-6 s of drawing), said in the summary;
    # covcomm report draws them from what was written.
    assert not (out / "figures").exists() and "figures" in s["missing"]
    if quiet:
        assert main(["report", str(out)]) == 0
        assert (out / "figures" / "coverage.png").is_file()
