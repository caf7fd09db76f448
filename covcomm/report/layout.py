"""Drawing conventions shared by the figures: canvases, per-robot or aggregate lines, control
intervals as steps, and legends that never cover data.

Legends go in the first corner (else edge centre, else centre) of their axes that no plotted
artist (line, band, bar, marker, annotation) crosses, checked in display coordinates after the
layout is final; when no place is free they go outside the axes, on the right. Artists whose
gid is :data:`BACKGROUND` (shading of a region) may be covered.

With more than :data:`PER_ROBOT_MAX` robots a per-robot line and legend entry no longer reads:
the figures draw the median over robots and bands of the 10–90 % range and the full range
instead.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib import image as mpl_image
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cbook import STEP_LOOKUP_MAP
from matplotlib.collections import PathCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.legend import Legend
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.path import Path as MplPath
from matplotlib.spines import Spine
from matplotlib.transforms import Bbox

__all__ = [
    "BACKGROUND",
    "annotate_max",
    "annotate_min",
    "DPI",
    "PNG_COMPRESS_LEVEL",
    "PER_ROBOT_MAX",
    "RUN_COLORS",
    "covered",
    "draw_robots",
    "figure",
    "interval_steps",
    "legend",
    "legend_outside",
    "robot_colors",
    "row_spans",
    "save",
    "settle_legends",
]

DPI = 120
#: zlib level of the PNGs: 1 encodes the figures of a run in 0.24 s instead of 0.50 s (level 6,
#: PIL's default) for files 15–25 % larger (measured on a 100-robot run).
PNG_COMPRESS_LEVEL = 1
#: Above this many robots, series are drawn as median and bands, not one line per robot.
PER_ROBOT_MAX = 20
#: gid of artists that legends may cover (shaded regions, not data).
BACKGROUND = "background"
#: One colour per run in overlays.
RUN_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:cyan")
#: Where a legend may go inside its axes, in order of preference.
_PLACES = (
    "upper right",
    "upper left",
    "lower left",
    "lower right",
    "upper center",
    "lower center",
    "center right",
    "center left",
    "center",
)


def figure(width: float, height: float) -> Figure:
    """A headless figure (Agg canvas, constrained layout), ``width`` × ``height`` inches."""
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: Path) -> Path:
    """Settle the legends and write ``fig`` as a PNG at ``path``.

    The PNG is the canvas as :func:`settle_legends` last drew it (the final state), so a figure
    whose legends stay put costs one layout and one rendering (``fig.savefig`` would lay it out
    twice more and render it again), compressed at zlib level :data:`PNG_COMPRESS_LEVEL`.
    """
    settle_legends(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    mpl_image.imsave(
        path,
        fig.canvas.buffer_rgba(),
        format="png",
        origin="upper",
        dpi=fig.dpi,
        pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL},
    )
    return path


def robot_colors(n: int) -> np.ndarray:
    """(n, 4) RGBA, one distinct colour per robot for n ≤ 20."""
    cmap = colormaps["tab20"] if n > 10 else colormaps["tab10"]
    return cmap(np.arange(n) % cmap.N)


def interval_steps(t: np.ndarray, y: np.ndarray, dt: float | None) -> tuple[np.ndarray, ...]:
    """x, y for ``drawstyle="steps-post"`` so that row k covers [t_k, t_k + Δt).

    One point is appended at t_{S-1} + Δt (the last interval's end) repeating the last row.
    """
    if dt is None or t.size == 0:
        return t, y
    return np.append(t, t[-1] + dt), np.concatenate([y, y[-1:]], axis=0)


def draw_robots(
    ax: Axes,
    t: np.ndarray,
    y: np.ndarray,
    *,
    steps: bool = False,
    color: str = "tab:blue",
    label: str = "",
) -> list[Artist]:
    """Draw (S, N) per-robot series ``y`` over ``t``; return the legend handles.

    N ≤ :data:`PER_ROBOT_MAX`: one line per robot (handles labelled ``0``…``N-1``). Larger N:
    the median over robots, a band of the 10–90 % range and a lighter one of the full range
    (handles say so). ``steps``: ``t``, ``y`` come from :func:`interval_steps`.
    """
    n = y.shape[1]
    drawstyle = "steps-post" if steps else "default"
    if n <= PER_ROBOT_MAX:
        colors = robot_colors(n)
        return [
            ax.plot(t, y[:, i], color=colors[i], lw=1.0, label=str(i), drawstyle=drawstyle)[0]
            for i in range(n)
        ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows stay NaN (gaps)
        lo, p10, med, p90, hi = np.nanpercentile(y, [0, 10, 50, 90, 100], axis=1)
    step = "post" if steps else None
    prefix = f"{label}: " if label else ""
    # the full range's edges drawn: the worst robot at each instant stays readable
    full = ax.fill_between(
        t, lo, hi, facecolor=to_rgba(color, 0.15), edgecolor=to_rgba(color, 0.7), lw=0.6, step=step
    )
    mid = ax.fill_between(t, p10, p90, color=color, alpha=0.35, lw=0, step=step)
    (line,) = ax.plot(t, med, color=color, lw=1.4, drawstyle=drawstyle)
    full.set_label(f"{prefix}min–max of {n} robots")
    mid.set_label(f"{prefix}10–90 % of robots")
    line.set_label(f"{prefix}median over robots")
    return [line, mid, full]


def annotate_min(ax: Axes, x: float, y: float, text: str, *, ref: float | None = None) -> None:
    """Label the minimum (x, y) of a curve with ``text``.

    Below the point (a minimum leaves room there) unless the reference line at ``ref`` or the
    bottom of the axes lies within 12 % of the axes' height below it, then above; on the side
    of the axes' centre (so the text stays inside); on a white ground. Set the limits first.
    """
    frac = ax.transLimits.transform(ax.transScale.transform([[x, y], [x, ref or 0.0]]))[:, 1]
    above = frac[0] < 0.12 or (ref is not None and 0.0 <= frac[0] - frac[1] < 0.12)
    lo, hi = ax.get_xlim()
    right = (x - lo) <= 0.5 * (hi - lo)
    ax.annotate(
        text,
        (x, y),
        textcoords="offset points",
        xytext=(6 if right else -6, 7 if above else -7),
        ha="left" if right else "right",
        va="bottom" if above else "top",
        fontsize=8,
        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85},
    )


def annotate_max(ax: Axes, x: float, y: float, text: str) -> None:
    """Label the maximum (x, y) of a curve with ``text``: beside it, on the side of the axes'
    centre (so the text stays inside), just below its level, on a white ground."""
    lo, hi = ax.get_xlim()
    right = (x - lo) <= 0.5 * (hi - lo)
    ax.annotate(
        text,
        (x, y),
        textcoords="offset points",
        xytext=(8 if right else -8, -4),
        ha="left" if right else "right",
        va="top",
        fontsize=8,
        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.85},
    )


def row_spans(mask: np.ndarray, t: np.ndarray, dt: float) -> list[tuple[float, float]]:
    """(start, width) of each run of consecutive True rows of ``mask``; row k spans
    [t_k, t_k + dt)."""
    if not mask.any():
        return []
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    starts = np.flatnonzero(np.diff(m) == 1)
    ends = np.flatnonzero(np.diff(m) == -1)  # exclusive
    return [(float(t[a]), float(t[b - 1] + dt - t[a])) for a, b in zip(starts, ends, strict=True)]


# ---------------------------------------------------------------------- legends
def legend(ax: Axes, handles: Sequence[Artist] | None = None, **kwargs: object) -> Legend:
    """A legend for ``ax`` that :func:`settle_legends` will move to a corner free of data."""
    kwargs.setdefault("fontsize", 8)
    kwargs.setdefault("framealpha", 0.9)
    if handles is None:
        return ax.legend(loc=_PLACES[0], **kwargs)  # type: ignore[arg-type]
    return ax.legend(handles=list(handles), loc=_PLACES[0], **kwargs)  # type: ignore[arg-type]


def legend_outside(ax: Axes, handles: Sequence[Artist] | None = None, **kwargs: object) -> Legend:
    """A legend to the right of ``ax``, outside it (constrained layout makes room)."""
    kwargs.setdefault("fontsize", 8)
    kwargs.setdefault("frameon", False)
    kwargs.setdefault("handlelength", 1.2)
    if handles is not None:
        kwargs["handles"] = list(handles)
    return ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)  # type: ignore[arg-type]


def _inside(leg: Legend, ax: Axes) -> bool:
    """The legend is anchored to its axes (a corner ``loc``), not outside them."""
    return leg.get_bbox_to_anchor() is ax.bbox


def settle_legends(fig: Figure) -> None:
    """Move every in-axes legend of ``fig`` to a corner where it covers no data, else outside.

    The check needs the final layout. A move to a corner leaves the layout as it is; a move
    outside changes it (and may make another legend cover data), so the check repeats until
    nothing moves — at most twice per legend, as each moves outside at most once.

    Each check follows a layout of the figure without rendering
    (:meth:`~matplotlib.figure.Figure.draw_without_rendering`: the text is measured, no pixel
    is drawn); the canvas is then rendered once, with the layout the last check saw held
    fixed: on return it holds the figure as it is (what :func:`save` writes).
    """
    inner = [ax for ax in fig.axes if ax.get_legend() is not None and _inside(ax.get_legend(), ax)]
    if not inner:
        fig.canvas.draw()
        return
    for _ in range(2 * len(inner) + 1):
        fig.draw_without_rendering()
        moved = False
        for ax in inner:
            leg = ax.get_legend()
            if leg is None or not _inside(leg, ax):
                continue
            box = leg.get_window_extent()
            if not covered(ax, box, exclude=leg):
                continue
            corner = _free_corner(ax, leg, box)
            if corner is None:
                _move_outside(ax, leg)
            else:
                leg.set_loc(corner)
            moved = True
        if not moved:
            _render_laid_out(fig)
            return
    fig.canvas.draw()


def _render_laid_out(fig: Figure) -> None:
    """Render ``fig``'s canvas with the axes where the last layout put them.

    A layout engine runs at every draw; the figure has just been laid out, and laying it out
    again would put every axes where it is (constrained layout is a function of the figure's
    content), so it is paused for this rendering: a tenth to a third of a figure's cost.
    """
    engine = fig.get_layout_engine()
    fig.set_layout_engine("none")
    try:
        fig.canvas.draw()
    finally:
        fig.set_layout_engine(engine)


def _free_corner(ax: Axes, leg: Legend, box: Bbox) -> str | None:
    """The first of :data:`_PLACES` where a legend of ``box``'s size covers no data."""
    pad = leg.borderaxespad * leg.prop.get_size_in_points() * ax.figure.dpi / 72.0
    a, w, h = ax.bbox, box.width, box.height
    for place in _PLACES:
        if "right" in place:
            x0 = a.x1 - pad - w
        elif "left" in place:
            x0 = a.x0 + pad
        else:
            x0 = 0.5 * (a.x0 + a.x1 - w)
        if "upper" in place:
            y0 = a.y1 - pad - h
        elif "lower" in place:
            y0 = a.y0 + pad
        else:
            y0 = 0.5 * (a.y0 + a.y1 - h)
        if not covered(ax, Bbox.from_bounds(x0, y0, w, h), exclude=leg):
            return place
    return None


def _move_outside(ax: Axes, leg: Legend) -> None:
    handles, labels = leg.legend_handles, [t.get_text() for t in leg.get_texts()]
    title = leg.get_title().get_text()
    size = leg.prop.get_size_in_points()
    leg.remove()
    legend_outside(ax, handles, labels=labels, title=title or None, fontsize=size)


def covered(ax: Axes, box: Bbox, *, exclude: Artist | None = None) -> bool:
    """True if a visible data artist of ``ax`` (not gid :data:`BACKGROUND`) crosses ``box``
    (display coordinates): line segments and markers, bands and other collections, bars and
    other patches, annotations."""
    for art in ax.get_children():
        if art is exclude or not art.get_visible() or art.get_gid() == BACKGROUND:
            continue
        if isinstance(art, Line2D):
            if _line_crosses(art, box):
                return True
        elif isinstance(art, PathCollection):
            if _points_in(art, box):
                return True
        elif hasattr(art, "get_paths") and hasattr(art, "get_transform"):
            filled = np.any(np.asarray(art.get_facecolor())[..., 3] > 0)  # type: ignore[attr-defined]
            tr = art.get_transform()
            for p in art.get_paths():  # type: ignore[attr-defined]
                if tr.transform_path(p).intersects_bbox(box, filled=bool(filled)):
                    return True
        elif isinstance(art, Patch) and not isinstance(art, Spine) and art is not ax.patch:
            if art.get_window_extent().overlaps(box):
                return True
        elif art in ax.texts:
            if art.get_window_extent().overlaps(box):
                return True
    return False


def _line_crosses(line: Line2D, box: Bbox) -> bool:
    x = np.asarray(line.get_xdata(), dtype=float)
    y = np.asarray(line.get_ydata(), dtype=float)
    if x.size == 0:
        return False
    style = line.get_drawstyle() or "default"
    if style != "default" and x.size > 1:
        x, y = STEP_LOOKUP_MAP[style](x, y)
    xy = line.get_transform().transform(np.column_stack([x, y]))
    keep = np.isfinite(xy).all(axis=1)
    if line.get_linestyle() not in ("None", "none", " ", "") and keep.sum() > 1:
        codes = np.where(keep & np.roll(keep, 1), MplPath.LINETO, MplPath.MOVETO)
        codes[0] = MplPath.MOVETO
        path = MplPath(np.where(keep[:, None], xy, 0.0), codes.astype(np.uint8))
        if path.intersects_bbox(box, filled=False):
            return True
    if line.get_marker() not in (None, "None", "none", "", " "):
        r = line.get_markersize() * line.figure.dpi / 72.0 / 2.0
        return _any_in(xy[keep], box, r)
    return False


def _points_in(coll: PathCollection, box: Bbox) -> bool:
    off = coll.get_offsets()
    if len(off) == 0:
        return False
    xy = coll.get_offset_transform().transform(np.asarray(off, dtype=float))
    sizes = coll.get_sizes()
    r = float(np.sqrt(np.max(sizes)) if len(sizes) else 0.0) * coll.figure.dpi / 72.0 / 2.0
    return _any_in(xy[np.isfinite(xy).all(axis=1)], box, r)


def _any_in(xy: np.ndarray, box: Bbox, r: float) -> bool:
    x, y = xy[:, 0], xy[:, 1]
    inside = (x >= box.x0 - r) & (x <= box.x1 + r) & (y >= box.y0 - r) & (y <= box.y1 + r)
    return bool(inside.any())
