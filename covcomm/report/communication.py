"""The routing side (paper Fig. 3–5): ``constraint.png``, ``multipliers.png``, ``rates.png``.

The constraint c_i = r_i^out − r_i^in starts near −0.06 and then hovers within ~1e-4 of 0 (or
of the routing margin): on a linear axis the start sets the scale and the rest is a flat line.
``constraint.png`` therefore uses a symmetric-log axis, linear within ±:func:`constraint_linthresh`
of 0, so deviations of 1e-5…1e-4 are as visible as the start transient.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from covcomm.report.data import RunData
from covcomm.report.layout import (
    BACKGROUND,
    PER_ROBOT_MAX,
    draw_robots,
    figure,
    legend,
    legend_outside,
    robot_colors,
)
from covcomm.report.omissions import Omission, Unavailable

__all__ = [
    "CONSTRAINT_SCALE",
    "constraint_linthresh",
    "draw_constraint",
    "draw_multipliers",
    "draw_rates",
]

#: c_i's scale once routes are feasible (faithful runs: the 1st–99th percentile after 2 s
#: lies within ±1.2e-4; paper-slow, kinematic, 60 s).
CONSTRAINT_SCALE = 1e-4


def constraint_linthresh(margin: float) -> float:
    """Half-width of the linear region of the constraint's symmetric-log axis.

    :data:`CONSTRAINT_SCALE`, or a tenth of the routing margin if that is smaller (so the
    margin itself lies on the log part, a decade above the linear region).
    """
    return min(CONSTRAINT_SCALE, margin / 10.0) if margin > 0 else CONSTRAINT_SCALE


def _robot_legend(ax: Axes, handles: list[Artist], n: int, extra: list[Artist]) -> None:
    """Per-robot handles outside on the right; aggregate ones where they cover nothing."""
    if n <= PER_ROBOT_MAX:
        legend_outside(ax, [*handles, *extra], title="robot", title_fontsize=8, fontsize=7)
    else:
        legend(ax, [*handles, *extra])


_ZERO = {"color": "black", "ls": "--", "lw": 1.0}
_MARGIN = {"color": "tab:red", "ls": ":", "lw": 1.3}
_FEASIBLE = {"color": "0.4", "ls": "-.", "lw": 1.0}


def _constraint_panel(ax: Axes, run: RunData, linthresh: float, *, named: bool) -> list[Artist]:
    """Draw one run's c_i (``named``: its label in the panel title); return the robots'
    legend handles."""
    t = run.series["t"]
    handles = draw_robots(ax, t, run.series["constraint"])
    ax.set_yscale("symlog", linthresh=linthresh, linscale=1.0)
    ax.axhline(0.0, **_ZERO)
    notes = []
    margin = run.routing_margin
    if margin > 0:
        ax.axhline(margin, **_MARGIN)
        notes.append(f"margin {margin:g}")
    first = run.first_feasible_s
    if first is not None and first <= float(t[-1]):
        ax.axvline(first, **_FEASIBLE)
        notes.append(f"all $c_i \\geq 0$ first at {first:.2g} s")
    ax.axhspan(-linthresh, linthresh, color="0.92", zorder=0, gid=BACKGROUND)
    ax.set_xlabel("t [s]")
    if named:
        notes.insert(0, run.label + (f" [run {run.status_note}]" if run.status_note else ""))
    ax.set_title("\n".join(notes), fontsize=9)
    ax.grid(alpha=0.3)
    return handles


def draw_constraint(runs: Sequence[RunData], omitted: list[Omission]) -> Figure:
    """c_i over time, one panel per run, on a shared symmetric-log axis."""
    usable = []
    for run in runs:
        reason = run.lacks("t", "constraint", min_rows=2)
        if reason is None:
            usable.append(run)
        elif len(runs) > 1:
            omitted.append(Omission("constraint.png", reason, part=str(run.path)))
        else:
            raise Unavailable(reason)
    if not usable:
        raise Unavailable("; ".join(o.reason for o in omitted[-len(runs) :]))
    linthresh = min(constraint_linthresh(r.routing_margin) for r in usable)
    widest = max(usable, key=lambda r: r.n_robots)
    per_robot = widest.n_robots <= PER_ROBOT_MAX
    width = 5.2 * len(usable) + (1.6 if per_robot else 0.6)
    fig = figure(max(width, 8.6), 4.6)
    axes = fig.subplots(1, len(usable), sharey=True, squeeze=False)[0]
    robot_handles: list[Artist] = []
    for ax, run in zip(axes, usable, strict=True):
        drawn = _constraint_panel(ax, run, linthresh, named=len(usable) > 1)
        if run is widest:
            robot_handles = drawn
    refs: list[Artist] = [Line2D([], [], **_ZERO, label="0")]
    if any(r.routing_margin > 0 for r in usable):
        refs.append(Line2D([], [], **_MARGIN, label="routing margin"))
    if any(r.first_feasible_s is not None for r in usable):
        refs.append(Line2D([], [], **_FEASIBLE, label="first t, all $c_i \\geq 0$"))
    _robot_legend(axes[-1], robot_handles, widest.n_robots, refs)
    axes[0].set_ylabel(r"$c_i = r_i^{out} - r_i^{in}$ at t")
    what = "communication constraint per robot (cf. paper Fig. 3)"
    axis = f"symmetric-log axis, linear within ±{linthresh:g} (grey band)"
    if len(usable) == 1:
        fig.suptitle(usable[0].title(f"{what}\n{axis}"))
    else:
        fig.suptitle(f"{what}\n{axis}")
    return fig


def draw_multipliers(run: RunData) -> Figure:
    """λ_i over time (paper Fig. 5)."""
    reason = run.lacks("t", "multipliers", min_rows=2)
    if reason is not None:
        raise Unavailable(reason)
    n = run.n_robots
    fig = figure(8.6 if n <= PER_ROBOT_MAX else 8.0, 4.2)
    ax = fig.subplots()
    handles = draw_robots(ax, run.series["t"], run.series["multipliers"])
    _robot_legend(ax, handles, n, [])
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"multiplier $\lambda_i$ at t")
    ax.set_title(run.title("Lagrange multipliers (cf. paper Fig. 5)"))
    ax.grid(alpha=0.3)
    return fig


def draw_rates(run: RunData) -> Figure:
    """r_i over time and the time-averaged rate per robot (paper Fig. 4)."""
    reason = run.lacks("t", "rates", min_rows=2)
    if reason is not None:
        raise Unavailable(reason)
    fig = figure(11.0, 4.4)
    ax_t, ax_b = fig.subplots(1, 2, width_ratios=[1.6, 1.0])
    t, r = run.series["t"], run.series["rates"]
    n = r.shape[1]
    handles = draw_robots(ax_t, t, r)
    if n > PER_ROBOT_MAX:
        legend(ax_t, handles)
    ax_t.set_xlabel("t [s]")
    ax_t.set_ylabel(r"rate $r_i = \int_{V_i} f\,\phi\,dq$ at t")
    ax_t.set_title(r"rates $r_i$ vs time" + ("" if n > PER_ROBOT_MAX else " (colour = robot)"))
    ax_t.grid(alpha=0.3)
    mean = r.mean(axis=0)
    if n <= PER_ROBOT_MAX:
        ax_b.bar(np.arange(n), mean, color=robot_colors(n), edgecolor="black", lw=0.5)
        ax_b.set_xticks(np.arange(n))
    else:
        # One step outline, filled, instead of n bars of width 1: the same area, drawn as one
        # patch (10 000 bars cost 19 s to draw).
        ax_b.stairs(mean, np.arange(n + 1) - 0.5, fill=True, color="tab:blue", lw=0)
        ax_b.set_xlim(-0.5, n - 0.5)
        ax_b.set_ylim(bottom=0.0)
        ax_b.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
    ax_b.set_xlabel("robot i")
    ax_b.set_ylabel(r"time-averaged rate $\bar r_i$")
    ax_b.set_title("mean rate per robot (cf. paper Fig. 4)")
    ax_b.grid(axis="y", alpha=0.3)
    for ax in (ax_t, ax_b):  # rates of large teams are 1e-4: a common factor, not 0.00014
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 4))
    fig.suptitle(run.title("information rates"))
    return fig
