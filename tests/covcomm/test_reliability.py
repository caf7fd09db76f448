"""Nothing a user types crashes, corrupts a run or lies in its summary.

Real subprocesses of the command line, interrupted at every phase (start-up, run directory
claimed, loop, figures), concurrent runs, hostile output paths, a crash inside the loop and a
file-size limit standing in for a full disk. The invariant checked everywhere: the exit code,
``summary.json``'s ``status`` and the files present agree.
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

from covcomm.loop import SinkBase
from covcomm.run import RunFailed, run_scenario
from covcomm.rundir import LOCK_NAME
from covcomm.scenario import apply_overrides, load_scenario

REPO = Path(__file__).resolve().parents[2]
EXIT = {"complete": 0, "failed": 1, "interrupted": 130}


def _env() -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("COVCOMM_DEBUG", None)
    return env


def _default_sigint() -> None:
    # A run at a terminal: Ctrl-C as the default handler. A test runner started in the
    # background of a non-interactive shell inherits SIGINT ignored, and a covcomm run keeps an
    # ignored SIGINT ignored (a sweep worker's), which is not what these tests are about.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _spawn(args: list[str], cwd: Path, **kw: Any) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "covcomm", *args],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
        **kw,
    )


def _wait_for(proc: subprocess.Popen[str], ready: Any, timeout_s: float = 120.0) -> bool:
    """Poll ``ready()`` until true; False if the process ended first."""
    deadline = time.monotonic() + timeout_s
    while not ready():
        if proc.poll() is not None:
            return False
        assert time.monotonic() < deadline, "the phase was never reached"
        time.sleep(0.01)
    return True


def _check_consistent(
    out: Path, returncode: int, stderr: str, *, trace: bool = True, figures: bool = True
) -> dict[str, Any] | None:
    """Exit code, status and files agree; returns the summary (None: nothing was written)."""
    assert "Traceback" not in stderr, stderr
    assert len(stderr.strip().splitlines()) <= 2, stderr  # the result line(s), no noise
    if not out.exists():
        assert returncode == 130, stderr
        return None
    summary = json.loads((out / "summary.json").read_text())
    assert EXIT[summary["status"]] == returncode, (summary["status"], returncode, stderr)
    assert summary["incomplete"] == (summary["status"] == "interrupted")
    for name in ("scenario.toml", "timeseries.npz", "trace.rrd", "figures"):
        if (name == "trace.rrd" and not trace) or (name == "figures" and not figures):
            assert name not in summary["missing"] and not (out / name).exists()
            continue
        assert (name in summary["missing"]) != (out / name).exists(), name
    assert not (out / LOCK_NAME).exists()  # released
    leftovers = {p.name for p in out.iterdir()} - {
        "scenario.toml", "summary.json", "timeseries.npz", "trace.rrd", "figures",
    }  # fmt: skip
    if "timeseries.npz" in summary["missing"] and summary["status"] == "failed":
        leftovers.discard(".timeseries.partial")  # the raw rows that reached the disk, kept
    assert not leftovers, leftovers
    if (out / "timeseries.npz").exists():
        with np.load(out / "timeseries.npz") as z:
            assert z["t"].shape == (summary["steps"],)
    return summary


RUN = ["run", "paper-slow", "--world", "kinematic", "--duration", "20"]


def _phase_ready(out: Path, phase: str) -> Any:
    return {
        "claimed": lambda: (out / LOCK_NAME).exists(),
        "loop": lambda: any((out / ".timeseries.partial").glob("*.bin")),
        "figures": lambda: (out / ".figures.partial").exists(),
    }[phase]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("phase", ["claimed", "loop", "figures"])
def test_interrupt_at_every_phase(tmp_path: Path, phase: str, signum: int) -> None:
    out = tmp_path / "run"
    # A short run for the figures phase (reached sooner), the long one otherwise.
    args = RUN if phase != "figures" else [*RUN[:-1], "1"]
    proc = _spawn([*args, "--out", str(out)], tmp_path)
    try:
        reached = _wait_for(proc, _phase_ready(out, phase))
        if reached:
            proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert reached, "the run ended before the phase"
    summary = _check_consistent(out, proc.returncode, stderr)
    assert summary is not None and summary["status"] == "interrupted"
    assert proc.returncode == 130
    if phase == "figures":
        assert summary["error"] == "interrupted while drawing figures"
        assert "figures" in summary["missing"] and summary["steps"] == 100


def _importing_numpy(pid: int) -> Any:
    """True once the process has mapped numpy's core: it is in covcomm's own imports."""
    maps = Path(f"/proc/{pid}/maps")
    return lambda: "_multiarray_umath" in maps.read_text()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("delay_s", [0.0, 0.3, 0.8])
def test_interrupt_during_start_up_writes_nothing(
    tmp_path: Path, delay_s: float, signum: int
) -> None:
    """From the program's first instructions on (Python's own start-up comes before them):
    imports, scenario, world, feasibility check — ``delay_s`` after numpy is loaded."""
    out = tmp_path / "run"
    proc = _spawn([*RUN, "--out", str(out)], tmp_path)
    assert _wait_for(proc, _importing_numpy(proc.pid))
    time.sleep(delay_s)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    if out.exists():  # the machine was fast: the run had started; still consistent
        _check_consistent(out, proc.returncode, stderr)
    else:
        assert proc.returncode == 130
        assert "Traceback" not in stderr and stderr.strip().splitlines() == [
            "interrupted (nothing written)"
        ]


def test_concurrent_runs_never_share_a_directory(tmp_path: Path) -> None:
    # Same scenario and second, --set does not change the name: two default directories.
    base = ["run", "paper-slow", "--world", "kinematic", "--duration", "0.5", "--quiet"]
    procs = [_spawn([*base, "--set", f"routing.margin={m}"], tmp_path) for m in (0.001, 0.002)]
    results = [p.communicate(timeout=120) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], results
    dirs = sorted((tmp_path / "runs").iterdir())
    assert len(dirs) == 2
    margins = {json.loads((d / "summary.json").read_text())["steps"] for d in dirs}
    assert margins == {50}
    # Two runs into one --out: one runs, the other is refused with one line, exit 2.
    procs = [_spawn([*base, "--out", "same"], tmp_path) for _ in range(2)]
    results = [p.communicate(timeout=120) for p in procs]
    assert sorted(p.returncode for p in procs) == [0, 2], results
    refused = results[[p.returncode for p in procs].index(2)][1]
    assert "--out same" in refused and "Traceback" not in refused
    _check_consistent(tmp_path / "same", 0, "")


@pytest.mark.parametrize(
    ("make", "pattern"),
    [
        (lambda d: d / "x" / ("a" * 300), "File name too long"),
        (lambda d: Path("/proc/covcomm-x"), "cannot create the directory"),
        (lambda d: (d / "dangling").symlink_to(d / "nowhere") or d / "dangling", "dangling"),
        (
            lambda d: (
                ((d / "l1").symlink_to(d / "l2"), (d / "l2").symlink_to(d / "l1")) and d / "l1"
            ),
            "symbolic link loop",
        ),
        (lambda d: (d / "f").touch() or d / "f" / "sub", "is not a directory"),
    ],
    ids=["long-name", "proc", "dangling", "loop", "under-a-file"],
)
def test_unusable_out_paths_exit_2(tmp_path: Path, make: Any, pattern: str) -> None:
    target = make(tmp_path)
    proc = _spawn([*RUN[:-1], "0.1", "--out", str(target)], tmp_path)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 2, stderr
    (line,) = stderr.strip().splitlines()
    assert line.startswith("error: --out ") and pattern in line, line


def test_force_replaces_only_a_run_directory(tmp_path: Path) -> None:
    short = [*RUN[:-1], "0.2", "--quiet"]
    first = _spawn([*short, "--out", "r"], tmp_path)
    first.communicate(timeout=120)
    again = _spawn([*short, "--out", "r"], tmp_path)
    _, err = again.communicate(timeout=120)
    assert again.returncode == 2 and "--force" in err
    forced = _spawn([*short, "--out", "r", "--force"], tmp_path)
    forced.communicate(timeout=120)
    assert forced.returncode == 0
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "thesis.tex").write_text("precious")
    refused = _spawn([*short, "--out", "mine", "--force"], tmp_path)
    _, err = refused.communicate(timeout=120)
    assert refused.returncode == 2 and "not a run directory" in err
    assert (tmp_path / "mine" / "thesis.tex").read_text() == "precious"


class _Crash(SinkBase):
    name = "crash"

    def on_step(self, record: Any) -> None:
        if record.k == 3:
            raise MemoryError("simulated")


def test_crash_inside_the_loop_is_a_failed_run(tmp_path: Path) -> None:
    s = apply_overrides(load_scenario("paper-slow"), ["trace.enabled=false"])
    with pytest.raises(RunFailed, match="MemoryError: simulated") as info:
        run_scenario(s, world="kinematic", out_dir=tmp_path / "r", duration_s=1.0, sinks=[_Crash()])
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary == info.value.result.summary
    assert summary["status"] == "failed" and summary["incomplete"] is False
    # Step k = 3 reached the default sinks before the crashing one: 4 steps recorded.
    assert summary["error"] == "MemoryError: simulated" and summary["steps"] == 4
    with np.load(tmp_path / "r" / "timeseries.npz") as z:
        assert z["t"].shape == (4,)
    assert not (tmp_path / "r" / LOCK_NAME).exists()


# A 2 s run writes trace.rrd ≈ 360 kB, timeseries.npz ≈ 230 kB, network.png ≈ 250 kB.
@pytest.mark.parametrize(
    ("limit_kb", "extra", "fails"),
    [
        (16, [], "trace.rrd"),  # everything but the smallest files
        (300, [], "trace.rrd"),  # the trace only
        (240, ["--set", "trace.enabled=false"], "figures"),  # the data fit, a figure does not
    ],
)
def test_full_disk_exits_1_with_one_line(
    tmp_path: Path, limit_kb: int, extra: list[str], fails: str
) -> None:
    """A file-size limit (SIGXFSZ ignored: writes fail with EFBIG, as on a full disk)."""
    out = tmp_path / "run"
    args = ["-m", "covcomm", *RUN[:-1], "2", "--out", str(out), "--quiet", *extra]
    # The limit is set in the child itself (preexec_fn is unsafe in a threaded parent), then
    # the command line is exec'd; an ignored SIGXFSZ stays ignored across exec.
    launcher = (
        "import os, resource, signal, sys; signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit_kb * 1024}, {limit_kb * 1024})); "
        f"os.execv(sys.executable, [sys.executable, *{args!r}])"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", launcher], cwd=tmp_path, env=_env(), text=True,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, (stdout, stderr, sorted(p.name for p in out.iterdir()))
    (line,) = stderr.strip().splitlines()
    assert line.startswith("error: ") and "Traceback" not in stderr
    summary = _check_consistent(out, 1, stderr, trace=not extra)
    assert summary["status"] == "failed"
    errors = summary["errors"]
    assert summary["error"] == errors[0]
    outputs = ("timeseries.npz", "trace.rrd", "figures")
    assert all(any(o in e for o in outputs) for e in errors), errors  # each names its file
    assert fails in summary["missing"] or any(fails in e for e in errors), errors
    assert line == f"error: {summary['error']} (outputs so far in {out})"


def _sigkilled_run(tmp_path: Path) -> Path:
    """A run directory whose owner was killed with SIGKILL in the loop: lock left behind."""
    out = tmp_path / "killed"
    proc = _spawn([*RUN, "--out", str(out)], tmp_path)
    try:
        assert _wait_for(proc, _phase_ready(out, "loop"))
    finally:
        proc.kill()
        proc.communicate(timeout=60)
    assert (out / LOCK_NAME).exists() and not (out / "summary.json").exists()
    return out


def test_force_takes_over_a_directory_whose_owner_is_gone(tmp_path: Path) -> None:
    out = _sigkilled_run(tmp_path)
    pid = (out / LOCK_NAME).read_bytes().split()[0].decode()
    short = [*RUN[:-1], "0.2", "--quiet", "--no-figures", "--out", str(out)]
    refused = _spawn(short, tmp_path)
    _, err = refused.communicate(timeout=120)
    assert refused.returncode == 2
    assert err.strip() == (
        f"error: --out {out} was left locked by a run that is gone (pid {pid} on this host has "
        "ended); add --force to replace it"
    )
    forced = _spawn([*short, "--force"], tmp_path)
    _, err = forced.communicate(timeout=120)
    assert forced.returncode == 0, err
    summary = _check_consistent(out, 0, err, figures=False)
    assert summary is not None and summary["steps"] == 20


def test_force_never_takes_a_live_owners_directory(tmp_path: Path) -> None:
    out = tmp_path / "live"
    proc = _spawn([*RUN, "--out", str(out)], tmp_path)
    try:
        assert _wait_for(proc, _phase_ready(out, "loop"))
        forced = _spawn([*RUN[:-1], "0.2", "--quiet", "--out", str(out), "--force"], tmp_path)
        _, err = forced.communicate(timeout=120)
    finally:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    assert forced.returncode == 2
    assert err.strip() == (
        f"error: --out {out} is in use by another run (pid {proc.pid}, still running)"
    )
    _check_consistent(out, proc.returncode, stderr)  # the owner's run untouched


def test_a_lock_from_another_host_or_a_reused_pid(tmp_path: Path) -> None:
    """Another host's owner cannot be checked: refused. A pid now held by a process that
    started at another time (reused) is gone."""
    from covcomm.rundir import RunDirError, claim

    d = tmp_path / "d"
    d.mkdir()
    (d / "scenario.toml").write_text("")
    (d / LOCK_NAME).write_text(f"{os.getpid()} elsewhere-host 1\n")
    with pytest.raises(RunDirError, match=r"pid \d+ on host elsewhere-host; if that process"):
        claim(d, force=True)
    (d / LOCK_NAME).write_text(f"{os.getppid()} {os.uname().nodename} 1\n")  # pid reused
    lock = claim(d, force=True)
    assert lock.read_bytes().split()[0] == str(os.getpid()).encode()
    assert not (d / "scenario.toml").exists()  # replaced


def test_no_room_for_the_summary_is_one_line_naming_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """ENOSPC at the summary's write (the disk filled up past the room the lock reserved):
    exit 1, one line naming summary.json and what is on disk, the lock released."""
    import errno

    import covcomm.run as run

    def full(path: Path, data: dict[str, Any]) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(run, "_write_json", full)
    from covcomm.cli import main

    out = tmp_path / "r"
    args = [*RUN[:-1], "0.1", "--quiet", "--no-figures", "--set", "trace.enabled=false"]
    assert main([*args, "--out", str(out)]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == (
        f"error: cannot write {out / 'summary.json'}: No space left on device; on disk: "
        "scenario.toml, timeseries.npz"
    )
    assert sorted(p.name for p in out.iterdir()) == ["scenario.toml", "timeseries.npz"]
    monkeypatch.undo()
    assert main([*args, "--out", str(out), "--force"]) == 0  # and --force takes it again


def test_no_room_for_the_scenario_names_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    real = Path.write_text

    def write_text(self: Path, *a: Any, **kw: Any) -> int:
        if self.name == "scenario.toml":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(self, *a, **kw)

    monkeypatch.setattr(Path, "write_text", write_text)
    s = apply_overrides(load_scenario("paper-slow"), ["trace.enabled=false"])
    with pytest.raises(RunFailed) as info:
        run_scenario(s, world="kinematic", out_dir=tmp_path / "r", duration_s=0.1, figures=False)
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["steps"] == 0
    assert summary["error"] == (
        "setting up: OSError: [Errno 28] writing scenario.toml: No space left on device"
    )
    assert str(info.value).startswith(summary["error"])
    assert not (tmp_path / "r" / LOCK_NAME).exists()


def test_the_lock_reserves_the_summarys_room(tmp_path: Path) -> None:
    from covcomm.rundir import RESERVE_BYTES, claim, release, unreserve

    lock = claim(tmp_path / "d")
    text = f"{os.getpid()} {os.uname().nodename} "
    assert lock.read_bytes().decode().startswith(text)
    assert lock.stat().st_size == RESERVE_BYTES  # allocated (tmp_path's file system allows it)
    assert lock.stat().st_blocks * 512 >= RESERVE_BYTES
    unreserve(lock)
    assert lock.read_bytes().decode().startswith(text) and lock.stat().st_size < 64
    release(lock)
    assert not lock.exists()


def test_an_interrupt_after_the_run_tells_the_truth(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Ctrl-C once the run has released its directory (printing its table): the exit code
    and the line say what the summary says, not 'nothing written'."""
    import covcomm.summary as summary_module
    from covcomm.cli import main

    def interrupted(summary: dict[str, Any]) -> str:
        raise KeyboardInterrupt

    monkeypatch.setattr(summary_module, "summary_table", interrupted)
    out = tmp_path / "r"
    args = [*RUN[:-1], "0.1", "--no-figures", "--set", "trace.enabled=false", "--out", str(out)]
    assert main(args) == 0
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line == f"interrupted after the run: complete run written to {out}"


