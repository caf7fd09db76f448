"""SIGINT and SIGTERM at a sweep of instants across a whole run, from start-up to the release.

Each instant is one of the program's own (an audited event: a file opened, a module imported,
a file renamed; `signal_at`), so the same instants are hit on a loaded machine as on an idle
one. A calibration run lists them; the sweep takes evenly spaced ones over the whole run and
named ones in every phase (start-up, the claim, set-up, the loop, the outputs' finish, the
figures, the summary's write, the release). At every instant the invariant of a claimed run
directory holds: the exit code, ``summary.json`` and the files present agree, the lock is
released, nothing half-written is left, and ``--force`` takes the directory again.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from test_reliability import _check_consistent, _default_sigint, _env

from covcomm.rundir import check_claimable

HERE = Path(__file__).resolve().parent
STEPS = 30
RUN = ["run", "paper-slow", "--world", "kinematic", "--duration", "0.3", "--quiet"]
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _run(
    tmp: Path, name: str, when: str, signum: int, *, figures: bool = False
) -> tuple[Path, int, str, list[str]]:
    """``covcomm run`` into ``tmp/name`` with ``signum`` at instant ``when``; the run
    directory, exit code, stderr and the audit log."""
    out, log = tmp / name, tmp / f"{name}.log"
    args = [*RUN, "--out", str(out), *([] if figures else ["--no-figures"])]
    proc = subprocess.run(
        [sys.executable, str(HERE / "signal_at.py"), str(log), str(int(signum)), when, "--", *args],
        cwd=tmp,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=180,
        preexec_fn=_default_sigint,
    )
    return out, proc.returncode, proc.stderr, log.read_text().splitlines()


def _check(
    out: Path, code: int, stderr: str, log: list[str], *, figures: bool = False
) -> dict | None:
    """The invariant at any instant; the summary (None: the run had not claimed ``out``)."""
    assert log[-1].startswith("sent\t"), "the instant was never reached"
    summary = _check_consistent(out, code, stderr, figures=figures)
    if summary is None:
        assert stderr.strip() == "interrupted (nothing written)", stderr
        return None
    check_claimable(out, force=True)  # a finished directory: --force takes it again
    return summary


def _calibrate(tmp: Path, *, figures: bool) -> list[str]:
    out, code, stderr, log = _run(tmp, "run", "0", signal.SIGINT, figures=figures)
    assert code == 0, stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "complete"
    return log


@pytest.fixture(scope="module")
def calibration(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """The audited events of an uninterrupted run (no figures)."""
    return _calibrate(tmp_path_factory.mktemp("calibration"), figures=False)


@pytest.fixture(scope="module")
def calibration_figures(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    """The audited events of an uninterrupted run with its figures."""
    return _calibrate(tmp_path_factory.mktemp("calibration-figures"), figures=True)


def _index(log: list[str], event: str, text: str) -> int:
    return next(
        int(n) for n, e, a in (line.split("\t", 2) for line in log) if e == event and text in a
    )


@pytest.mark.parametrize("j", range(8))
def test_evenly_spaced_instants(tmp_path: Path, calibration: list[str], j: int) -> None:
    """Eight instants evenly spaced from the program's start to its last event, SIGINT and
    SIGTERM alternately."""
    last = int(calibration[-1].split("\t", 1)[0])
    when = str(max(1, round(last * (j + 0.5) / 8)))
    out, code, stderr, log = _run(tmp_path, "run", when, SIGNALS[j % 2])
    _check(out, code, stderr, log)


@pytest.mark.parametrize("j", range(4))
def test_evenly_spaced_instants_after_the_loop(
    tmp_path: Path, calibration_figures: list[str], j: int
) -> None:
    """Four instants evenly spaced from the time series' rename (the loop's outputs done) to
    the last event: the summary built for the figures, the figures' imports and drawing, the
    last writes."""
    first = _index(calibration_figures, "os.rename", "timeseries.npz")
    last = int(calibration_figures[-1].split("\t", 1)[0])
    when = str(first + round((last - first) * (j + 0.5) / 4))
    out, code, stderr, log = _run(tmp_path, "run", when, SIGNALS[j % 2], figures=True)
    summary = _check(out, code, stderr, log, figures=True)
    assert summary is not None and summary["steps"] == STEPS


# (instant, status expected, the summary's error); "start-up": nothing written.
NAMED = [
    ("import:'covcomm.scenario':1", "start-up", None),
    ("open:.covcomm.lock:1", "interrupted", "interrupted"),
    ("open:scenario.toml:1", "interrupted", "interrupted"),
    ("object.__getattr__:_converter:200", "interrupted", "interrupted"),  # trace rows: the loop
    ("open:timeseries.npz.tmp:1", "interrupted", "interrupted while writing the outputs"),
    ("os.rename:timeseries.npz:1", "interrupted", "interrupted while writing the outputs"),
    ("os.truncate:.covcomm.lock:1", "complete", None),  # the summary's room given back
    ("os.rename:summary.json:1", "complete", None),
    ("os.remove:.covcomm.lock:1", "complete", None),
]


@pytest.mark.parametrize(
    ("when", "status", "error", "signum"),
    [(*named, SIGNALS[i % 2]) for i, named in enumerate(NAMED)],
    ids=[f"{w}-{SIGNALS[i % 2].name}" for i, (w, _, _) in enumerate(NAMED)],
)
def test_named_instants(
    tmp_path: Path, calibration: list[str], when: str, status: str, error: str | None, signum: int
) -> None:
    """One instant in each phase, SIGINT and SIGTERM alternately (both take one path)."""
    event, text, _ = when.rsplit(":", 2)
    _index(calibration, event, text)  # the instant is one the uninterrupted run has
    out, code, stderr, log = _run(tmp_path, "run", when, signum)
    summary = _check(out, code, stderr, log)
    if status == "start-up":
        assert summary is None and code == 130
        return
    assert summary is not None and summary["status"] == status, summary and summary["errors"]
    assert summary["error"] == error
    if "timeseries.npz" in when:  # the loop had finished: all its steps are kept
        assert summary["steps"] == STEPS and "timeseries.npz" not in summary["missing"]
    if status == "interrupted":
        assert "figures" not in summary["missing"]  # --no-figures: none expected


@pytest.mark.parametrize(
    ("when", "signum"),
    [
        ("import:'matplotlib':1", signal.SIGINT),
        ("import:'matplotlib':1", signal.SIGTERM),
        ("open:.figures.partial/:3", signal.SIGINT),
        ("os.rename:.figures.partial:1", signal.SIGTERM),
    ],
    ids=["import-SIGINT", "import-SIGTERM", "drawing-SIGINT", "renamed-SIGTERM"],
)
def test_instants_while_drawing_figures(tmp_path: Path, when: str, signum: int) -> None:
    """The figures' phase: importing matplotlib (1-1.5 s after the loop), drawing, and just
    before the rename that publishes figures/ (the interrupt, raised in the audit hook, stops
    the rename: no figures/, no hidden half of it either)."""
    out, code, stderr, log = _run(tmp_path, "run", when, signum, figures=True)
    summary = _check(out, code, stderr, log, figures=True)
    assert summary is not None and summary["steps"] == STEPS
    assert summary["status"] == "interrupted" and code == 130
    assert summary["error"] == "interrupted while drawing figures"
    assert "figures" in summary["missing"] and not (out / "figures").exists()
