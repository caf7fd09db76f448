"""The routing side (paper Fig. 3–5): ``constraint.png``, ``multipliers.png``, ``rates.png``.

The constraint c_i = r_i^out − r_i^in starts near −0.06 and then hovers within ~1e-4 of 0 (or
of the routing margin): on a linear axis the start sets the scale and the rest is a flat line.
``constraint.png`` therefore uses a symmetric-log axis, linear within ±:func:`constraint_linthresh`
of 0, so deviations of 1e-5…1e-4 are as visible as the start transient.
"""

from __future__ import annotations

import warnings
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
    annotate_max,
    draw_robots,
    figure,
    legend,
    legend_outside,
    robot_colors,
    row_spans,
)
from covcomm.report.omissions import Omission, Unavailable

__all__ = [
    "BOUND_GID",
    "CONSTRAINT_SCALE",
    "VIOLATORS_SHOWN",
    "WINDUP_FACTOR",
    "constraint_linthresh",
    "draw_constraint",
    "draw_multipliers",
    "draw_rates",
    "multiplier_linthresh",
    "violators",
    "wound_up",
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
_BOUND = {"color": "tab:red", "ls": "-", "lw": 1.6, "alpha": 0.85}
_OTHERS = {"color": "0.65", "lw": 0.7, "alpha": 0.8}
#: gid of the constraint figure's violation-bound segment.
BOUND_GID = "violation_bound"
#: The constraint figure names at most this many violators (the deepest first).
VIOLATORS_SHOWN = 5
#: A multiplier "winds up" when its peak exceeds this many times the median robot's peak.
WINDUP_FACTOR = 10.0


def violators(run: RunData) -> tuple[np.ndarray, np.ndarray, float]:
    """The robots whose c_i went below 0 where the verdict judges the violation.

    Returns
    -------
    order : (V,) int
        Robots with a violation, deepest first.
    depth : (N,)
        max(0, −min c_i) over the judged rows, per robot.
    since_s : float
        Where the judged rows start: the verdict's transient (``verdict.transient_s``), else
        the first instant with every c_i ≥ 0, else 0.
    """
    t, c = run.series["t"], np.asarray(run.series["constraint"], dtype=float)
    bound = run.violation_bound
    since = bound[1] if bound is not None else (run.first_feasible_s or 0.0)
    rows = t >= since
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns: no violation
        low = np.nanmin(c[rows], axis=0) if rows.any() else np.zeros(c.shape[1])
    depth = np.maximum(0.0, -np.nan_to_num(low, nan=0.0))
    order = np.flatnonzero(depth > 0)
    return order[np.argsort(-depth[order], kind="stable")], depth, float(since)


def _constraint_panel(ax: Axes, run: RunData, linthresh: float, *, named: bool) -> list[Artist]:
    """Draw one run's c_i (``named``: its label in the panel title): the deepest violators in
    colour, each with its lowest point marked, the other robots grey (or, for large teams, the
    median and bands), the verdict's bound from its transient on. Returns the legend handles."""
    t = run.series["t"]
    c = np.asarray(run.series["constraint"], dtype=float)
    n = c.shape[1]
    order, depth, since = violators(run)
    shown = order[:VIOLATORS_SHOWN]
    bound = run.violation_bound
    handles: list[Artist] = []
    if n > PER_ROBOT_MAX:
        handles = draw_robots(ax, t, c, color="0.45")
    else:
        rest = [i for i in range(n) if i not in set(shown.tolist())]
        for k, i in enumerate(rest):
            (line,) = ax.plot(t, c[:, i], **_OTHERS)
            if k == 0:
                below = order.size - shown.size
                what = (
                    f"the other {len(rest)} robots ({below} below 0)"
                    if order.size
                    else f"{len(rest)} robots, none below 0"
                )
                line.set_label(what)
                handles.append(line)
    colors = robot_colors(max(n, 1))
    rows = t >= since
    for i in shown:
        color = colors[i] if n <= PER_ROBOT_MAX else "tab:red"
        (line,) = ax.plot(
            t, c[:, i], color=color, lw=1.5, label=f"robot {i}: lowest $c_i$ {-depth[i]:.2g}"
        )
        k = np.flatnonzero(rows)[int(np.nanargmin(c[rows, i]))]
        ax.plot(t[k], c[k, i], "v", color=color, ms=6, mec="black", mew=0.5)
        handles.append(line)
    if n > PER_ROBOT_MAX and order.size > shown.size:
        handles.append(Line2D([], [], color="none", label=f"+{order.size - shown.size} more"))
    ax.set_yscale("symlog", linthresh=linthresh, linscale=1.0)
    ax.axhline(0.0, **_ZERO)
    notes = []
    if bound is not None and float(t[-1]) >= bound[1]:
        ax.hlines(-bound[0], bound[1], float(t[-1]), **_BOUND, gid=BOUND_GID)
        broken = int((depth > bound[0]).sum())
        notes.append(
            f"violation bound −{bound[0]:.2g} after {bound[1]:g} s: "
            + (f"{broken} robot{'s' if broken != 1 else ''} below it" if broken else "held")
        )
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


def _references(runs: Sequence[RunData]) -> list[Artist]:
    """Legend entries of the constraint's reference lines (none of them reads as a robot)."""
    refs: list[Artist] = [Line2D([], [], **_ZERO, label="$c_i = 0$: outflow = inflow")]
    bounds = {r.violation_bound for r in runs} - {None}
    if bounds:
        fractions = {r.scenario.verdict.violation_fraction for r in runs if r.scenario is not None}
        share = f"{100 * fractions.pop():g} % of ∫φ/N" if len(fractions) == 1 else "verdict"
        refs.append(Line2D([], [], **_BOUND, label=f"violation bound ({share})"))
    if any(r.routing_margin > 0 for r in runs):
        refs.append(Line2D([], [], **_MARGIN, label="routing margin"))
    if any(r.first_feasible_s is not None for r in runs):
        refs.append(Line2D([], [], **_FEASIBLE, label="first t, all $c_i \\geq 0$"))
    return refs


def draw_constraint(runs: Sequence[RunData], omitted: list[Omission]) -> Figure:
    """c_i over time, one panel per run, on a shared symmetric-log axis, with the violators
    named and the verdict's bound drawn."""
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
    width = 5.2 * len(usable) + 2.4
    fig = figure(max(width, 9.4), 4.8)
    axes = fig.subplots(1, len(usable), sharey=True, squeeze=False)[0]
    refs = _references(usable)
    for ax, run in zip(axes, usable, strict=True):
        drawn = _constraint_panel(ax, run, linthresh, named=len(usable) > 1)
        if len(usable) == 1:
            legend_outside(ax, [*drawn, *refs], fontsize=7)
        else:
            legend(ax, drawn, fontsize=7)
    if len(usable) > 1:
        legend_outside(axes[-1], refs, fontsize=7)
    axes[0].set_ylabel(r"$c_i = r_i^{out} - r_i^{in}$ at t")
    what = "communication constraint per robot (cf. paper Fig. 3)"
    axis = f"symmetric-log axis, linear within ±{linthresh:g} (grey band)"
    if len(usable) == 1:
        fig.suptitle(usable[0].title(f"{what}\n{axis}"))
    else:
        fig.suptitle(f"{what}\n{axis}")
    return fig


def multiplier_linthresh(peaks: np.ndarray) -> float:
    """Half-width of the linear region of the multipliers' symmetric-log axis: the power of
    ten at or below the median robot's peak λ (so the typical robots fill the linear region
    and the decade above it, and a wound-up one climbs the decades beyond); 1 when no robot's
    λ rose above 0."""
    finite = peaks[np.isfinite(peaks) & (peaks > 0)]
    if finite.size == 0:
        return 1.0
    return float(10.0 ** np.floor(np.log10(np.median(finite))))


def wound_up(peaks: np.ndarray) -> np.ndarray:
    """Robots whose peak λ exceeds :data:`WINDUP_FACTOR` × the median robot's peak, highest
    first."""
    finite = np.where(np.isfinite(peaks), peaks, 0.0)
    typical = float(np.median(finite)) if finite.size else 0.0
    out = np.flatnonzero(finite > WINDUP_FACTOR * typical) if typical > 0 else np.array([], int)
    return out[np.argsort(-finite[out], kind="stable")]


def draw_multipliers(run: RunData) -> Figure:
    """λ_i over time (paper Fig. 5) on a symmetric-log axis, the wind-up marked.

    A multiplier that winds up (:func:`wound_up`: λ_i keeps growing while c_i < 0, e.g. a
    robot whose routes cannot carry its rate) reaches 1e5 while the others stay near 1: on a
    linear axis they are a flat line at 0. The axis is linear within ±:func:`multiplier_linthresh`
    and logarithmic beyond; each wound-up robot's line is drawn thick with its peak marked and
    named, the threshold dotted, and the time it spent above it shaded.
    """
    reason = run.lacks("t", "multipliers", min_rows=2)
    if reason is not None:
        raise Unavailable(reason)
    t = run.series["t"]
    lam = np.asarray(run.series["multipliers"], dtype=float)
    n = run.n_robots
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        peaks = np.nanmax(lam, axis=0)
    linthresh = multiplier_linthresh(peaks)
    wound = wound_up(peaks)
    fig = figure(9.0 if n <= PER_ROBOT_MAX else 8.4, 4.4)
    ax = fig.subplots()
    handles = draw_robots(ax, t, lam)
    ax.set_yscale("symlog", linthresh=linthresh, linscale=1.0)
    extra: list[Artist] = []
    notes = [f"symmetric-log axis, linear within ±{linthresh:g}"]
    if wound.size:
        typical = float(np.median(np.where(np.isfinite(peaks), peaks, 0.0)))
        level = WINDUP_FACTOR * typical
        ax.axhline(level, color="tab:red", ls=":", lw=1.2)
        extra.append(
            Line2D(
                [], [], color="tab:red", ls=":", lw=1.2,
                label=f"wind-up: {WINDUP_FACTOR:g}× the median peak",
            )
        )  # fmt: skip
        colors = robot_colors(max(n, 1))
        for i in wound[:VIOLATORS_SHOWN]:
            color = colors[i] if n <= PER_ROBOT_MAX else "tab:red"
            ax.plot(t, lam[:, i], color=color, lw=2.2)
            k = int(np.nanargmax(lam[:, i]))
            ax.plot(t[k], lam[k, i], "^", color=color, ms=7, mec="black", mew=0.5)
            annotate_max(ax, t[k], lam[k, i], f"robot {i}: λ = {lam[k, i]:.3g} at {t[k]:.2f} s")
            dt = run.dt_s or 0.0
            for a, w in row_spans(lam[:, i] > level, t, dt):
                ax.axvspan(a, a + w, color="tab:red", alpha=0.07, lw=0, gid=BACKGROUND)
        names = ", ".join(str(i) for i in wound[:VIOLATORS_SHOWN])
        more = f" and {wound.size - VIOLATORS_SHOWN} more" if wound.size > VIOLATORS_SHOWN else ""
        notes.append(
            f"wound up (peak > {WINDUP_FACTOR:g}× the median robot's {typical:.2g}): "
            f"robot{'s' if wound.size > 1 else ''} {names}{more}"
        )
    else:
        notes.append(f"no wind-up (every peak within {WINDUP_FACTOR:g}× the median robot's)")
    _robot_legend(ax, handles, n, extra)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"multiplier $\lambda_i$ at t")
    ax.set_title("\n".join(notes), fontsize=9)
    fig.suptitle(run.title("Lagrange multipliers (cf. paper Fig. 5)"))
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
