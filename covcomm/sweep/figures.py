"""Figures of a sweep, from its ``sweep.csv`` rows (complete runs only).

=========================  ====================================================================
``vs_<key>.png``           each headline metric against one grid key (one per key with two or
                           more values): median (line), quartiles (bar), min–max over the seeds
                           (band) and every run (dots); one colour per combination of the other
                           grid keys
``heatmap_<a>__<b>.png``   the median of each headline metric over two grid keys (one per pair),
                           each cell annotated ``median [min–max]``; runs of the other grid keys,
                           if any, are pooled (the title says so)
``ensemble.png``           without a grid (or none with two values): the spread over the seeds
                           of each headline metric, box (quartiles), whiskers (min–max), dots
                           (runs), worst seeds named
``verdicts.png``           per grid point and guarantee of the verdict, the share of runs in
                           which it held, ``k/n`` and the worst run's seed on the bar
=========================  ====================================================================

The ratios to 2ρ and α and the violations are drawn with their bound (dashed: 1, and the runs'
``verdict.violation_fraction`` × ∫φ / N).

Numeric grid values are placed on a numeric axis (logarithmic when positive and spanning two
decades or more), others on a categorical one; a metric's axis (or colour scale) is logarithmic
under the same rule. Rendering is headless (matplotlib's Agg canvas, no pyplot).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from covcomm.sweep.aggregate import _VERDICT_SHORT, HEADLINE, METRICS, VERDICT_KEYS
from covcomm.sweep.ids import canonical, key_labels

__all__ = ["make_figures"]

DPI = 120
_DESCRIPTION = {m.name: m.description for m in METRICS}
_BOUND = {m.name: m.bound for m in METRICS if m.bound is not None}


def _bound(rows: Sequence[dict[str, Any]], metric: str) -> float | None:
    """The guarantee's bound of a headline metric: 1 for the ratios to 2ρ and α, the largest
    violation bound of the runs for the violation (the runs of one scenario share it)."""
    if metric in _BOUND:
        return _BOUND[metric]
    if metric.startswith("max_violation"):
        limits = _values(rows, "violation_limit")
        return max(limits) if limits else None
    return None


def _draw_bound(ax: Any, rows: Sequence[dict[str, Any]], metric: str) -> None:
    b = _bound(rows, metric)
    if b is not None and b > 0:
        ax.axhline(b, color="crimson", lw=1.0, ls="--", zorder=0.5, label=None)
        ax.annotate(
            "bound", (1.0, b), xycoords=("axes fraction", "data"), fontsize=7, color="crimson",
            ha="right", va="bottom",
        )  # fmt: skip


def _figure(
    n_panels: int, *, width: float = 4.3, height: float = 3.3, legend_rows: int = 0
) -> tuple[Figure, list]:
    """A figure of ``n_panels`` panels, three a row, laid out by fixed margins (constrained
    layout costs more than the drawing here)."""
    cols = min(3, n_panels)
    rows = math.ceil(n_panels / cols)
    top_in, bottom_in = 0.75, 0.55 + 0.22 * legend_rows
    fig_h = height * rows + top_in + bottom_in
    fig = Figure(figsize=(width * cols, fig_h), dpi=DPI)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(
        left=0.8 / (width * cols),
        right=1 - 0.25 / (width * cols),
        top=1 - top_in / fig_h,
        bottom=bottom_in / fig_h,
        wspace=0.32,
        hspace=0.42,
    )
    axes = fig.subplots(rows, cols, squeeze=False).ravel().tolist()
    for ax in axes[n_panels:]:
        ax.set_visible(False)
    return fig, axes[:n_panels]


def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _log(values: Sequence[float]) -> bool:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return bool(v) and min(v) > 0 and max(v) / min(v) >= 100


def _text(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v) if isinstance(v, int | str) else canonical(v)


def _values(rows: Sequence[dict[str, Any]], metric: str) -> list[float]:
    out = []
    for r in rows:
        v = r.get(metric)
        if isinstance(v, bool):
            v = float(v)
        if isinstance(v, int | float) and math.isfinite(v):
            out.append(float(v))
    return out


def _match(rows: Sequence[dict[str, Any]], fixed: dict[str, Any]) -> list[dict[str, Any]]:
    want = {k: canonical(v) for k, v in fixed.items()}
    return [r for r in rows if all(canonical(r[k]) == c for k, c in want.items())]


def _title(plan: dict[str, Any], n_runs: int) -> str:
    s = plan["sweep"]
    return f"{s['scenario']} / {s['world']} — {len(s['seeds'])} seeds, {n_runs} complete runs"


def _vs_key(
    rows: Sequence[dict[str, Any]], plan: dict[str, Any], key: str, metrics: Sequence[str]
) -> Figure:
    grid = plan["sweep"]["grid"]
    values = grid[key]
    others = [k for k in grid if k != key]
    combos = list(
        {
            canonical([r["grid"][k] for k in others]): [r["grid"][k] for k in others]
            for r in plan["runs"]
        }.values()
    )
    numeric = _numeric(values)
    xs = np.array(values, dtype=float) if numeric else np.arange(len(values), dtype=float)
    from matplotlib import colormaps

    colors = colormaps["tab10"](np.arange(len(combos)) % 10)
    fig, axes = _figure(len(metrics), legend_rows=math.ceil(len(combos) / 3) if others else 0)
    for ax, metric in zip(axes, metrics, strict=True):
        seen: list[float] = []
        for ci, combo in enumerate(combos):
            base = _match(rows, dict(zip(others, combo, strict=True)))
            x_ok, med, lo, hi, q1, q3 = [], [], [], [], [], []
            for x, v in zip(xs, values, strict=True):
                y = _values(_match(base, {key: v}), metric)
                if not y:
                    continue
                seen += y
                a = np.array(y)
                x_ok.append(x)
                med.append(np.median(a))
                lo.append(a.min())
                hi.append(a.max())
                p1, p3 = np.percentile(a, [25, 75])
                q1.append(p1)
                q3.append(p3)
                ax.scatter(np.full(len(a), x), a, s=9, color=colors[ci], alpha=0.45, lw=0)
            if not x_ok:
                continue
            label = ", ".join(f"{k}={_text(c)}" for k, c in zip(others, combo, strict=True)) or None
            ax.fill_between(x_ok, lo, hi, color=colors[ci], alpha=0.15, lw=0)
            ax.vlines(x_ok, q1, q3, color=colors[ci], lw=3.5, alpha=0.8)
            ax.plot(x_ok, med, "-o", color=colors[ci], ms=4, lw=1.5, label=label)
        _draw_bound(ax, rows, metric)
        if numeric and _log(list(xs)):
            ax.set_xscale("log")
        if _log(seen):
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(xs, [_text(v) for v in values])
        ax.set_xlabel(key)
        ax.set_title(_DESCRIPTION.get(metric, metric), fontsize=10)
        ax.grid(alpha=0.3)
    if others and any(ax.get_legend_handles_labels()[0] for ax in axes):
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(
            handles,
            labels,
            loc="lower center",
            ncol=min(3, len(labels)),
            fontsize=8,
            frameon=False,
        )
    fig.suptitle(
        _title(plan, len(rows)) + "\nmedian (line), quartiles (bar), min–max (band), runs (dots)",
        fontsize=10,
    )
    return fig


def _heatmap(
    rows: Sequence[dict[str, Any]],
    plan: dict[str, Any],
    a: str,
    b: str,
    metrics: Sequence[str],
) -> Figure:
    from matplotlib import colormaps
    from matplotlib.colors import LogNorm

    grid = plan["sweep"]["grid"]
    va, vb = grid[a], grid[b]
    pooled = [k for k in grid if k not in (a, b)]
    fig, axes = _figure(len(metrics), width=4.6, height=3.6)
    for ax, metric in zip(axes, metrics, strict=True):
        med = np.full((len(va), len(vb)), np.nan)
        lo, hi = med.copy(), med.copy()
        for i, x in enumerate(va):
            for j, y in enumerate(vb):
                vals = _values(_match(rows, {a: x, b: y}), metric)
                if vals:
                    med[i, j], lo[i, j], hi[i, j] = np.median(vals), min(vals), max(vals)
        cmap = colormaps["viridis"].with_extremes(bad="0.85")
        finite = med[np.isfinite(med)]
        norm = LogNorm() if _log(list(finite)) else None
        im = ax.imshow(
            np.ma.masked_invalid(med), origin="lower", aspect="auto", cmap=cmap, norm=norm
        )
        fig.colorbar(im, ax=ax, shrink=0.9)
        for i in range(len(va)):
            for j in range(len(vb)):
                if not np.isfinite(med[i, j]):
                    continue
                rgba = cmap(im.norm(med[i, j]))
                dark = 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2] < 0.5
                text = f"{med[i, j]:.4g}"
                if hi[i, j] > lo[i, j]:
                    text += f"\n[{lo[i, j]:.2g}–{hi[i, j]:.2g}]"
                ax.text(
                    j,
                    i,
                    text,
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if dark else "black",
                )
        ax.set_xticks(range(len(vb)), [_text(v) for v in vb], fontsize=8)
        ax.set_yticks(range(len(va)), [_text(v) for v in va], fontsize=8)
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        ax.set_title(_DESCRIPTION.get(metric, metric), fontsize=10)
    note = f"; pooled over {', '.join(pooled)}" if pooled else ""
    fig.suptitle(_title(plan, len(rows)) + f"\nmedian [min–max] over the runs{note}", fontsize=10)
    return fig


def _ensemble(
    rows: Sequence[dict[str, Any]], plan: dict[str, Any], metrics: Sequence[str]
) -> Figure:
    fig, axes = _figure(len(metrics), width=3.2, height=3.2)
    for ax, metric in zip(axes, metrics, strict=True):
        pairs = [(r["seed"], v) for r in rows for v in _values([r], metric)]
        ax.set_title(_DESCRIPTION.get(metric, metric), fontsize=10)
        ax.set_xticks([])
        if not pairs:
            ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
            continue
        seeds, y = zip(*pairs, strict=True)
        a = np.array(y)
        ax.boxplot(a, positions=[0], whis=(0, 100), widths=0.5, showfliers=False)
        jitter = np.linspace(-0.12, 0.12, len(a)) if len(a) > 1 else np.zeros(1)
        ax.scatter(jitter, a, s=12, alpha=0.6, lw=0, color="C0")
        if a.max() > a.min():
            for k in (int(np.argmin(a)), int(np.argmax(a))):
                ax.annotate(
                    f"seed {seeds[k]}",
                    (jitter[k], a[k]),
                    fontsize=7,
                    xytext=(6, 0),
                    textcoords="offset points",
                    va="center",
                )
        _draw_bound(ax, rows, metric)
        if _log(list(a)):
            ax.set_yscale("log")
        ax.set_xlim(-0.6, 0.6)
        ax.set_xticks([])  # after boxplot, which labels its position
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(_title(plan, len(rows)) + "\nbox: quartiles, whiskers: min–max", fontsize=10)
    return fig


def _verdicts(summary_points: Sequence[dict[str, Any]], plan: dict[str, Any]) -> Figure:
    """For each grid point and guarantee, the share of runs in which it held, k/n written on
    the bar and the worst run's seed below when it broke somewhere."""
    n_points = len(summary_points)
    fig = Figure(figsize=(max(6.0, 1.1 * len(VERDICT_KEYS) * min(n_points, 4) + 2), 4.2), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    width = 0.8 / max(n_points, 1)
    from matplotlib import colormaps

    colors = colormaps["tab10"](np.arange(n_points) % 10)
    grid_keys = list(plan["sweep"]["grid"])
    for pi, p in enumerate(summary_points):
        label = ", ".join(f"{k}={_text(p['grid'][k])}" for k in grid_keys) or "all runs"
        for ki, key in enumerate(VERDICT_KEYS):
            v = p["verdict"][key]
            x = ki - 0.4 + width * (pi + 0.5)
            share = v["held"] / v["judged"] if v["judged"] else 0.0
            ax.bar(x, share, width * 0.92, color=colors[pi], label=label if ki == 0 else None)
            text = v["k_of_n"] if v["judged"] else "—"
            if v["judged"] and v["held"] < v["judged"]:
                text += f"\nworst\nseed {v['worst_seed']}"
            ax.text(x, min(share, 0.97) + 0.02, text, ha="center", va="bottom", fontsize=6.5)
    ax.set_xticks(range(len(VERDICT_KEYS)), [_VERDICT_SHORT[k] for k in VERDICT_KEYS])
    ax.set_ylim(0, 1.35)
    ax.set_yticks([0, 0.25, 0.5, 0.75, 1.0])
    ax.set_ylabel("share of runs in which it held")
    ax.axhline(1.0, color="0.5", lw=0.8)
    if n_points > 1:
        ax.legend(fontsize=7, frameon=False, loc="upper right", ncol=min(3, n_points))
    ax.set_title(_title(plan, sum(p["count"] for p in summary_points)) + "\nthe verdict, k/n",
                 fontsize=10)  # fmt: skip
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12, top=0.85)
    return fig


