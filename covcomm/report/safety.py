"""``safety.png``: what happened to the bodies, the controlled points and the speed bound.

Panels, top to bottom, each drawn when its arrays are present (any world):

1. **Bodies** — ``min_body_gap`` (smallest chassis clearance — in the kinematic world, disc
   clearance — to another chassis, a wall or a mast during each control interval; negative =
   overlap) against 0, on a symmetric-log axis linear within ±:data:`GAP_LINTHRESH_MM`, so
   sub-millimetre overlaps show next to gaps of centimetres. The title counts contact events
   (pair × physics step; kinematic world: pair × control interval) by kind.
2. **Contacts** — a strip of lanes, one per contact kind, marking the control intervals with
   contact events (``contact_events (S, 3)``), and one marking intervals with a negative body
   gap. Without ``contact_events`` the counts come from ``summary.json`` ``safety.contacts``
   and only the overlap lane has times.
3. **Points** — ``min_point_separation`` (interval minimum; else the closest pair of
   ``positions`` at t_k) against 2ρ.
4. **Speed** — the fastest robot's point speed (``max_point_speed``, interval maximum; else
   ``point_speed`` at t_k) against α, with the chassis speed when ``body_speed`` is present.

Several runs (``covcomm report A B``): :func:`draw_safety_overlay`, one line per run in each of
the body gap against 0, the point separation in units of the run's 2ρ against 1, and the
fastest point in units of the run's α against 1 (runs of different ρ and α share one bound).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter
from scipy.spatial import cKDTree

from covcomm.report.data import CONTACT_KINDS, RunData
from covcomm.report.layout import (
    BACKGROUND,
    RUN_COLORS,
    annotate_min,
    figure,
    interval_steps,
    legend,
    row_spans,
)
from covcomm.report.omissions import Omission, Unavailable

__all__ = [
    "DISC_GAP_LABEL",
    "GAP_LABEL",
    "GAP_LINTHRESH_MM",
    "KIND_LABELS",
    "contact_counts",
    "draw_safety",
    "draw_safety_overlay",
    "event_unit",
]

#: Half-width of the body-gap axis's linear region, mm (contact penetrations are sub-mm).
GAP_LINTHRESH_MM = 1.0
#: How each contact kind is named in titles and lanes.
KIND_LABELS = {"robot_robot": "robot–robot", "robot_wall": "robot–wall", "robot_ap": "robot–AP"}
_KIND_COLORS = {"robot_robot": "tab:red", "robot_wall": "tab:purple", "robot_ap": "tab:orange"}
_NAME = "safety.png"
#: Legend entry of the body-gap line (MuJoCo: chassis bodies; kinematic: :data:`DISC_GAP_LABEL`).
GAP_LABEL = "min body gap (chassis to chassis, wall or mast)"
#: The same for the kinematic world, whose robots are discs of the body radius.
DISC_GAP_LABEL = "min body gap (disc to disc, wall or mast)"


def event_unit(run: RunData) -> str:
    """What one contact event is: a pair in contact for one physics step (MuJoCo), or for one
    control interval (the kinematic world, which has no physics steps)."""
    return "pair × control interval" if run.kinematic else "pair × physics step"


def contact_counts(run: RunData) -> tuple[dict[str, int] | None, str]:
    """Contact events per kind and where they come from.

    Returns ``(counts, source)``: the column sums of ``contact_events`` (source
    ``"contact_events"``), else ``summary.json`` ``safety.contacts`` (``"summary.json"``),
    else ``(None, "")``.
    """
    if run.lacks("contact_events") is None:
        sums = np.asarray(run.series["contact_events"], dtype=np.int64).sum(axis=0)
        return {k: int(v) for k, v in zip(CONTACT_KINDS, sums, strict=True)}, "contact_events"
    totals = run.contact_totals()
    return (totals, "summary.json") if totals is not None else (None, "")


def _counts_title(run: RunData) -> str:
    counts, source = contact_counts(run)
    if counts is None:
        return "contact events: not recorded"
    onsets = run.summary.get("safety", {}).get("contact_onsets", {})
    parts = []
    for kind in CONTACT_KINDS:
        text = f"{KIND_LABELS[kind]} {counts[kind]}"
        episodes = onsets.get(kind) if isinstance(onsets, dict) else None
        if counts[kind] and isinstance(episodes, int):
            text += f" ({episodes} episode{'s' if episodes != 1 else ''})"
        parts.append(text)
    where = "" if source == "contact_events" else f"; totals from {source}"
    return f"contact events ({event_unit(run)}): " + ", ".join(parts) + where


def _finite(x: np.ndarray) -> np.ndarray:
    """``x`` with ±inf (no such pair) as NaN, which lines leave as gaps."""
    return np.where(np.isfinite(x), x, np.nan)


def _gap_panel(ax: Axes, run: RunData, dt: float) -> None:
    t = run.series["t"]
    gap = _finite(1e3 * np.asarray(run.series["min_body_gap"], dtype=float))
    x, y = interval_steps(t, gap, dt)
    label = DISC_GAP_LABEL if run.kinematic else GAP_LABEL
    ax.plot(x, y, color="tab:blue", lw=1.3, drawstyle="steps-post", label=label)
    ax.set_yscale("symlog", linthresh=GAP_LINTHRESH_MM, linscale=1.0)
    ax.axhline(0.0, color="black", ls="--", lw=1.0, label="0: bodies touch")
    finite = gap[np.isfinite(gap)]
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        bottom = min(-2.0 * GAP_LINTHRESH_MM, 1.5 * lo)
        ax.set_ylim(bottom, max(hi * 1.5, GAP_LINTHRESH_MM))
        ax.axhspan(bottom, 0.0, color="tab:red", alpha=0.08, lw=0, gid=BACKGROUND)
        k = int(np.nanargmin(gap))
        ax.plot(t[k], gap[k], "v", color="tab:red" if gap[k] < 0 else "tab:blue", ms=7)
        annotate_min(ax, t[k], gap[k], f"min {gap[k]:+.3g} mm at t = {t[k]:.2f} s", ref=0.0)
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_ylabel("min body gap [mm]\n(symlog)")
    ax.set_title(_counts_title(run), fontsize=9)
    ax.grid(alpha=0.3)
    legend(ax)


def _contact_strip(ax: Axes, run: RunData, dt: float) -> None:
    t = run.series["t"]
    lanes: list[tuple[str, str, np.ndarray]] = []
    if run.lacks("contact_events") is None:
        events = np.asarray(run.series["contact_events"])
        for j, kind in enumerate(CONTACT_KINDS):
            n = int(events[:, j].sum())
            lanes.append((f"{KIND_LABELS[kind]} ({n})", _KIND_COLORS[kind], events[:, j] > 0))
    if run.lacks("min_body_gap") is None:
        overlap = np.asarray(run.series["min_body_gap"]) < 0
        n = int(overlap.sum())
        lanes.append((f"gap < 0 ({n} interval{'s' if n != 1 else ''})", "tab:blue", overlap))
    for i, (_, color, mask) in enumerate(lanes):
        spans = row_spans(mask, t, dt)
        if spans:
            # an edge of the face colour keeps a single 10 ms interval visible in a long run
            ax.broken_barh(spans, (i - 0.35, 0.7), facecolors=color, edgecolors=color, lw=0.8)
    ax.set_yticks(range(len(lanes)), [lane[0] for lane in lanes], fontsize=8)
    ax.set_ylim(-0.6, len(lanes) - 0.4)
    ax.invert_yaxis()
    ax.grid(axis="x", alpha=0.3)
    ax.tick_params(axis="x", labelbottom=False)
    if not any(mask.any() for _, _, mask in lanes):
        ax.text(
            0.5,
            0.5,
            "no contact, no overlap",
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize=8,
            color="0.35",
        )


def _closest_pairs(positions: np.ndarray) -> np.ndarray:
    """(S,) distance of the closest pair of rows of each (N, 2) slice, m (inf for N < 2)."""
    if positions.shape[1] < 2:
        return np.full(positions.shape[0], np.inf)
    return np.array([cKDTree(x).query(x, k=2)[0][:, 1].min() for x in positions])


def _separation_panel(ax: Axes, run: RunData, dt: float) -> None:
    t = run.series["t"]
    if run.lacks("min_point_separation") is None:
        sep = _finite(np.asarray(run.series["min_point_separation"], dtype=float))
        x, y = interval_steps(t, sep, dt)
        ax.plot(
            x,
            y,
            color="tab:blue",
            lw=1.3,
            drawstyle="steps-post",
            label=r"$\min_{i \neq j} \|p_i - p_j\|$ during the interval",
        )
    else:
        sep = _finite(_closest_pairs(np.asarray(run.series["positions"], dtype=float)))
        ax.plot(t, sep, color="tab:blue", lw=1.3, label=r"$\min_{i \neq j} \|x_i - x_j\|$ at t")
    two_rho = run.two_rho_m
    if two_rho is not None:
        ax.axhline(two_rho, color="tab:red", ls="--", lw=1.3, label=rf"$2\rho$ = {two_rho:.3g} m")
    if np.isfinite(sep).any():
        k = int(np.nanargmin(sep))
        if two_rho is not None:
            bottom = min(float(np.nanmin(sep)), two_rho) - 0.1 * max(two_rho, 1e-3)
            ax.set_ylim(bottom=bottom)
            ax.axhspan(bottom, two_rho, color="tab:red", alpha=0.08, lw=0, gid=BACKGROUND)
        bad = two_rho is not None and sep[k] < two_rho
        ax.plot(t[k], sep[k], "v", color="tab:red" if bad else "tab:blue", ms=7)
        margin = f" ({sep[k] - two_rho:+.3g} m from 2ρ)" if two_rho is not None else ""
        annotate_min(
            ax, t[k], sep[k], f"min {sep[k]:.4g} m at t = {t[k]:.2f} s{margin}", ref=two_rho
        )
    ax.set_ylabel("point separation [m]")
    ax.grid(alpha=0.3)
    legend(ax)


def _speed_panel(ax: Axes, run: RunData, dt: float) -> None:
    t = run.series["t"]
    if run.lacks("max_point_speed") is None:
        v = np.asarray(run.series["max_point_speed"], dtype=float).max(axis=1)
        x, y = interval_steps(t, v, dt)
        ax.plot(
            x,
            y,
            color="tab:blue",
            lw=1.0,
            drawstyle="steps-post",
            label=r"$\max_i \|\dot p_i\|$ during the interval",
        )
    else:
        v = np.asarray(run.series["point_speed"], dtype=float).max(axis=1)
        ax.plot(t, v, color="tab:blue", lw=1.0, label=r"$\max_i \|\dot p_i\|$ at t")
    if run.lacks("body_speed") is None:
        ax.plot(
            t,
            np.asarray(run.series["body_speed"]).max(axis=1),
            color="0.45",
            lw=0.8,
            alpha=0.8,
            label="max chassis speed at t",
        )
    alpha = run.alpha_mps
    if alpha is not None:
        ax.axhline(alpha, color="tab:red", ls="--", lw=1.3, label=rf"$\alpha$ = {alpha:.3g} m/s")
    peak = float(np.nanmax(v)) if np.isfinite(v).any() else float("nan")
    ratio = f" = {peak / alpha:.2f} α" if alpha else ""
    ax.set_title(f"fastest robot: peak point speed {peak:.3g} m/s{ratio}", fontsize=9)
    tops = [v for v in (peak, alpha) if v is not None and np.isfinite(v) and v > 0]
    ax.set_ylim(0.0, 1.12 * max(tops) if tops else 1.0)
    ax.set_ylabel("speed [m/s]")
    ax.grid(alpha=0.3)
    legend(ax)


def draw_safety(run: RunData, omitted: list[Omission]) -> Figure:
    """Body gap and contacts, point separation, speed — whichever the run's arrays allow."""
    base = run.lacks("t", min_rows=2)
    if base is not None:
        raise Unavailable(base)
    dt = run.dt_s or 0.0
    panels: list[tuple[str, float]] = []
    parts: list[Omission] = []
    gap = run.lacks("min_body_gap")
    if gap is None:
        lanes = 4 if "contact_events" in run.series else 1
        panels += [("gap", 3.0), ("strip", 0.4 + 0.3 * lanes)]
    else:
        parts.append(Omission(_NAME, gap, part="the body-gap and contact panels"))
    sep = run.lacks("min_point_separation")
    if sep is None or run.lacks("positions") is None:
        panels.append(("separation", 2.4))
    else:
        parts.append(Omission(_NAME, sep, part="the point-separation panel"))
    speed = run.lacks("max_point_speed")
    if speed is None or run.lacks("point_speed") is None:
        panels.append(("speed", 2.4))
    else:
        parts.append(Omission(_NAME, speed, part="the speed panel"))
    if not panels:
        raise Unavailable(
            f"{run.path}: timeseries.npz has none of min_body_gap, min_point_separation, "
            "positions, max_point_speed, point_speed"
        )
    omitted.extend(parts)
    height = sum(h for _, h in panels)
    fig = figure(10.0, 1.0 + 1.05 * height)
    axes = fig.subplots(len(panels), 1, sharex=True, height_ratios=[h for _, h in panels])
    axes = np.atleast_1d(axes)
    draw = {
        "gap": _gap_panel,
        "strip": _contact_strip,
        "separation": _separation_panel,
        "speed": _speed_panel,
    }
    for ax, (kind, _) in zip(axes, panels, strict=True):
        draw[kind](ax, run, dt)
    for ax in axes[:-1]:
        ax.tick_params(axis="x", labelbottom=False)
    axes[-1].set_xlabel(
        "t [s] — interval values drawn over their control interval [$t_k$, $t_k + \\Delta t$)"
    )
    fig.suptitle(run.title("safety — bodies, controlled points, speed"))
    return fig


