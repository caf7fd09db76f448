"""safety.png shows what happened to the bodies: the body gap against 0 and the contacts,
counted in the title and marked in time."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.text import Text
from report_runs import rewrite_series, synthetic_run

from covcomm.report import draw_figures, load_run
from covcomm.report.safety import DISC_GAP_LABEL, GAP_LINTHRESH_MM, contact_counts
from covcomm.run import run_scenario
from covcomm.scenario import apply_overrides, load_scenario

S = 50  # rows of a synthetic run, Δt = 0.1 s


def _safety(run: Path) -> Figure:
    figures, omitted = draw_figures([load_run(run)])
    assert "safety.png" in figures, omitted
    return figures["safety.png"]


def _title_counts(ax: Axes) -> dict[str, int]:
    title = ax.get_title()
    return {k: int(v) for k, v in re.findall(r"(robot–(?:robot|wall|AP)) (\d+)", title)}


def _lanes(fig: Figure) -> dict[str, list[tuple[float, float]]]:
    """Contact strip: lane label → (start, width) spans of its marks, s."""
    strip = fig.axes[1]
    labels = [t.get_text() for t in strip.get_yticklabels()]
    spans: dict[str, list[tuple[float, float]]] = {label: [] for label in labels}
    for coll in strip.collections:
        assert isinstance(coll, PolyCollection)
        for path in coll.get_paths():
            x, y = path.vertices[:, 0], path.vertices[:, 1]
            lane = labels[int(round(float(y.mean())))]
            spans[lane].append((float(x.min()), float(x.max() - x.min())))
    return spans


def test_title_counts_and_marks_follow_contact_events(tmp_path: Path) -> None:
    events = np.zeros((S, 3), np.int64)
    events[10:13, 0] = [4, 7, 2]  # robot–robot over rows 10, 11, 12
    events[30, 0] = 1
    events[20, 1] = 5  # robot–wall at row 20
    run = synthetic_run(tmp_path, "contact", contact_events=events)
    fig = _safety(run)
    gap_ax = fig.axes[0]
    assert _title_counts(gap_ax) == {"robot–robot": 14, "robot–wall": 5, "robot–AP": 0}
    assert "summary.json" not in gap_ax.get_title()  # counted from the per-step array
    lanes = _lanes(fig)
    assert set(lanes) == {
        "robot–robot (14)",
        "robot–wall (5)",
        "robot–AP (0)",
        "gap < 0 (0 intervals)",
    }
    # rows 10–12 are one mark [1.0, 1.3) s, row 30 another [3.0, 3.1) s
    np.testing.assert_allclose(lanes["robot–robot (14)"], [(1.0, 0.3), (3.0, 0.1)], atol=1e-9)
    np.testing.assert_allclose(lanes["robot–wall (5)"], [(2.0, 0.1)], atol=1e-9)
    assert lanes["robot–AP (0)"] == []
    assert contact_counts(load_run(run)) == (
        {"robot_robot": 14, "robot_wall": 5, "robot_ap": 0},
        "contact_events",
    )


def test_without_contact_events_the_summary_counts_and_overlaps_are_marked(
    tmp_path: Path,
) -> None:
    contacts = {"robot_robot": 2682, "robot_wall": 0, "robot_ap": 400}
    onsets = {"robot_robot": 12, "robot_wall": 0, "robot_ap": 3}
    run = synthetic_run(
        tmp_path,
        "overlap",
        summary={"safety": {"two_rho_m": 0.16, "contacts": contacts, "contact_onsets": onsets}},
    )
    gap = np.full(S, 0.05)
    gap[[5, 6, 7, 40]] = [-1e-3, -2e-4, -1e-3, -5e-5]  # m: overlaps of 1 mm and less
    rewrite_series(run, min_body_gap=gap)
    fig = _safety(run)
    gap_ax = fig.axes[0]
    assert _title_counts(gap_ax) == {"robot–robot": 2682, "robot–wall": 0, "robot–AP": 400}
    assert "robot–robot 2682 (12 episodes)" in gap_ax.get_title()
    assert "totals from summary.json" in gap_ax.get_title()
    lanes = _lanes(fig)
    assert list(lanes) == ["gap < 0 (4 intervals)"]
    np.testing.assert_allclose(lanes["gap < 0 (4 intervals)"], [(0.5, 0.3), (4.0, 0.1)], atol=1e-9)
    # The body-gap axis shows sub-millimetre overlaps: symlog, linear within ±1 mm, 0 and
    # the deepest overlap inside the view, in mm.
    assert gap_ax.get_yscale() == "symlog"
    assert gap_ax.yaxis.get_transform().linthresh == GAP_LINTHRESH_MM == 1.0
    lo, hi = gap_ax.get_ylim()
    assert lo < -1.0 < 0.0 < 50.0 < hi
    assert any("min -1 mm" in t.get_text() for t in gap_ax.texts)
    # 0.2 mm of overlap is far from 0 on the axis: > 5 % of its height
    y = gap_ax.transData.transform([[0, 0.0], [0, -0.2]])[:, 1]
    assert y[0] - y[1] > 0.05 * gap_ax.bbox.height


def test_no_contact_record_says_so(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "bare", summary={"safety": None})
    fig = _safety(run)
    assert fig.axes[0].get_title() == "contact events: not recorded"
    assert contact_counts(load_run(run)) == (None, "")


def test_panels_follow_the_arrays(tmp_path: Path) -> None:
    """Each panel is drawn when its arrays are there; the report names what was left out."""
    run = synthetic_run(tmp_path, "no-gap")
    rewrite_series(run, min_body_gap=None, max_point_speed=None)
    figures, omitted = draw_figures([load_run(run)])
    fig = figures["safety.png"]
    assert len(fig.axes) == 1  # only the point separation
    assert [o.part for o in omitted] == ["the body-gap and contact panels", "the speed panel"]
    assert all("has no min_body_gap" in o.reason for o in omitted[:1])
    # Without min_point_separation the closest pair comes from the positions (at t_k).
    rewrite_series(run, min_point_separation=None)
    figures, _ = draw_figures([load_run(run)])
    (line,) = [ln for ln in figures["safety.png"].axes[0].get_lines() if "at t" in ln.get_label()]
    p = load_run(run).series["positions"]
    want = np.linalg.norm(p[:, 0] - p[:, 1], axis=-1)  # neighbours on the ring are closest
    np.testing.assert_allclose(line.get_ydata(), want, rtol=1e-12)


def test_real_run_counts_match_its_summary(tmp_path: Path) -> None:
    """A real kinematic run: the title's counts are the summary's, per kind."""
    scenario = apply_overrides(load_scenario("paper-fast"), ["trace.enabled=false"])
    res = run_scenario(
        scenario, world="kinematic", out_dir=tmp_path / "run", duration_s=0.3, figures=False
    )
    run = load_run(res.out_dir)
    fig = _safety(res.out_dir)
    counts, _ = contact_counts(run)
    assert counts is not None
    want = {"robot–robot": counts["robot_robot"], "robot–wall": counts["robot_wall"]}
    want["robot–AP"] = counts["robot_ap"]
    assert _title_counts(fig.axes[0]) == want
    gap = run.series["min_body_gap"]
    assert np.isfinite(gap).all()
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == DISC_GAP_LABEL]
    # the kinematic world has discs and control intervals, no chassis and no physics steps
    fig.draw_without_rendering()
    words = " ".join(t.get_text() for t in fig.findobj(Text))
    assert "pair × control interval" in fig.axes[0].get_title()
    assert "chassis" not in words and "physics" not in words
    # steps over [t_k, t_k + Δt): one more x than rows, the last interval's end
    assert line.get_drawstyle() == "steps-post"
    np.testing.assert_allclose(line.get_ydata()[:-1], 1e3 * gap)
    assert line.get_xdata()[-1] == pytest.approx(run.series["t"][-1] + run.dt_s)