def make_figures(
    rows: Sequence[dict[str, Any]],
    plan: dict[str, Any],
    out_dir: Path,
    *,
    metrics: Sequence[str] = HEADLINE,
    summary: dict[str, Any] | None = None,
) -> list[Path]:
    """Write the sweep's figures (module docstring) to ``out_dir``; return their paths
    (``verdicts.png`` needs the sweep's ``summary``)."""
    complete = [r for r in rows if r["status"] == "complete"]
    out_dir = Path(out_dir)
    grid = plan["sweep"]["grid"]
    keys = [k for k in grid if len(grid[k]) >= 2]
    labels = key_labels(grid)
    written = []
    for key in keys:
        written.append(
            _save(_vs_key(complete, plan, key, metrics), out_dir / f"vs_{labels[key]}.png")
        )
    for i, a in enumerate(keys):
        for b in keys[i + 1 :]:
            path = out_dir / f"heatmap_{labels[a]}__{labels[b]}.png"
            written.append(_save(_heatmap(complete, plan, a, b, metrics), path))
    if not keys:
        written.append(_save(_ensemble(complete, plan, metrics), out_dir / "ensemble.png"))
    if summary is not None and summary.get("points"):
        written.append(_save(_verdicts(summary["points"], plan), out_dir / "verdicts.png"))
    return written