def _separation_series(run: RunData) -> np.ndarray:
    """(S,) smallest point separation per row, m (interval minimum, else closest pair at t_k)."""
    if run.lacks("min_point_separation") is None:
        return _finite(np.asarray(run.series["min_point_separation"], dtype=float))
    return _finite(_closest_pairs(np.asarray(run.series["positions"], dtype=float)))


def _speed_series(run: RunData) -> np.ndarray:
    """(S,) fastest point per row, m/s (interval maximum, else ``point_speed`` at t_k)."""
    key = "max_point_speed" if run.lacks("max_point_speed") is None else "point_speed"
    return np.asarray(run.series[key], dtype=float).max(axis=1)


def draw_safety_overlay(runs: Sequence[RunData], omitted: list[Omission]) -> Figure:
    """Several runs' safety on shared axes, one colour per run: body gap [mm] against 0 (when
    any run has ``min_body_gap``), point separation / 2ρ against 1, fastest point / α against 1.

    A run is left out of a panel (and the report says so) when it lacks that panel's arrays or
    its bound (2ρ, α).
    """
    kinds = {
        "gap": lambda r: r.lacks("t", "min_body_gap", min_rows=2),
        "separation": lambda r: (
            (
                r.lacks("t", "min_point_separation", min_rows=2)
                and r.lacks("t", "positions", min_rows=2)
            )
            or (None if r.two_rho_m else f"{r.path}: 2ρ unknown (no scenario.toml or summary)")
        ),
        "speed": lambda r: (
            (
                r.lacks("t", "max_point_speed", min_rows=2)
                and r.lacks("t", "point_speed", min_rows=2)
            )
            or (None if r.alpha_mps else f"{r.path}: α unknown (no scenario.toml or summary)")
        ),
    }
    panel_names = {"gap": "body-gap", "separation": "separation", "speed": "speed"}
    members: dict[str, list[int]] = {k: [] for k in kinds}
    reasons: dict[int, list[tuple[str, str]]] = {i: [] for i in range(len(runs))}
    for kind, why in kinds.items():
        for idx, run in enumerate(runs):
            reason = why(run)
            if reason is None:
                members[kind].append(idx)
            else:
                reasons[idx].append((kind, reason))
    panels = [k for k in kinds if members[k]]
    if not panels:
        raise Unavailable("; ".join(dict.fromkeys(r for rs in reasons.values() for _, r in rs)))
    for idx, missing in reasons.items():
        path = str(runs[idx].path)
        missing = [(k, r) for k, r in missing if k in panels]
        if len(missing) == len(panels):  # in no panel: one line for the run
            omitted.append(Omission(_NAME, missing[0][1], part=path))
        for kind, reason in missing if len(missing) < len(panels) else []:
            omitted.append(Omission(_NAME, reason, part=f"{path} in the {panel_names[kind]} panel"))
    fig = figure(10.0, 1.2 + 2.5 * len(panels))
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    for ax, kind in zip(axes, panels, strict=True):
        for idx in members[kind]:
            run = runs[idx]
            color = RUN_COLORS[idx % len(RUN_COLORS)]
            t, dt = run.series["t"], run.dt_s
            if kind == "gap":
                y = _finite(1e3 * np.asarray(run.series["min_body_gap"], dtype=float))
                counts, _ = contact_counts(run)
                total = f"{sum(counts.values())} contacts" if counts else "contacts unknown"
                label = f"{run.label}: min {np.nanmin(y):+.3g} mm, {total}"
            elif kind == "separation":
                y = _separation_series(run) / float(run.two_rho_m or 1.0)
                label = f"{run.label}: min {np.nanmin(y):.3f}·2ρ (2ρ = {run.two_rho_m:.3g} m)"
            else:
                y = _speed_series(run) / float(run.alpha_mps or 1.0)
                label = f"{run.label}: peak {np.nanmax(y):.3f} α (α = {run.alpha_mps:.3g} m/s)"
            x, yy = interval_steps(t, y, dt)
            ax.plot(x, yy, color=color, lw=1.2, drawstyle="steps-post", label=label)
        if kind == "gap":
            ax.set_yscale("symlog", linthresh=GAP_LINTHRESH_MM, linscale=1.0)
            ax.axhline(0.0, color="black", ls="--", lw=1.0, label="0: bodies touch")
            ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.set_ylabel("min body gap [mm]\n(symlog)")
            lo = min(ax.get_ylim()[0], -2.0 * GAP_LINTHRESH_MM)
            ax.set_ylim(bottom=lo)
            ax.axhspan(lo, 0.0, color="tab:red", alpha=0.08, lw=0, gid=BACKGROUND)
        elif kind == "separation":
            ax.axhline(1.0, color="tab:red", ls="--", lw=1.3, label="2ρ: the cells' guarantee")
            lo = min(ax.get_ylim()[0], 0.9)
            ax.set_ylim(bottom=lo)
            ax.axhspan(lo, 1.0, color="tab:red", alpha=0.08, lw=0, gid=BACKGROUND)
            ax.set_ylabel("point separation / 2ρ")
        else:
            ax.axhline(1.0, color="tab:red", ls="--", lw=1.3, label="α: the speed bound")
            ax.set_ylim(0.0, max(1.12, ax.get_ylim()[1]))
            ax.set_ylabel("fastest point / α")
        ax.grid(alpha=0.3)
        legend(ax)
    for ax in axes[:-1]:
        ax.tick_params(axis="x", labelbottom=False)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        " vs ".join(r.label for r in runs) + "\nsafety — bodies, controlled points (in 2ρ), "
        "speed (in α)"
    )
    return fig
