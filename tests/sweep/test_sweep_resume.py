"""Stopping and resuming ``covcomm sweep``: a real sweep process stopped with SIGTERM, then
killed with SIGKILL half-way, then run again: finished runs are never rerun, the half-written
ones are redone, and the total is complete."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from covcomm.sweep import run_sweep
from covcomm.sweep.store import run_state

REPO = Path(__file__).resolve().parents[2]
RUNS = 6
SWEEP = f"""\
scenario = "paper-slow"
world = "kinematic"
duration_s = 1.5
seeds = {RUNS}
[set]
"trace.enabled" = false
"""


def _start(sweep: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "covcomm", "sweep", str(sweep), "--out", str(out), "--workers", "1"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )


def _finished(out: Path) -> set[str]:
    runs = out / "runs"
    return {p.name for p in runs.iterdir()} if runs.is_dir() else set()


def _wait_for(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> set[str]:
    t0 = time.monotonic()
    while len(done := _finished(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout_s, f"{n} runs not finished in {timeout_s} s"
        time.sleep(0.02)
    return done


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _rows(out: Path) -> dict[str, dict[str, str]]:
    with (out / "sweep.csv").open(newline="") as f:
        return {r["id"]: r for r in csv.DictReader(f)}


def _stamp(out: Path, ids: set[str]) -> dict[str, tuple[int, int]]:
    return {
        i: ((s := (out / "runs" / i / "summary.json").stat()).st_ino, s.st_mtime_ns) for i in ids
    }


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_sigterm_then_sigkill_then_resume(tmp_path: Path) -> None:
    sweep = tmp_path / "ens.toml"
    sweep.write_text(SWEEP)
    out = tmp_path / "out"

    # 1. SIGTERM after the first run: a clean stop, exit 130, outputs for what finished.
    proc = _start(sweep, out)
    _wait_for(out, 1, proc)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stdout.strip().endswith(str(out))
    rows = _rows(out)
    assert len(rows) == RUNS
    complete = {i for i, r in rows.items() if r["status"] == "complete"}
    assert complete and len(complete) < RUNS
    assert {r["status"] for r in rows.values()} <= {"complete", "interrupted", "pending"}
    assert json.loads((out / "summary.json").read_text())["status"] == "incomplete"
    assert not (out / ".staging").exists() or not any(
        p.name != "token" for p in (out / ".staging").iterdir()
    )
    first = _stamp(out, complete)

    # 2. Resume, and kill -9 the sweep once two more runs have finished: its worker goes too.
    proc = _start(sweep, out)
    before = {i for i in _finished(out) if i in complete}
    _wait_for(out, len(_finished(out)) + 2, proc)
    workers = _children(proc.pid)
    assert workers
    proc.kill()
    proc.communicate(timeout=30)
    t0 = time.monotonic()
    while any(_alive(w) for w in workers):
        assert time.monotonic() - t0 < 10, "a worker outlived the killed sweep"
        time.sleep(0.1)
    half = {p.name.rsplit("-", 1)[0] for p in (out / ".staging").glob("seed=*")}
    assert _stamp(out, before) == first  # the first invocation's runs were not rerun
    second = {p.name for p in (out / "runs").iterdir() if run_state(p) == "complete"}
    assert len(second) >= len(complete) + 2
    second_stamps = _stamp(out, second)

    # 3. Resume to the end: only the runs not finished before are run.
    proc = _start(sweep, out)
    stdout, stderr = proc.communicate(timeout=180)
    assert proc.returncode == 0, stderr
    ran = [line for line in stderr.splitlines() if line.startswith("sweep [")]
    assert len(ran) == RUNS - len(second), stderr
    assert f"{len(second)} of {RUNS} runs already finished, skipped" in stderr
    assert _stamp(out, set(first)) == first and _stamp(out, second) == second_stamps
    rows = _rows(out)
    assert all(r["status"] == "complete" for r in rows.values())
    assert not (out / ".staging").exists()
    assert not half & second  # the run half-written at the kill was redone
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["points"][0]["count"] == RUNS
    assert sorted(p.name for p in (out / "figures").iterdir()) == ["ensemble.png", "verdicts.png"]
    # a 1.5 s run has a violation after the 1 s transient: its time series agrees
    r = rows["seed=0"]
    with np.load(out / "runs" / "seed=0" / "timeseries.npz") as z:
        c = z["constraint"]
    assert float(r["max_violation_after_transient"]) == max(0.0, -c[100:].min())

    # 4. Nothing left to do: the same command skips every run and rewrites the outputs only.
    stamp = _stamp(out, set(rows))
    result = run_sweep(sweep, out_dir=out, workers=1, figures=False)
    assert result.skipped == RUNS and result.status == "complete"
    assert _stamp(out, set(rows)) == stamp
