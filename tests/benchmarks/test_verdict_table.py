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
    dirs += ["--robust", str(tmp / "robust")]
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
