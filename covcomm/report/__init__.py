"""Figures of a run, reproducing the paper's Fig. 2–7 (section 6), and what happened to the
robots' bodies.

:func:`make_figures` reads a run directory (``timeseries.npz``, ``summary.json``,
``scenario.toml``; see ``docs/``) and writes PNGs, each drawn from the arrays present:

===================  ========================================================================
``network.png``      Fig. 2: robots, APs (rhombuses) and links over φ at start, middle, end
``constraint.png``   Fig. 3: c_i = r_out − r_in vs time on a symmetric-log axis (±1e-4 visible),
                     the deepest violators named, the verdict's violation bound drawn
``rates.png``        Fig. 4: r_i vs time and the mean rate per robot (bars)
``multipliers.png``  Fig. 5: λ_i vs time on a symmetric-log axis, wound-up multipliers marked
``coverage.png``     Fig. 6: H vs time with ∫_A φ dashed
``stationary.png``   Fig. 7: fraction of time each robot was stationary
``safety.png``       body gap vs 0 with contact events (counted by kind, marked in time),
                     point separation vs 2ρ, fastest point vs α
===================  ========================================================================

Given several run directories (e.g. ``paper-slow`` and ``paper-fast``) it writes overlays
instead: ``coverage.png`` (one line per run), ``constraint.png`` (one panel per run),
``stationary.png`` (grouped bars) and ``safety.png`` (one line per run: body gap against 0, point
separation in units of 2ρ, fastest point in units of α).

Runs that were interrupted or failed are read too; titles say so. What cannot be drawn is not
an error: :class:`FigureReport` ``omitted`` lists each figure (or part) left out with its
reason. Unreadable data raises :class:`RunDataError`, and so (as its subclass
:class:`NothingToDraw`) does a set of runs from which not one figure can be drawn. More than
:data:`~covcomm.report.layout.PER_ROBOT_MAX` robots are drawn as median and range bands; no
legend covers data.

Rendering is headless (matplotlib's Agg canvas through the object-oriented ``Figure`` API;
pyplot is never imported). Modules: ``data`` (loading), ``layout`` (canvases, legends,
aggregation), ``network``, ``communication`` (Fig. 3–5), ``objective`` (Fig. 6–7), ``safety``,
``omissions`` (the account), ``make`` (which figures, :func:`make_figures`).
"""

from __future__ import annotations

from covcomm.report.data import RunData, RunDataError, load_run
from covcomm.report.make import OVERLAY_FIGURES, SINGLE_FIGURES, draw_figures, make_figures
from covcomm.report.omissions import FigureReport, NothingToDraw, Omission

__all__ = [
    "OVERLAY_FIGURES",
    "SINGLE_FIGURES",
    "FigureReport",
    "NothingToDraw",
    "Omission",
    "RunData",
    "RunDataError",
    "draw_figures",
    "load_run",
    "make_figures",
]
