"""Figures that show what a researcher looks for: every robot's multiplier next to a wound-up
one, the violators and the bound of the constraint, the overlaid safety of several runs, and
``covcomm report --help`` naming the overlays."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.axes import Axes
from report_runs import legend_overlaps, rewrite_series, synthetic_run

from covcomm.report import OVERLAY_FIGURES, draw_figures, load_run
from covcomm.report.communication import BOUND_GID, WINDUP_FACTOR, multiplier_linthresh, wound_up
from covcomm.report.layout import settle_legends

S, N = 50, 4  # rows (Δt = 0.1 s) and robots of a synthetic run
ROOT = Path(__file__).resolve().parents[2]


def _screen_y(ax: Axes, y: float) -> float:
    """Height of data value ``y`` above the axes' bottom, as a fraction of the axes."""
    px = ax.transData.transform([[0.0, y]])[0, 1]
    return float((px - ax.bbox.y0) / ax.bbox.height)


# ---------------------------------------------------------------------- multipliers
def test_multipliers_show_every_robot_and_mark_the_wind_up(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "guarded-fast")
    t = np.arange(S) * 0.1
    lam = np.outer(np.sin(np.pi * t / t[-1]), [0.5, 1.0, 2.0, 0.0]) + 1e-3
    lam[:, 3] = 1.3e5 * (t / t[-1]) ** 3  # robot 3 winds up to 1.3e5
    rewrite_series(run, multipliers=lam)
    peaks = lam.max(axis=0)
    assert wound_up(peaks).tolist() == [3]
    median = float(np.median(peaks))
    assert multiplier_linthresh(peaks) == pytest.approx(10.0 ** np.floor(np.log10(median)))
    figures, _ = draw_figures([load_run(run)])
    fig = figures["multipliers.png"]
    (ax,) = fig.axes
    assert ax.get_yscale() == "symlog"
    assert ax.yaxis.get_transform().linthresh == pytest.approx(multiplier_linthresh(peaks))
    # Every robot is visible: the smallest peak (0.5) stands > 5 % of the axes above 0, and
    # the wound-up robot's 1.3e5 stays inside the view. (A linear axis puts 0.5 at 4e-6.)
    assert _screen_y(ax, 0.5) - _screen_y(ax, 0.0) > 0.05
    assert 0.0 < _screen_y(ax, 1.3e5) <= 1.0
    # The wind-up is marked: the threshold dotted at 10× the median peak, the peak named.
    dotted = [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"]
    assert [tuple(ln.get_ydata()) for ln in dotted] == [(WINDUP_FACTOR * median,) * 2]
    assert any(a.get_text().startswith("robot 3: λ = 1.3e+05") for a in ax.texts)
    assert "robot 3" in ax.get_title()
    settle_legends(fig)
    assert legend_overlaps(fig) == []


def test_multipliers_without_wind_up_say_so(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "paper-slow")
    figures, _ = draw_figures([load_run(run)])
    (ax,) = figures["multipliers.png"].axes
    assert "no wind-up" in ax.get_title()
    assert not [ln for ln in ax.get_lines() if ln.get_linestyle() == ":"]


# ---------------------------------------------------------------------- constraint
def test_constraint_names_the_violators_and_draws_the_bound(tmp_path: Path) -> None:
    run = synthetic_run(tmp_path, "paper-slow")
    c = np.load(run / "timeseries.npz")["constraint"].copy()
    c = np.abs(c) + 1e-5  # every robot feasible ...
    c[:5] = -0.06  # ... after the λ = 0 start (inside the 1 s transient: not judged)
    c[30, 2] = -0.03  # robot 2 breaks the bound (0.1 · 0.644 / 4 = 0.0161) at t = 3 s
    c[40, 1] = -0.001  # robot 1 dips below 0, within the bound
    rewrite_series(run, constraint=c)
    fig = draw_figures([load_run(run)])[0]["constraint.png"]
    (ax,) = fig.axes
    bound = 0.1 * 0.644 / N
    (line,) = [c for c in ax.collections if c.get_gid() == BOUND_GID]
    ((x0, y0), (x1, y1)) = line.get_segments()[0]
    assert (x0, x1) == pytest.approx((1.0, 4.9)) and y0 == y1 == pytest.approx(-bound)
    assert "1 robot below it" in ax.get_title()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:3] == [
        "the other 2 robots (0 below 0)",
        "robot 2: lowest $c_i$ -0.03",
        "robot 1: lowest $c_i$ -0.001",
    ]
    assert "0" not in labels  # no entry that reads as one more robot
    assert "violation bound (10 % of ∫φ/N)" in labels
    # the lowest point of each violator is marked
    marks = sorted((round(float(ln.get_xdata()[0]), 9), float(ln.get_ydata()[0]))
                   for ln in ax.get_lines() if ln.get_marker() == "v")  # fmt: skip
    assert marks == [(3.0, -0.03), (4.0, -0.001)]


# ---------------------------------------------------------------------- safety overlay
def test_overlay_draws_safety_in_units_of_the_bounds(tmp_path: Path) -> None:
    slow = synthetic_run(tmp_path, "paper-slow", seed=1)  # α = 0.1
    fast = synthetic_run(tmp_path, "paper-fast", seed=2, world="mujoco")  # α = 0.5
    figures, omitted = draw_figures([load_run(slow), load_run(fast)])
    assert set(OVERLAY_FIGURES) == set(figures) >= {"safety.png"} and omitted == []
    fig = figures["safety.png"]
    gap_ax, sep_ax, speed_ax = fig.axes
    assert gap_ax.get_yscale() == "symlog" and "gap" in gap_ax.get_ylabel()
    assert sep_ax.get_ylabel() == "point separation / 2ρ"
    assert speed_ax.get_ylabel() == "fastest point / α"
    for ax in (sep_ax, speed_ax):  # the bound of every run at 1
        dashed = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        assert [tuple(ln.get_ydata()) for ln in dashed] == [(1.0, 1.0)]
    for run, alpha in ((slow, 0.1), (fast, 0.5)):
        data = load_run(run).series
        label = load_run(run).label
        (sep,) = [ln for ln in sep_ax.get_lines() if ln.get_label().startswith(label)]
        np.testing.assert_allclose(sep.get_ydata()[:-1], data["min_point_separation"] / 0.16)
        (v,) = [ln for ln in speed_ax.get_lines() if ln.get_label().startswith(label)]
        np.testing.assert_allclose(v.get_ydata()[:-1], data["max_point_speed"].max(1) / alpha)
    settle_legends(fig)
    assert legend_overlaps(fig) == []


def test_overlay_leaves_a_run_out_of_a_panel_and_says_so(tmp_path: Path) -> None:
    a = synthetic_run(tmp_path, "paper-slow", seed=1)
    b = synthetic_run(tmp_path, "paper-fast", seed=2)
    rewrite_series(b, max_point_speed=None)
    figures, omitted = draw_figures([load_run(a), load_run(b)])
    assert len(figures["safety.png"].axes) == 3
    assert [(o.figure, o.part) for o in omitted] == [("safety.png", f"{b} in the speed panel")]


def test_report_help_names_every_overlay() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "covcomm", "report", "--help"],
        capture_output=True, text=True, check=True, cwd=ROOT,
        env={"PYTHONPATH": str(ROOT), "COLUMNS": "200", "PATH": "/usr/bin:/bin"},
    ).stdout  # fmt: skip
    for name in OVERLAY_FIGURES:
        assert name in out, name
    assert "2ρ" in out and "α" in out
