"""``covcomm report SWEEP_DIR``, and what a sweep directory refuses: a changed sweep, a second
sweep at the same time."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from covcomm.cli import main
from covcomm.sweep import SweepError, run_sweep
from covcomm.sweep.store import SweepStore

FIGURES = {
    "vs_margin.png",
    "vs_protect_neighbours.png",
    "heatmap_margin__protect_neighbours.png",
    "verdicts.png",
}


def test_report_redraws_the_figures_and_aggregates_again(
    grid_copy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv_before = (grid_copy / "sweep.csv").read_text()
    points_before = json.loads((grid_copy / "summary.json").read_text())["points"]
    shutil.rmtree(grid_copy / "figures")
    for name in ("sweep.csv", "summary.json", "table.md"):
        (grid_copy / name).unlink()
    assert main(["report", str(grid_copy)]) == 0
    assert capsys.readouterr().out.strip() == str(grid_copy / "figures")
    assert {p.name for p in (grid_copy / "figures").iterdir()} == FIGURES
    assert (grid_copy / "sweep.csv").read_text() == csv_before
    assert json.loads((grid_copy / "summary.json").read_text())["points"] == points_before
    table = (grid_copy / "table.md").read_text().split("\n\n")
    assert len(table[0].splitlines()) == 2 + 4  # header, rule, the four grid points
    if len(table) > 1:  # the worst run of each guarantee that broke somewhere
        assert table[1].startswith("| grid point | broken guarantee | held | worst run |")

    run = next((grid_copy / "runs").iterdir())
    assert main(["report", str(grid_copy), str(run)]) == 2
    assert "a sweep directory is reported alone" in capsys.readouterr().err


def test_a_run_of_a_sweep_is_an_ordinary_run_directory(grid_copy: Path) -> None:
    from covcomm.report import load_run

    run = grid_copy / "runs" / "margin=0.002,protect_neighbours=true,seed=1"
    assert sorted(p.name for p in run.iterdir()) == [
        "scenario.toml",
        "summary.json",
        "timeseries.npz",
    ]
    data = load_run(run)  # what covcomm report RUN_DIR draws from
    assert data.world == "kinematic" and data.series["positions"].shape == (100, 14, 2)
    assert data.scenario.seed == 1 and data.scenario.routing.margin == 0.002


def test_a_changed_sweep_file_is_refused_before_anything_runs(
    grid_copy: Path, grid_file: Path, tmp_path: Path
) -> None:
    changed = tmp_path / "grid.toml"
    changed.write_text(grid_file.read_text().replace('"trace.enabled" = false', ""))
    listing = sorted(p.name for p in (grid_copy / "runs").iterdir())
    with pytest.raises(
        SweepError,
        match=r"finished run margin=0\.0,protect_neighbours=false,seed=0 has "
        r"trace\.enabled=False \(the sweep file now gives True\)",
    ):
        run_sweep(changed, out_dir=grid_copy, workers=1)
    assert sorted(p.name for p in (grid_copy / "runs").iterdir()) == listing


def test_more_seeds_extend_the_sweep(grid_copy: Path, grid_file: Path, tmp_path: Path) -> None:
    more = tmp_path / "grid.toml"
    more.write_text(grid_file.read_text().replace("seeds = 2", "seeds = [0, 1, 5]"))
    before = {p.name: p.stat().st_ino for p in (grid_copy / "runs").iterdir()}
    result = run_sweep(more, out_dir=grid_copy, workers=2, figures=False)
    assert result.skipped == 8 and result.status == "complete"
    after = {p.name: p.stat().st_ino for p in (grid_copy / "runs").iterdir()}
    assert {k: after[k] for k in before} == before
    assert sorted(set(after) - set(before)) == sorted(
        f"margin={m},protect_neighbours={p},seed=5"
        for m in ("0.0", "0.002")
        for p in ("false", "true")
    )
    points = json.loads((grid_copy / "summary.json").read_text())["points"]
    assert [p["count"] for p in points] == [3, 3, 3, 3]
    # back to the first file: seed 5's runs stay on disk, outside the sweep
    result = run_sweep(grid_file, out_dir=grid_copy, workers=1, figures=False)
    assert result.skipped == 8 and len(result.orphans) == 4
    assert all(o.endswith(",seed=5") for o in result.orphans)
    points = json.loads((grid_copy / "summary.json").read_text())["points"]
    assert [p["count"] for p in points] == [2, 2, 2, 2]


def test_one_sweep_at_a_time_per_directory(grid_copy: Path, grid_file: Path) -> None:
    holder = SweepStore(grid_copy)
    holder.lock()
    try:
        with pytest.raises(SweepError, match="another covcomm sweep or report is working on it"):
            run_sweep(grid_file, out_dir=grid_copy, workers=1)
        assert main(["report", str(grid_copy)]) == 2
    finally:
        holder.close()
