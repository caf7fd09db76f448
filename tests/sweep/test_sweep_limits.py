"""What a sweep refuses at its edges: too many runs, a value listed twice under two spellings,
an address that is not a Dask scheduler, a damaged plan.json; a stopped worker commits no
empty run directory, and a sweep interrupted as soon as its directory exists says what it
holds."""

from __future__ import annotations

import http.server
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from covcomm.cli import main
from covcomm.sweep import SweepError, parse_sweep
from covcomm.sweep.spec import MAX_RUNS
from covcomm.sweep.store import SweepStore
from covcomm.sweep.task import RunOutcome

HEAD = 'scenario = "paper-slow"\nworld = "kinematic"\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            HEAD + f"seeds = {MAX_RUNS + 1}\n",
            r"1 grid point × 10 001 seeds = 10 001 runs, more than the limit of 10 000 runs",
        ),
        (
            HEAD
            + "[grid]\n"
            + f'"routing.margin" = [{", ".join(str(i * 1e-4) for i in range(101))}]\n'
            + f'"motion.speed_mps" = [{", ".join(str(0.01 + i * 1e-3) for i in range(100))}]\n',
            r"101 × 100 grid points × 1 seed = 10 100 runs, more than the limit",
        ),
        (HEAD + "seeds = 1000000000\n", r"× 1 000 000 000 seeds = 1 000 000 000 runs"),
    ],
    ids=["seeds", "grid", "a-billion-seeds"],
)
def test_the_run_count_is_refused_before_any_run_is_built(text: str, message: str) -> None:
    checked: list[int] = []
    with pytest.raises(SweepError, match=message):
        parse_sweep(text, progress=lambda done, total: checked.append(done))
    assert checked == []  # not one grid point was built


def test_each_grid_point_checked_is_reported() -> None:
    checked: list[tuple[int, int]] = []
    sweep = parse_sweep(
        HEAD + "seeds = 2\n[grid]\n" + '"routing.margin" = [0.0, 0.001, 0.002]\n',
        progress=lambda done, total: checked.append((done, total)),
    )
    assert len(sweep.runs) == 6
    assert checked == [(0, 3), (1, 3), (2, 3), (3, 3)]


@pytest.mark.parametrize(
    ("values", "shown"),
    [
        ("[0, 0.0]", "0 and 0.0, the same value"),
        ("[0.001, 1e-3]", "0.001 twice"),
        ("[1, 0.5, 1.0]", "1 and 1.0, the same value"),
    ],
)
def test_values_equal_as_the_scenario_reads_them_are_duplicates(values: str, shown: str) -> None:
    with pytest.raises(SweepError, match=rf"\[grid\] routing\.margin lists {shown}"):
        parse_sweep(HEAD + f'[grid]\n"routing.margin" = {values}\n')


@pytest.fixture
def http_server() -> Iterator[str]:
    """A web server on 127.0.0.1 (answers requests; says nothing first)."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.BaseHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05})
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)


@pytest.fixture
def silent_listener() -> Iterator[str]:
    """A TCP port on 127.0.0.1 whose connections are accepted by the kernel and never
    answered."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(8)
        yield f"tcp://127.0.0.1:{sock.getsockname()[1]}"


def _executor_error(address: str) -> str:
    """The error of connecting to ``address`` with a 1 s timeout (bounded by a thread join:
    a connection that hangs is a failure, not a stuck test)."""
    from covcomm.sweep.cluster import DaskExecutor

    result: list[BaseException | None] = []

    def connect() -> None:
        try:
            DaskExecutor(address, timeout_s=1.0).close()
            result.append(None)
        except BaseException as e:  # noqa: BLE001 - handed to the test
            result.append(e)

    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(timeout=60)
    assert result, f"connecting to {address} did not end"
    assert isinstance(result[0], SweepError), repr(result[0])
    return str(result[0])


@pytest.mark.parametrize("server", ["http_server", "silent_listener"])
def test_an_address_that_is_not_a_dask_scheduler_is_refused_in_one_line(
    server: str, request: pytest.FixtureRequest
) -> None:
    address = request.getfixturevalue(server)
    message = _executor_error(address)
    assert message == (
        f"--scheduler {address} is not a Dask scheduler: it sent no handshake within 1 s"
    )


