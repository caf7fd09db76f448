"""Rerun trace of a covcomm run: one ``.rrd`` file, written headless, or the same stream sent
live to a viewer (``TraceWriter(None, …, live=URL)``, ``covcomm run … --live``).

:class:`TraceWriter` logs the static scene once (arena, density, access points, reference
lines) and then, every ``stride``-th control step, the robots, their Voronoi and safe cells
(paper eq. 19–21), the weighted routing links ``T_ij R_ij`` and the per-robot time series
(coverage H, constraint c_i of eq. 8, multipliers λ_i, rates r_i of eq. 5, speeds vs α).

Logging is columnar: ``log_step`` only copies the step into preallocated numpy buffers;
every ``flush_every`` logged steps (and on :meth:`TraceWriter.close`) the buffers go out as
one ``send_columns`` chunk per entity, so the cost per step does not grow with the number of
entities or robots. Voronoi cells may be given as a tessellation's edges and safe cells as
their halfspaces (what the motion QP uses); they become polygons at send time, for all
buffered rows in one vectorised call each (:func:`covcomm.halfspaces.halfspace_polygons` for
the safe cells), as do the links (dropped where T_ij R_ij = 0) and the contact labels. Rows
already sent are in the file even if the process is killed later (a partially written
``.rrd`` loads); at most ``flush_every`` logged steps are lost.

Entities (read back by tests; keep the names):

========================  ===================================================================
``arena``                 arena outline (walls), static
``density``               φ as a colour image placed over the arena, static
``aps``, ``aps/keepout``  access-point markers; keep-out circles, static
``robots/points``         controlled points x_i (colour: bright = moving, pale = stationary)
``robots/targets``        targets x_i + δ_i
``robots/chassis``        chassis outline with a heading tick (MuJoCo, when headings given)
``cells/voronoi``         Voronoi cells V_i (closed strips, instance i = robot i)
``cells/safe``            safe cells F_i
``links``                 links i → j with T_ij R_ij > 0, radius ∝ T_ij R_ij
``contacts``              physical contacts (MuJoCo, when given), labelled
``plots/coverage``        [H, ∫_A φ]
``plots/constraint``      c_i, one multi-column Scalars entity (N columns)
``plots/multipliers``     λ_i (N columns)
``plots/rates``           r_i (N columns)
``plots/speed``           point speeds ‖ṗ_i‖ (N columns) and α
``plots/separation``      min_{i≠j} ‖x_i − x_j‖ and 2ρ
``faults/robots``         failed robots (message-passing runs): red "silent", orange "stopped"
``faults/aps``            access points in an outage, labelled
``comms/lost``            pairs whose messages were lost this step, radius ∝ fraction lost
``plots/queues``          packets queued per robot (N columns) and the team's backlog (traffic)
========================  ===================================================================

Timelines: ``step`` (sequence, the control-step index given by the caller) and ``sim_time``
(duration, seconds). rerun's 2-D view draws y downwards; every map entity carries a static
mirror transform (y → −y) so the map is drawn y up, as in the figures, while the logged
coordinates are the true ones.

The package: :mod:`~covcomm.trace.writer` (the writer), :mod:`~covcomm.trace.rows` (the row
buffers ``log_step`` fills), :mod:`~covcomm.trace.chunks` (a full buffer out as one chunk per
entity), :mod:`~covcomm.trace.scene` (the static scene and the blueprint),
:mod:`~covcomm.trace.strips` (line strips and polygons as arrow columns) and
:mod:`~covcomm.trace.colours`.
"""

from __future__ import annotations

import os

# rerun's native writer reports failed writes as coloured log lines on stderr; a run reports
# them itself (TraceWriter.close checks the file), once. RUST_LOG set by the user wins. Set
# here, before any submodule imports rerun: importing covcomm.trace.<module> runs this first.
os.environ.setdefault("RUST_LOG", "off")

from covcomm.trace.writer import FLUSH_TIMEOUT_S, TraceWriter  # noqa: E402

# Importable from here as before, though not in __all__.
from covcomm.trace.writer import OPEN_TIMEOUT_S as OPEN_TIMEOUT_S  # noqa: E402

__all__ = ["COMMS_ENTITIES", "ENTITIES", "FLUSH_TIMEOUT_S", "TraceWriter"]

ENTITIES: tuple[str, ...] = (
    "arena",
    "density",
    "aps",
    "aps/keepout",
    "robots/points",
    "robots/targets",
    "robots/chassis",
    "cells/voronoi",
    "cells/safe",
    "links",
    "contacts",
    "plots/coverage",
    "plots/constraint",
    "plots/multipliers",
    "plots/rates",
    "plots/speed",
    "plots/separation",
    "faults/robots",
    "faults/aps",
    "comms/lost",
    "plots/queues",
)
"""Entity paths a trace may contain (``robots/chassis`` and ``contacts`` only when given;
``faults/*`` and ``comms/lost`` only with ``failed``, ``plots/queues`` only with ``queues``)."""

#: The entities of message-passing runs: failed robots, dead APs, lost messages (``plots/queues``
#: comes with packet traffic).
COMMS_ENTITIES = ("faults/robots", "faults/aps", "comms/lost")
