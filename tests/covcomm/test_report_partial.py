"""Every run directory the run driver can leave behind is read: what cannot be drawn is
listed with its reason, unreadable data raises one clear RunDataError."""

from __future__ import annotations

import json
import shutil
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from report_runs import rewrite_series, synthetic_run

from covcomm.report import NothingToDraw, RunDataError, draw_figures, load_run, make_figures
from covcomm.report.layout import settle_legends

SINGLE = {
    "network.png",
    "constraint.png",
    "rates.png",
    "multipliers.png",
    "coverage.png",
    "stationary.png",
    "safety.png",
}


def _truncate(run: Path, rows: int) -> None:
    """Keep the first ``rows`` rows of every per-row array (as an interrupted run writes)."""
    with np.load(run / "timeseries.npz") as z:
        s = z["t"].shape[0]
        arrays = {k: (z[k][:rows] if z[k].ndim and z[k].shape[0] == s else z[k]) for k in z.files}
    np.savez(run / "timeseries.npz", **arrays)


def _summary(run: Path, **changes: object) -> None:
    path = run / "summary.json"
    data = json.loads(path.read_text())
    data.update(changes)
    path.write_text(json.dumps(data))


def test_interrupted_run_with_fewer_rows_is_drawn_and_says_so(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "cut")
    _truncate(run, 12)
    _summary(run, status="interrupted", steps=12, sim_time_s=1.2, stationary_fraction=None)
    figures, omitted = draw_figures([load_run(run)])
    assert set(figures) == SINGLE and omitted == []
    for name, fig in figures.items():
        titles = [fig.get_suptitle()] + [ax.get_title() for ax in fig.axes]
        assert any("[run interrupted at t = 1.2 s]" in t for t in titles), name


def test_failed_run_names_its_error(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "boom")
    _truncate(run, 5)
    _summary(run, status="failed", error="MemoryError: cannot allocate", sim_time_s=0.5)
    figures, omitted = draw_figures([load_run(run)])
    assert set(figures) == SINGLE and omitted == []
    assert (
        figures["coverage.png"]
        .axes[0]
        .get_title()
        .endswith("[run failed at t = 0.5 s: MemoryError: cannot allocate]")
    )


def test_no_rows_nothing_drawn_every_figure_accounted(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "empty")
    _truncate(run, 0)
    _summary(run, status="interrupted", steps=0, sim_time_s=0.0, stationary_fraction=[])
    with pytest.raises(NothingToDraw) as info:
        make_figures(run)
    assert not (run / "figures").exists()  # nothing written, no empty folder
    why = f"{run}: timeseries.npz has 0 rows"
    status = "(run interrupted at t = 0 s)"
    assert str(info.value) == (  # one line: the distinct reasons
        f"nothing to draw: {why} (no rows to draw) {status}; "
        f"{why} (at least 2 rows to draw over time) {status}"
    )
    report = info.value.report
    assert report.written == ()
    assert {o.figure for o in report.omitted} == SINGLE
    assert all(o.part is None for o in report.omitted)
    lines = report.lines()
    assert len(lines) == len(SINGLE)
    for line in lines:
        assert line.split(" ")[0] in SINGLE and " not drawn: " in line
        assert why in line and status in line and "\n" not in line


def test_one_row_draws_a_snapshot_only(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "one")
    _truncate(run, 1)
    _summary(run, status="interrupted", sim_time_s=0.1)
    report = make_figures(run)
    assert report.names == {"network.png", "stationary.png"}
    reasons = {o.figure: o.reason for o in report.omitted}
    assert set(reasons) == SINGLE - report.names
    assert all("1 row (at least 2 rows to draw over time)" in r for r in reasons.values())


def test_missing_timeseries(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "gone")
    (run / "timeseries.npz").unlink()
    _summary(run, status="interrupted", steps=0, sim_time_s=0.0, stationary_fraction=[])
    with pytest.raises(NothingToDraw) as info:
        make_figures(run)
    assert str(info.value) == (
        f"nothing to draw: run directory {run} has no timeseries.npz (run interrupted at t = 0 s)"
    )
    assert {o.figure for o in info.value.report.omitted} == SINGLE
    # interrupted between creating the directory and the loop: scenario.toml and the
    # recorder's unfinalised folder only
    (run / "summary.json").unlink()
    (run / ".timeseries.partial").mkdir()
    with pytest.raises(NothingToDraw, match=r"has no timeseries\.npz \(only an unfinalised "):
        make_figures(run)
    assert not (run / "figures").exists()


def test_missing_array_omits_only_its_figure(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "paper-slow")
    rewrite_series(run, multipliers=None)
    figures, omitted = draw_figures([load_run(run)])
    assert set(figures) == SINGLE - {"multipliers.png"}
    assert [str(o) for o in omitted] == [
        f"multipliers.png not drawn: {run}: timeseries.npz has no multipliers"
    ]


def test_wrong_shape_is_named(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "paper-slow")
    rewrite_series(run, rates=np.zeros((50, 3)))
    _, omitted = draw_figures([load_run(run)])
    assert [str(o) for o in omitted] == [
        f"rates.png not drawn: {run}: timeseries.npz rates has shape (50, 3), expected (50, 4)"
    ]