def test_a_closed_port_cannot_be_connected(silent_listener: str) -> None:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]  # bound, not listening: refused
        assert _executor_error(f"tcp://127.0.0.1:{port}").startswith(
            f"--scheduler tcp://127.0.0.1:{port}: cannot connect: "
        )


def _sweep_dir(tmp_path: Path, plan: dict) -> Path:
    root = tmp_path / "sweep"
    (root / "runs").mkdir(parents=True)
    (root / "plan.json").write_text(json.dumps(plan))
    return root


PLAN = {
    "format": 1,
    "sweep": {"scenario": "paper-slow", "world": "kinematic", "seeds": [0], "grid": {}},
    "grid_keys": [],
    "runs": [{"id": "s0", "point": "", "grid": {}, "seed": 0}],
}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"runs": "x"}, r'plan\.json: runs = "x" must be an array of runs'),
        ({"runs": [{"id": "s0", "point": "", "grid": {}, "seed": "0"}]}, r"runs\[0\]\.seed"),
        ({"sweep": {**PLAN["sweep"], "grid": []}}, r"sweep\.grid = \[\] must be an object"),
        ({"grid_keys": [1]}, r"grid_keys\[0\] = 1 must be a string"),
    ],
    ids=["runs", "seed", "grid", "grid_keys"],
)
def test_report_of_a_plan_with_a_wrong_typed_field_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: dict, message: str
) -> None:
    root = _sweep_dir(tmp_path, {**PLAN, **change})
    assert main(["report", str(root)]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {root / 'plan.json'}: ") and "Traceback" not in line
    assert re.search(message, line), line


@pytest.mark.parametrize("files", [None, {}], ids=["in-place", "sent-back"])
def test_a_worker_stopped_before_its_run_began_commits_nothing(
    tmp_path: Path, files: dict | None
) -> None:
    sweep = parse_sweep(HEAD + "seeds = 1\n")
    with SweepStore(tmp_path / "sweep") as store:
        store.open_for(sweep)
        task = store.task(sweep.runs[0], sweep.world)
        stopped = RunOutcome(run_id=task.run_id, status="interrupted", error="interrupted")
        assert store.commit(task, stopped) is None
        assert not (store.runs / task.run_id).exists() and not Path(task.staging).exists()
        assert store.todo(sweep) == list(sweep.runs)  # a resumed sweep runs it
        # A run whose worker died before writing anything still says why: failure.json.
        died = RunOutcome(run_id=task.run_id, status="failed", error="worker died", files=files)
        final = store.commit(task, died)
        assert final is not None and json.loads((final / "failure.json").read_text())["error"] == (
            "worker died"
        )


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_sweep_interrupted_as_its_directory_appears_says_what_it_holds(
    tmp_path: Path, signum: int
) -> None:
    """From the moment the sweep directory exists the sweep owns the signals: a stop, the
    outputs written for what finished (here nothing), no run directory without its summary,
    and a line that says so (was: 'interrupted (nothing written)' beside a sweep directory)."""
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(HEAD + 'duration_s = 0.3\nseeds = 4\n[set]\n"trace.enabled" = false\n')
    out = tmp_path / "out"
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-m", "covcomm", "sweep", str(sweep_file), "--out", str(out)]
        + ["--workers", "2", "--quiet"],
        env={**os.environ, "PYTHONPATH": str(repo)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not out.exists() and proc.poll() is None:
        assert time.monotonic() < deadline, "the sweep never opened its directory"
        time.sleep(0.001)
    proc.send_signal(signum)
    _, stderr = proc.communicate(timeout=120)
    last = stderr.strip().splitlines()[-1]
    summary = json.loads((out / "summary.json").read_text())
    done = summary["runs"]["complete"]
    if proc.returncode == 0:  # the machine was quick: every run had finished
        assert done == 4
    else:
        assert proc.returncode == 130 and "Traceback" not in stderr, stderr
        assert last == f"interrupted: {done} of 4 runs finished in {out}"
    for run in (out / "runs").iterdir():
        assert (run / "summary.json").is_file() or (run / "failure.json").is_file(), run
    assert not (out / ".staging").exists()
