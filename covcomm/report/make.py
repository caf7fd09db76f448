"""Which figures a set of runs gets, drawn from the arrays present, and the account of the rest."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from covcomm.report.communication import draw_constraint, draw_multipliers, draw_rates
from covcomm.report.data import RunData, load_run
from covcomm.report.layout import save
from covcomm.report.network import draw_network
from covcomm.report.objective import draw_coverage, draw_stationary
from covcomm.report.omissions import FigureReport, NothingToDraw, Omission, Unavailable
from covcomm.report.safety import draw_safety, draw_safety_overlay

__all__ = ["OVERLAY_FIGURES", "SINGLE_FIGURES", "draw_figures", "make_figures"]

Draw = Callable[[Sequence[RunData], list[Omission]], Figure]

#: One run: file name → drawing function, in drawing order.
SINGLE_FIGURES: dict[str, Draw] = {
    "network.png": lambda runs, _: draw_network(runs[0]),
    "constraint.png": draw_constraint,
    "rates.png": lambda runs, _: draw_rates(runs[0]),
    "multipliers.png": lambda runs, _: draw_multipliers(runs[0]),
    "coverage.png": draw_coverage,
    "stationary.png": draw_stationary,
    "safety.png": lambda runs, omitted: draw_safety(runs[0], omitted),
}
#: Several runs: the overlays.
OVERLAY_FIGURES: dict[str, Draw] = {
    "coverage.png": draw_coverage,
    "constraint.png": draw_constraint,
    "stationary.png": draw_stationary,
    "safety.png": draw_safety_overlay,
}


def draw_figures(runs: Sequence[RunData]) -> tuple[dict[str, Figure], list[Omission]]:
    """Draw every figure ``runs`` allow, without writing anything.

    Returns
    -------
    figures : dict of str → Figure
        File name → figure (legends not yet settled; :func:`~covcomm.report.layout.save`
        settles them).
    omitted : list of Omission
        What was not drawn, or left out of a drawn figure, and why.
    """
    table = SINGLE_FIGURES if len(runs) == 1 else OVERLAY_FIGURES
    figures: dict[str, Figure] = {}
    omitted: list[Omission] = []
    for name, draw in table.items():
        try:
            figures[name] = draw(runs, omitted)
        except Unavailable as e:
            omitted.append(Omission(name, str(e)))
    return figures, omitted


def make_figures(
    run_dirs: Sequence[Path] | Path | str,
    out_dir: Path | None = None,
    *,
    summary: Mapping[str, Any] | None = None,
) -> FigureReport:
    """Write the figures of one run, or overlays of several, as PNG files.

    Every run directory the run driver can leave behind is read — complete, interrupted or
    failed, with fewer rows, no rows, or no ``timeseries.npz`` — and each figure is drawn
    from the arrays present; what cannot be drawn is listed, with the reason, in the
    returned report rather than raised.

    Parameters
    ----------
    run_dirs : Path or list of Path
        One run directory (or a one-element list): ``network``, ``constraint``, ``rates``,
        ``multipliers``, ``coverage``, ``stationary`` and ``safety.png``. Several: the overlays
        ``coverage``, ``constraint``, ``stationary`` and ``safety.png`` (a run that cannot
        contribute to one is left out of it, and the report says so).
    out_dir : Path, optional
        Where the PNGs go; default ``<run_dir>/figures`` for one run, required for several.
        Created only when a figure is written.
    summary : mapping, optional
        One run only: used instead of its ``summary.json`` (a run draws its figures before it
        writes the summary; pass the summary it will write, for the world, the status, the
        contact totals and onsets, ``first_feasible_s``).

    Returns
    -------
    FigureReport
        ``written`` (the files, at least one) and ``omitted`` (each figure or part not
        drawn, with its reason; ``lines()`` gives one line each).

    Raises
    ------
    NothingToDraw
        Not one figure could be drawn (e.g. a run interrupted before its first row, or
        without ``timeseries.npz``); one line with the reasons, ``.report`` the account.
        Nothing is written.
    RunDataError
        A run directory that cannot be read at all: not a directory, none of
        ``timeseries.npz``, ``summary.json``, ``scenario.toml``, or one of them unparsable
        (e.g. a truncated ``timeseries.npz``). The message names the path.
        (:class:`NothingToDraw` is a RunDataError, and both are ValueErrors: bad input.)
    ValueError
        No run directory, or several without ``out_dir``.
    """
    dirs = [Path(run_dirs)] if isinstance(run_dirs, str | Path) else [Path(d) for d in run_dirs]
    if not dirs:
        raise ValueError("make_figures needs at least one run directory, got none")
    if len(dirs) > 1 and out_dir is None:
        raise ValueError(
            f"out_dir is required when overlaying {len(dirs)} runs "
            f"({', '.join(str(d) for d in dirs)})"
        )
    if summary is not None and len(dirs) > 1:
        raise ValueError("summary= is for one run directory, got several")
    runs = [load_run(d, summary=summary) for d in dirs]
    out = Path(out_dir) if out_dir is not None else dirs[0] / "figures"
    figures, omitted = draw_figures(runs)
    if not figures:
        raise NothingToDraw(FigureReport(written=(), omitted=tuple(omitted)))
    written = tuple(save(fig, out / name) for name, fig in figures.items())
    return FigureReport(written=written, omitted=tuple(omitted))