def test_overlay_leaves_out_a_run_it_cannot_use(tmp_path: Path) -> None:
    good = synthetic_run(tmp_path, "paper-slow")
    empty = synthetic_run(tmp_path, "paper-fast")
    _truncate(empty, 0)
    _summary(empty, status="interrupted", stationary_fraction=[])
    report = make_figures([good, empty], tmp_path / "cmp")
    assert report.names == {"coverage.png", "constraint.png", "stationary.png", "safety.png"}
    assert {(o.figure, o.part) for o in report.omitted} == {
        ("coverage.png", str(empty)),
        ("constraint.png", str(empty)),
        ("stationary.png", str(empty)),
        ("safety.png", str(empty)),
    }
    assert all(line.split(": ")[0].endswith(f"drawn without {empty}") for line in report.lines())
    assert all("timeseries.npz has 0 rows" in line for line in report.lines())
    figures, _ = draw_figures([load_run(good), load_run(empty)])
    assert len(figures["constraint.png"].axes) == 1


def test_scenario_that_does_not_load_costs_the_network_only(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "paper-slow")
    toml = (run / "scenario.toml").read_text().replace("[motion]", "[motion]\nnot_a_key = 1")
    (run / "scenario.toml").write_text(toml)
    figures, omitted = draw_figures([load_run(run)])
    assert set(figures) == SINGLE - {"network.png"}
    (line,) = [str(o) for o in omitted]
    assert line.startswith(f"network.png not drawn: {run / 'scenario.toml'} does not load")
    assert "not_a_key" in line


@pytest.mark.parametrize(
    ("damage", "match"),
    [
        ("truncated", r"timeseries\.npz is unreadable \(not a complete zip archive: \d+ bytes\)"),
        ("empty-npz", r"timeseries\.npz is unreadable \(an empty file\)"),
        ("bad-member", r"timeseries\.npz is unreadable \(members \['t'\] are not arrays\)"),
        ("not-json", r"summary\.json is unreadable \(JSONDecodeError"),
        ("json-list", r"summary\.json holds a JSON list, not an object"),
        ("not-toml", r"scenario\.toml is unreadable \(TOMLDecodeError"),
        ("no-files", r"is not a run directory \(no timeseries\.npz, summary\.json or scenario"),
        ("no-dir", r"is not a directory"),
    ],
)
def test_unreadable_data_raises_one_line(tmp_path: Path, damage: str, match: str) -> None:
    run = synthetic_run(tmp_path, "bad")
    npz = run / "timeseries.npz"
    if damage == "truncated":
        data = npz.read_bytes()
        npz.write_bytes(data[: len(data) // 2])
    elif damage == "empty-npz":
        npz.write_bytes(b"")
    elif damage == "bad-member":  # a complete zip whose member is not an array
        npz.unlink()
        with zipfile.ZipFile(npz, "w") as zf:
            zf.writestr("t.npy", b"not an array")
    elif damage == "not-json":
        (run / "summary.json").write_text('{"status": "compl')
    elif damage == "json-list":
        (run / "summary.json").write_text("[]")
    elif damage == "not-toml":
        (run / "scenario.toml").write_text("name = \n")
    elif damage == "no-files":
        for p in run.iterdir():
            p.unlink()
    else:
        shutil.rmtree(run)
    with pytest.raises(RunDataError, match=match) as info:
        make_figures(run)
    assert isinstance(info.value, ValueError)  # the CLI's "bad input"
    assert str(run) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"safety": "x"}, r'summary\.json: safety = "x" must be an object'),
        ({"safety": {"contacts": [1]}}, r"summary\.json: safety\.contacts = \[1\] must be an"),
        (
            {"safety": {"contacts": {"robot_robot": [2]}}},
            r"safety\.contacts\.robot_robot = \[2\] must be a number",
        ),
        ({"stationary_fraction": "x"}, r'stationary_fraction = "x" must be an array'),
        ({"stationary_fraction": ["x"]}, r"stationary_fraction must be an array of numbers"),
        ({"sim_time_s": "1"}, r'sim_time_s = "1" must be a number'),
        ({"sim_time_s": True}, r"sim_time_s = true must be a number"),
        ({"status": 3}, r"status = 3 must be a string"),
    ],
    ids=[
        "safety",
        "contacts",
        "contact-count",
        "fraction",
        "fraction-item",
        "time",
        "bool",
        "status",
    ],
)
def test_wrong_typed_summary_field_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], change: dict, match: str
) -> None:
    """A summary.json that parses but holds a field of the wrong type: one line naming the
    file and the field, exit 2 from covcomm report (was a traceback, exit 1)."""
    from covcomm.cli import main

    run = synthetic_run(tmp_path, "typed")
    _summary(run, **change)
    with pytest.raises(RunDataError, match=match):
        load_run(run)
    assert main(["report", str(run), "--out", str(tmp_path / "figs")]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {run / 'summary.json'}: ")
    assert not (tmp_path / "figs").exists()


def test_degenerate_values_draw_without_warnings(tmp_path: Path) -> None:
    """One robot (no pairs: infinite separations), NaN rows of c_i: drawn, no warning."""
    one = synthetic_run(tmp_path, "one-robot", n=1)
    many = synthetic_run(tmp_path, "nan", n=4)
    c = np.load(many / "timeseries.npz")["constraint"].copy()
    c[10:20] = np.nan
    rewrite_series(many, constraint=c, min_body_gap=np.full(50, np.inf))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for run in (one, many):
            figures, omitted = draw_figures([load_run(run)])
            assert set(figures) == SINGLE and omitted == []
            for fig in figures.values():
                settle_legends(fig)
                fig.draw_without_rendering()
    figures, _ = draw_figures([load_run(one)])
    sep_ax = figures["safety.png"].axes[2]
    assert not any(t.get_text().startswith("min ") for t in sep_ax.texts)  # no closest pair