def test_a_summary_that_cannot_be_built_or_held_still_ends_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An exception while building the summary: a bare summary that says so. A summary JSON
    cannot hold: one line naming summary.json and what is on disk. The lock released both
    times."""
    import covcomm.run as run

    s = apply_overrides(load_scenario("paper-slow"), ["trace.enabled=false"])
    built = run._summary

    def broken(*a: Any, **kw: Any) -> dict[str, Any]:
        raise RuntimeError("simulated")

    monkeypatch.setattr(run, "_summary", broken)
    with pytest.raises(RunFailed, match=r"^writing the summary: RuntimeError: simulated"):
        run_scenario(s, world="kinematic", out_dir=tmp_path / "a", duration_s=0.1, figures=False)
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["steps"] == 10
    assert summary["missing"] == [] and not (tmp_path / "a" / LOCK_NAME).exists()

    def unserialisable(*a: Any, **kw: Any) -> dict[str, Any]:
        return {**built(*a, **kw), "extra": object()}

    monkeypatch.setattr(run, "_summary", unserialisable)
    with pytest.raises(RunFailed) as info:
        run_scenario(s, world="kinematic", out_dir=tmp_path / "b", duration_s=0.1, figures=False)
    assert str(info.value) == (
        f"cannot write {tmp_path / 'b' / 'summary.json'}: TypeError: Object of type object is "
        "not JSON serializable; on disk: scenario.toml, timeseries.npz"
    )
    assert sorted(p.name for p in (tmp_path / "b").iterdir()) == ["scenario.toml", "timeseries.npz"]
