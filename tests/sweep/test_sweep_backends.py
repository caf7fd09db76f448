"""The same sweep on one or two local workers and on Dask: the same runs, bit for bit; failed
runs and dead workers are recorded and the others go on."""

from __future__ import annotations

import csv
import dataclasses
import json
import signal
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from covcomm.cli import main
from covcomm.sweep import TIMING, parse_sweep, run_sweep

#: summary.json fields that legitimately differ between two executions of one run.
VOLATILE = {"wall_time_s", "real_time_factor", "pid"}


def _stable(summary: Any) -> Any:
    if isinstance(summary, dict):
        return {
            k: _stable(v)
            for k, v in summary.items()
            if k not in VOLATILE and not k.startswith("timing")
        }
    if isinstance(summary, list):
        return [_stable(v) for v in summary]
    return summary


def _csv(path: Path, drop: tuple[str, ...] = tuple(m.name for m in TIMING)) -> list[dict]:
    with path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k not in drop} for row in csv.DictReader(f)]


def test_every_backend_writes_the_same_runs(grid_sweeps: dict[str, Path]) -> None:
    ref = grid_sweeps["local-2"]
    ids = sorted(p.name for p in (ref / "runs").iterdir())
    assert len(ids) == 8
    for name in ("local-1", "dask"):
        other = grid_sweeps[name]
        assert sorted(p.name for p in (other / "runs").iterdir()) == ids
        for rid in ids:
            a, b = ref / "runs" / rid, other / "runs" / rid
            assert sorted(p.name for p in a.iterdir()) == sorted(p.name for p in b.iterdir())
            assert (a / "scenario.toml").read_text() == (b / "scenario.toml").read_text()
            with np.load(a / "timeseries.npz") as za, np.load(b / "timeseries.npz") as zb:
                assert sorted(za.files) == sorted(zb.files)
                for key in za.files:
                    x, y = za[key], zb[key]
                    assert x.dtype == y.dtype and x.shape == y.shape, (name, rid, key)
                    assert x.tobytes() == y.tobytes(), (name, rid, key)
            sa = json.loads((a / "summary.json").read_text())
            sb = json.loads((b / "summary.json").read_text())
            assert _stable(sa) == _stable(sb), (name, rid)
        assert _csv(ref / "sweep.csv") == _csv(other / "sweep.csv"), name


def test_runs_are_named_and_seeded_by_their_id(grid_sweeps: dict[str, Path]) -> None:
    rows = _csv(grid_sweeps["dask"] / "sweep.csv")
    assert [r["id"] for r in rows] == [
        f"margin={m},protect_neighbours={p},seed={s}"
        for m in ("0.0", "0.002")
        for p in ("false", "true")
        for s in (0, 1)
    ]
    for r in rows:
        scenario = (grid_sweeps["dask"] / "runs" / r["id"] / "scenario.toml").read_text()
        assert f"seed = {r['seed']}\n" in scenario
        assert f"margin = {r['routing.margin']}\n" in scenario
        assert f"protect_neighbours = {r['motion.protect_neighbours']}\n" in scenario
        assert r["status"] == "complete" and r["error"] == ""


def test_sweep_csv_and_summary_agree_with_the_run_summaries(grid_sweeps: dict[str, Path]) -> None:
    root = grid_sweeps["local-2"]
    rows = _csv(root / "sweep.csv", drop=())
    summary = json.loads((root / "summary.json").read_text())
    assert summary["status"] == "complete"
    assert summary["runs"] == {
        "total": 8,
        "complete": 8,
        "failed": 0,
        "interrupted": 0,
        "pending": 0,
    }
    for r in rows:
        s = json.loads((root / "runs" / r["id"] / "summary.json").read_text())
        assert float(r["final_ratio"]) == s["coverage"]["final_ratio"]
        sep = s["safety"]["min_point_separation_m"] / s["safety"]["two_rho_m"]
        assert float(r["min_separation_over_2rho"]) == sep
        assert int(r["contacts"]) == sum(s["safety"]["contacts"].values())
        assert r["max_violation_after_transient"] == ""  # 1 s runs: nothing after 1 s
    assert len(summary["points"]) == 4
    for p in summary["points"]:
        mine = [r for r in rows if r["id"].startswith(p["id"] + ",")]
        assert p["count"] == len(mine) == 2
        x = np.array([float(r["final_ratio"]) for r in mine])
        st = p["metrics"]["final_ratio"]
        q1, med, q3 = np.percentile(x, [25, 50, 75])
        assert (st["n"], st["median"], st["q1"], st["q3"]) == (2, med, q1, q3)
        assert (st["min"], st["max"]) == (x.min(), x.max())
    assert {p.name for p in (root / "figures").iterdir()} == {
        "vs_margin.png",
        "vs_protect_neighbours.png",
        "heatmap_margin__protect_neighbours.png",
        "verdicts.png",
    }


