"""benchmarks/verdict_table.py never replaces results with fewer: a condition without runs
makes it refuse, naming the conditions and where it looked, and write nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from covcomm.summary import GUARANTEES

REPO = Path(__file__).resolve().parents[2]
SCRIPT = REPO / "benchmarks" / "verdict_table.py"


def _table(tmp: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    dirs = ["--claims", str(tmp / "claims"), "--realism", str(tmp / "realism")]
    dirs += ["--robust", str(tmp / "robust"), "--robust-results", str(tmp / "none.json")]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, str(SCRIPT), *dirs, "--comms", str(tmp / "comms"), *extra],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def _rows() -> tuple:
    """The table's conditions, as the script lists them."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("verdict_table", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ROWS


def _one_run(tmp: Path) -> None:
    """One complete MuJoCo run of the first condition (paper-slow)."""
    d = tmp / "claims" / "paper-slow-mujoco" / "runs" / "s0"
    d.mkdir(parents=True)
    verdict = {k: {"holds": True} for k in GUARANTEES}
    summary = {"status": "complete", "world": "mujoco", "verdict": verdict}
    (d / "summary.json").write_text(json.dumps(summary))
    (d / "scenario.toml").write_text('name = "paper-slow"\nseed = 0\n')


def test_missing_runs_are_refused_and_nothing_is_written(tmp_path: Path) -> None:
    _one_run(tmp_path)
    out = tmp_path / "verdict_table.json"
    proc = _table(tmp_path, "--out", str(out))
    assert proc.returncode == 1 and not out.exists(), proc.stdout
    (line,) = proc.stderr.strip().splitlines()
    n = len(_rows())
    assert line.startswith(
        f"verdict_table: nothing written: no complete MuJoCo runs for {n - 1} of {n} conditions"
    )
    assert "paper-slow (faithful)" not in line  # it has its run
    assert f"guarded-fast ({tmp_path / 'claims' / 'guarded-fast-mujoco'})" in line


def test_quick_writes_what_there_is(tmp_path: Path) -> None:
    _one_run(tmp_path)
    out = tmp_path / "verdict_table.json"
    proc = _table(tmp_path, "--quick", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text())["rows"]
    assert [r["row"] for r in rows] == ["paper-slow (faithful)"] and len(rows[0]["runs"]) == 1


def test_previous_result_supplies_the_conditions_without_runs(tmp_path: Path) -> None:
    """One re-measured condition beside an earlier result's others: the fresh runs win."""
    _one_run(tmp_path)
    labels = [label for label, *_ in _rows()]
    old_verdict = {k: {"holds": False} for k in GUARANTEES}
    previous = {
        "rows": [
            {"row": label, "runs": [{"id": "old", "seed": 9, "verdict": old_verdict}]}
            for label in labels
        ]
    }
    prev = tmp_path / "previous.json"
    prev.write_text(json.dumps(previous))
    out = tmp_path / "verdict_table.json"
    proc = _table(tmp_path, "--previous", str(prev), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    rows = {r["row"]: r["runs"] for r in json.loads(out.read_text())["rows"]}
    assert list(rows) == labels
    assert [r["seed"] for r in rows["paper-slow (faithful)"]] == [0]  # measured, not the old
    assert all([r["id"] for r in rows[label]] == ["old"] for label in labels[1:])
    assert "| paper-slow (faithful) | 1/1 |" in proc.stdout
    assert "| guarded-fast | **0/1** |" in proc.stdout


def test_robust_conditions_are_read_from_the_robust_results(tmp_path: Path) -> None:
    """Without robust run directories, robust_verdict.py's per-run results give those rows."""
    _one_run(tmp_path)
    holds = {k: True for k in GUARANTEES} | {"violation_bounded": False}
    run = {"id": "controller=robust,seed=3", "seed": 3, "holds": holds, "values": holds}
    results = tmp_path / "robust.json"
    results.write_text(json.dumps({"conditions": {"fast-ideal": {"robust": [run]}}}))
    out = tmp_path / "verdict_table.json"
    proc = _table(tmp_path, "--quick", "--out", str(out), "--robust-results", str(results))
    assert proc.returncode == 0, proc.stderr
    rows = {r["row"]: r["runs"] for r in json.loads(out.read_text())["rows"]}
    assert [r["seed"] for r in rows["robust-fast"]] == [3]
    assert "| robust-fast | 1/1 | 1/1 | 1/1 | **0/1** | 1/1 |" in proc.stdout
