"""Figures a person can read: the constraint's ±1e-4 is visible, no legend covers data, and
teams of 100 and 400 robots draw without warnings."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from report_runs import legend_overlaps, rewrite_series, synthetic_run, team_scenario

from covcomm.report import draw_figures, load_run, make_figures
from covcomm.report.communication import CONSTRAINT_SCALE, constraint_linthresh
from covcomm.report.layout import PER_ROBOT_MAX, settle_legends
from covcomm.run import run_scenario


@pytest.fixture(scope="module")
def teams(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    """Real kinematic runs of 100 and 400 robots, 0.2 s (20 rows)."""
    root = tmp_path_factory.mktemp("teams")
    return {
        n: run_scenario(
            team_scenario(n), world="kinematic", out_dir=root / f"n{n}", duration_s=0.2,
            figures=False,
        ).out_dir
        for n in (100, 400)
    }  # fmt: skip


def _settled(figures: dict[str, Figure]) -> dict[str, Figure]:
    for fig in figures.values():
        settle_legends(fig)
    return figures


# ---------------------------------------------------------------------- constraint axis
def test_linthresh_rule() -> None:
    assert constraint_linthresh(0.0) == CONSTRAINT_SCALE == 1e-4
    assert constraint_linthresh(0.002) == 1e-4  # guarded-*: the margin sits a decade above
    assert constraint_linthresh(5e-4) == pytest.approx(5e-5)


@pytest.mark.parametrize(("margin", "linthresh"), [(0.0, 1e-4), (5e-4, 5e-5)])
def test_constraint_axis_shows_1e4(tmp_path: Path, margin: float, linthresh: float) -> None:
    run = synthetic_run(tmp_path, "paper-slow", margin=margin)
    figures, _ = draw_figures([load_run(run)])
    (ax,) = figures["constraint.png"].axes
    assert ax.get_yscale() == "symlog"
    assert ax.yaxis.get_transform().linthresh == pytest.approx(linthresh)
    lo, hi = ax.get_ylim()
    assert lo < -0.05  # the start transient (-0.06) stays in view
    # +1e-4 and -1e-4 are far apart on screen: > 15 % of the axes' height (a linear axis
    # spanning the transient puts them < 0.5 % apart)
    y = ax.transData.transform([[0, 1e-4], [0, -1e-4]])[:, 1]
    assert y[0] - y[1] > 0.15 * ax.bbox.height
    dashed = [tuple(ln.get_ydata()) for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    dotted = [tuple(ln.get_ydata()) for ln in ax.get_lines() if ln.get_linestyle() == ":"]
    assert dashed == [(0.0, 0.0)]
    assert dotted == ([(margin, margin)] if margin > 0 else [])  # the routing margin


# ---------------------------------------------------------------------- legends
def test_no_legend_covers_data(tmp_path: Path, teams: dict[int, Path]) -> None:
    slow = synthetic_run(tmp_path, "paper-slow", seed=1, body_speed=True)
    fast = synthetic_run(tmp_path, "paper-fast", seed=2, margin=0.002)
    # the reported cases: a curve ending where the legend used to be (lower right of the
    # overlay), and a full-height last bar under an upper-right legend
    rewrite_series(fast, coverage=np.linspace(0.45, 0.60, 50) ** 1.0)
    moving = np.zeros((50, 4), bool)
    moving[:, :3] = np.arange(50)[:, None] % 3 == 0
    rewrite_series(slow, moving=moving)
    cases = {
        "slow": [slow],
        "overlay": [slow, fast],
        "n100": [teams[100]],
        "overlay-n100": [teams[100], fast],
    }
    checked = 0
    for name, dirs in cases.items():
        figures, _ = draw_figures([load_run(d) for d in dirs])
        for fig_name, fig in _settled(figures).items():
            assert legend_overlaps(fig) == [], (name, fig_name)
            checked += sum(ax.get_legend() is not None for ax in fig.axes)
    assert checked > 20


def test_legend_moves_off_data(tmp_path: Path) -> None:
    """Data in the upper-right corner push the legend elsewhere (a corner or outside)."""
    run = synthetic_run(tmp_path, "paper-slow")
    rewrite_series(run, coverage=np.linspace(0.3, 0.644, 50))  # ends on ∫φ, top right
    figures, _ = draw_figures([load_run(run)])
    fig = figures["coverage.png"]
    ax = fig.axes[0]
    fig.draw_without_rendering()
    before = ax.get_legend().get_window_extent()
    assert legend_overlaps(fig) != []  # where it starts, it covers the curve
    settle_legends(fig)
    assert legend_overlaps(fig) == []
    assert ax.get_legend().get_window_extent().bounds != before.bounds


# ---------------------------------------------------------------------- large teams
@pytest.mark.parametrize("n", [100, 400])
def test_large_teams_draw_without_warnings(n: int, teams: dict[int, Path], tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        report = make_figures(teams[n], tmp_path / "figs")
    assert report.omitted == ()
    assert len(report.written) == 7
    figures, _ = draw_figures([load_run(teams[n])])
    for name, fig in figures.items():
        for ax in fig.axes:
            # no per-robot lines or legend entries: median and bands instead
            assert len(ax.get_lines()) < PER_ROBOT_MAX, (name, len(ax.get_lines()))
            leg = ax.get_legend()
            assert leg is None or len(leg.get_texts()) <= 8, name
    (ax,) = figures["constraint.png"].axes
    bands = [c for c in ax.collections if isinstance(c, PolyCollection)]
    assert {c.get_label() for c in bands} >= {f"min–max of {n} robots", "10–90 % of robots"}
    c = load_run(teams[n]).series["constraint"]
    (median,) = [ln for ln in ax.get_lines() if ln.get_label() == "median over robots"]
    np.testing.assert_allclose(median.get_ydata(), np.median(c, axis=1))
    full = next(b for b in bands if b.get_label().startswith("min–max"))
    ys = np.concatenate([p.vertices[:, 1] for p in full.get_paths()])
    assert ys.min() == pytest.approx(c.min()) and ys.max() == pytest.approx(c.max())


@pytest.mark.parametrize("n", [100, 400])
def test_large_teams_mean_rates_are_one_step_patch(n: int, teams: dict[int, Path]) -> None:
    """One patch, not n bars (10 000 bars took 19 s): its steps are the robots' mean rates."""
    from matplotlib.patches import StepPatch

    figures, _ = draw_figures([load_run(teams[n])])
    ax_b = figures["rates.png"].axes[1]
    (patch,) = [p for p in ax_b.patches if isinstance(p, StepPatch)]
    assert len(ax_b.patches) == 1
    values, edges, baseline = patch.get_data()
    np.testing.assert_array_equal(values, load_run(teams[n]).series["rates"].mean(axis=0))
    np.testing.assert_array_equal(edges, np.arange(n + 1) - 0.5)
    assert baseline == 0.0
    assert len(ax_b.get_xticks()) <= 7  # readable robot numbers at any n