INFEASIBLE = """\
scenario = "paper-slow"
world = "kinematic"
duration_s = 0.5
[grid]
"channel.outer_m" = [0.15, 0.6]
[set]
"channel.inner_m" = 0.1
"trace.enabled" = false
"""


def test_a_run_that_fails_is_recorded_and_the_others_go_on(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # outer_m = 0.15 builds (0.15 > inner_m) but no robot on the 0.2 m rings reaches an AP:
    # the run fails at its start-feasibility check, at run time.
    sweep = tmp_path / "infeasible.toml"
    sweep.write_text(INFEASIBLE)
    out = tmp_path / "s"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "1"]) == 1
    captured = capsys.readouterr()
    assert captured.out.endswith(f"\n{out}\n")
    assert "| 0.15 | 0 (+1 failed) | — |" in captured.out
    assert captured.err.splitlines()[-1] == (f"1 of 2 runs failed; errors in {out / 'sweep.csv'}")
    rows = {r["id"]: r for r in _csv(out / "sweep.csv")}
    bad, good = rows["outer_m=0.15,seed=0"], rows["outer_m=0.6,seed=0"]
    assert bad["status"] == "failed"
    assert "robots linked to an access point can deliver" in bad["error"]
    assert "\n" not in bad["error"]
    assert bad["final_ratio"] == ""
    assert good["status"] == "complete" and float(good["final_ratio"]) > 0.8
    failure = json.loads((out / "runs" / bad["id"] / "failure.json").read_text())
    assert "ScenarioError" in failure["error"] and "Traceback" in failure["traceback"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed"
    point = {p["id"]: p for p in summary["points"]}["outer_m=0.15"]
    assert point["count"] == 0 and point["failed_seeds"] == [0]


CRASH = """\
scenario = "paper-slow"
world = "kinematic"
duration_s = 0.3
[grid]
name = ["segfault", "ok", "fine"]
[set]
"trace.enabled" = false
"""


@pytest.mark.parametrize("backend", ["local", "dask"])
def test_a_worker_that_dies_fails_its_run_only(
    backend: str, tmp_path: Path, local_cluster: str
) -> None:
    from sweep_faults import segfault_on_marked_run

    sweep = parse_sweep(CRASH, source="crash.toml")
    kw: dict[str, Any] = {"workers": 1} if backend == "local" else {"scheduler": local_cluster}
    result = run_sweep(
        sweep, out_dir=tmp_path / "s", figures=False, task_function=segfault_on_marked_run, **kw
    )
    rows = {r["id"]: r for r in _csv(tmp_path / "s" / "sweep.csv")}
    assert rows["name=segfault,seed=0"]["status"] == "failed"
    error = rows["name=segfault,seed=0"]["error"]
    if backend == "local":  # the one worker died first: a new one ran the others
        assert f"({signal.SIGSEGV.name})" in error
    else:
        assert "KilledWorker" in error
    assert rows["name=ok,seed=0"]["status"] == rows["name=fine,seed=0"]["status"] == "complete"
    assert result.runs["complete"] == 2 and result.runs["failed"] == 1
    assert (tmp_path / "s" / "runs" / "name=segfault,seed=0" / "failure.json").is_file()


def test_a_worker_without_the_sweep_directory_sends_the_files_back(tmp_path: Path) -> None:
    # A Dask worker on another machine cannot see the sweep directory: it runs into a
    # temporary directory and returns the files, which the client writes; the same files as a
    # worker writing in place.
    from covcomm.sweep import execute_run
    from covcomm.sweep.store import SweepStore

    sweep = parse_sweep(CRASH.replace('"segfault", ', ""), source="two.toml")
    store = SweepStore(tmp_path / "s")
    store.open_for(sweep)
    try:
        run = sweep.runs[0]
        here = store.task(run, sweep.world)
        away = dataclasses.replace(store.task(run, sweep.world), token="another filesystem")
        local, remote = execute_run(here), execute_run(away)
        assert local.status == remote.status == "complete"
        assert local.files is None and Path(here.staging).is_dir()
        assert sorted(remote.files) == ["scenario.toml", "summary.json", "timeseries.npz"]
        assert not Path(away.staging).exists()
        a = store.commit(here, local)
        with np.load(a / "timeseries.npz") as z:
            in_place = {k: z[k] for k in z.files}
        scenario = (a / "scenario.toml").read_text()
        b = store.commit(away, remote)  # replaces the first: same run id
        assert a == b == tmp_path / "s" / "runs" / run.id
        assert sorted(p.name for p in b.iterdir()) == sorted(remote.files)
        assert (b / "scenario.toml").read_text() == scenario
        with np.load(b / "timeseries.npz") as z:
            assert sorted(z.files) == sorted(in_place)
            assert all(z[k].tobytes() == in_place[k].tobytes() for k in z.files)
    finally:
        store.close()
