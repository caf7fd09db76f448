"""``covcomm run … --live URL`` streams the trace to a rerun server while the run runs: a
headless gRPC server on loopback (``rerun --port P --save FILE``, rerun-sdk's own CLI) receives
the entities of ``trace.rrd``, every logged step, and the same blueprint."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest
import rerun as rr
import rerun_cli as rerun_cli_package

from covcomm.cli import main
from covcomm.trace.writer import live_url

ROOT = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _listening(port: int, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.1)
    return False


def _read(path: Path) -> tuple[dict[str, set[int]], set[tuple[str, ...]]]:
    """Entity → logged steps of the recording, and (name, origin, kind) of the blueprint's
    views."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the server's file has no footer until it ends
        reader = rr.chunk.RrdReader(path)
        entities: dict[str, set[int]] = {}
        for chunk in reader.stream().to_chunks():
            batch = chunk.to_record_batch()
            steps = batch.column("step").to_pylist() if "step" in batch.schema.names else []
            entities.setdefault(chunk.entity_path, set()).update(steps)
        views: set[tuple[str, ...]] = set()
        for store in reader.blueprints():
            for chunk in reader.stream(store=store).to_chunks():
                batch = chunk.to_record_batch()
                cols = ("display_name", "space_origin", "class_identifier")
                names = [f"ViewBlueprint:{c}" for c in cols]
                if all(n in batch.schema.names for n in names):
                    rows = zip(*(batch.column(n).to_pylist() for n in names), strict=True)
                    views |= {tuple(str(v) for v in row) for row in rows}
    return entities, views


def test_live_streams_the_trace_to_a_loopback_server(tmp_path: Path) -> None:
    # rerun-sdk's binary itself (the `rerun` script would run it as a child of its own)
    rerun_cli = Path(rerun_cli_package.__file__).parent / "rerun"
    assert rerun_cli.is_file(), "rerun-sdk's rerun CLI"
    port, received = _free_port(), tmp_path / "received.rrd"
    xdg = {k: str(tmp_path / "xdg") for k in ("XDG_CONFIG_HOME", "XDG_DATA_HOME")}
    env = {**os.environ, **xdg, "PYTHONPATH": str(ROOT)}
    server = subprocess.Popen(
        [str(rerun_cli), "--port", str(port), "--save", str(received)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
    )  # fmt: skip
    try:
        assert _listening(port, 60.0), "the rerun server did not start"
        run = tmp_path / "run"
        proc = subprocess.run(
            [sys.executable, "-m", "covcomm", "run", "guarded-fast", "--world", "kinematic",
             "--duration", "0.3", "--out", str(run), "--no-figures", "--quiet",
             "--live", f"rerun+http://127.0.0.1:{port}/proxy"],
            env=env, capture_output=True, text=True, timeout=300,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        assert "live view" not in proc.stderr  # nothing went wrong with the stream
    finally:  # the server and anything it started: its own process group
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
    streamed, streamed_views = _read(received)
    written, written_views = _read(run / "trace.rrd")
    assert set(streamed) == set(written) >= {"/robots/points", "/cells/safe", "/plots/coverage"}
    assert streamed == written  # every entity, every logged step (30)
    assert len(written["/plots/coverage"]) == 30
    assert streamed_views == written_views and len(written_views) >= 3  # the same blueprint


@pytest.mark.parametrize(
    ("target", "url"),
    [("9876", "rerun+http://127.0.0.1:9876/proxy"), ("spawn", None),
     ("rerun+https://example.org:443/proxy", "rerun+https://example.org:443/proxy")],
)  # fmt: skip
def test_live_targets(target: str, url: str | None) -> None:
    assert live_url(target) == url


@pytest.mark.parametrize("target", ["http://localhost:9876", "localhost:9876", "70000"])
def test_bad_live_target_exits_2_with_one_line(
    target: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["run", "guarded-fast", "--world", "kinematic", "--out", str(tmp_path / "r")]
    assert main([*argv, "--live", target]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--live {target!r} must be a rerun gRPC URL" in err[0]
    assert not (tmp_path / "r").exists()


def test_an_unreachable_viewer_does_not_fail_the_run(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Nothing listens on the port: a warning, and the run and its trace.rrd as always."""
    import covcomm.trace.writer

    monkeypatch.setattr(covcomm.trace.writer, "LIVE_FLUSH_TIMEOUT_S", 1.0)  # not 10 s here
    from covcomm.run import run_scenario
    from covcomm.scenario import load_scenario
    from covcomm.sinks import LiveTraceSink

    port = _free_port()
    with pytest.warns(RuntimeWarning, match=f"live view {port}: stopped"):
        result = run_scenario(
            load_scenario("guarded-fast"), world="kinematic", out_dir=tmp_path / "run",
            duration_s=0.05, figures=False, sinks=[LiveTraceSink(str(port))],
        )  # fmt: skip
    assert result.summary["status"] == "complete"
    assert len(_read(tmp_path / "run" / "trace.rrd")[0]["/plots/coverage"]) == 5
