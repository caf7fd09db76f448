"""The run's time series: one row per control step into ``timeseries.npz``.

:class:`TimeseriesSink` owns the row layout — :data:`SERIES`, every array with its dtype,
shape, unit and the instant it refers to, the one source of the outputs reference — and writes
through :class:`covcomm.record.Recorder`, so memory stays flat and an interrupted run still
leaves a readable file (with every array, 0 rows if it ended before the first step). When the
run ends it adds :data:`CONSTANTS` (AP positions, ∫φ, the routing at the last step) and the
summary's settling times of H.

Row k describes control step k: its *states* are those at t_k = ``t[k]`` (what the controller
saw and computed from it, and the chassis); its *interval* arrays cover [t_k, t_k + Δt]
(extrema over every physics step, contact counts, the tracking error at its end).

The rows come from each step's :attr:`~covcomm.loop.StepRecord.scored`: for a controller that
is not one of the testbed's Algorithm-1 controllers (``lloyd``, a ``module:Class`` of the
user's) and for commands given to ``Simulation.step(u)``, H, r_i and c_i are the testbed's at
the true positions, c_i and λ_i those of the routing reference when the controller routes
nothing (λ_i NaN where no routes satisfy every robot), ``moving`` is a non-zero command and
``status`` 1 (moved) or 0 (:mod:`covcomm.loop.score`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from covcomm.record import Recorder
from covcomm.routing import dense
from covcomm.sim.world import ContactEvent, ContactKind

if TYPE_CHECKING:
    from covcomm.loop import RunStatus, Simulation, StepRecord

__all__ = [
    "CONSTANTS",
    "CONTACT_KINDS",
    "DENSE_ROUTING_MAX",
    "SERIES",
    "Array",
    "TimeseriesSink",
    "settling_times",
]

#: Columns of ``contact_events``.
CONTACT_KINDS = tuple(str(k) for k in ContactKind)
_NO_CONTACTS = np.zeros(len(CONTACT_KINDS), dtype=np.int64)
_COLUMN = {k: i for i, k in enumerate(ContactKind)}

#: Above this many robots ``routing_final`` is written sparse (``routing_final_src``,
#: ``routing_final_dst``, ``routing_final_T``: the links with R > 0) instead of N × (N+K).
DENSE_ROUTING_MAX = 200


@dataclass(frozen=True)
class Array:
    """One array of ``timeseries.npz``.

    Attributes
    ----------
    name : str
    dtype : str
    shape : tuple of str and int
        Symbolic: S rows (logged steps), N robots, K access points, L links; per-row arrays
        start with S.
    unit : str
    instant : str
        ``t_k`` (state at the row's time), ``[t_k, t_k+Δt]`` (over the row's control
        interval), ``t_k+Δt``, ``end`` (at the last step) or ``—`` (constant).
    description : str
    when : str
        ``always``, ``rigid bodies`` (worlds whose robots have chassis of their own), ``traffic
        enabled`` (the scenario's ``[traffic] enabled``), ``N <= 200`` or ``N > 200`` (the
        routing written dense or sparse).
    """

    name: str
    dtype: str
    shape: tuple[str | int, ...]
    unit: str
    instant: str
    description: str
    when: str = "always"


_T, _I = "t_k", "[t_k, t_k+Δt]"
#: The per-step arrays, in the order they are written.
SERIES: tuple[Array, ...] = (
    Array("t", "float64", ("S",), "s", _T, "t_k = k Δt, the row's time"),
    Array("positions", "float64", ("S", "N", 2), "m", _T,
          "controlled points x_i as the controller saw them"),
    Array("targets", "float64", ("S", "N", 2), "m", _T,
          "x_i + δ_i, where the step's command takes the point (eq. 26)"),
    Array("moving", "bool", ("S", "N"), "—", _T,
          "robot took a QP step (c_i ≥ 0, Algorithm 1, and its QP solved)"),
    Array("coverage", "float64", ("S",), "—", _T, "H (eq. 4)"),
    Array("rates", "float64", ("S", "N"), "—", _T, "r_i, information rates (eq. 5)"),
    Array("constraint", "float64", ("S", "N"), "—", _T,
          "c_i = r_out − r_in (eq. 8) after the step's routing update"),
    Array("multipliers", "float64", ("S", "N"), "—", _T, "λ_i after the dual update (eq. 18)"),
    Array("status", "int8", ("S", "N"), "—", _T,
          "motion status: 0 stationary (c_i < 0), 1 moved, 2 QP infeasible, 3 QP failed, "
          "4 recovery step"),
    Array("tracking_error", "float64", ("S", "N"), "m", "t_k+Δt",
          "‖p_i(t_k + Δt) − target_i‖"),
    Array("outside_safe", "bool", ("S", "N"), "—", _T,
          "x_i outside its safe cell F_i or inside an AP keep-out"),
    Array("min_point_separation", "float64", ("S",), "m", _I,
          "smallest distance between two controlled points, every physics step"),
    Array("min_body_gap", "float64", ("S",), "m", _I,
          "smallest chassis clearance to a chassis, wall or mast (< 0: overlap)"),
    Array("max_point_speed", "float64", ("S", "N"), "m/s", _I,
          "largest speed of each controlled point"),
    Array("contact_events", "int64", ("S", 3), "—", _I,
          "contacting pairs × physics steps: robot–robot, robot–wall, robot–AP"),
    Array("headings", "float64", ("S", "N"), "rad", _T, "chassis headings θ_i",
          "rigid bodies"),
    Array("body_positions", "float64", ("S", "N", 2), "m", _T, "chassis centres",
          "rigid bodies"),
    Array("point_speed", "float64", ("S", "N"), "m/s", _T, "speed of the controlled points",
          "rigid bodies"),
    Array("body_speed", "float64", ("S", "N"), "m/s", _T, "planar speed of the chassis",
          "rigid bodies"),
    Array("queues", "int64", ("S", "N"), "packets", "t_k+Δt",
          "data packets queued at each robot after the interval's transmissions",
          "traffic enabled"),
)  # fmt: skip
#: The arrays written once, when the run ends.
CONSTANTS: tuple[Array, ...] = (
    Array("access_points", "float64", ("K", 2), "m", "—", "AP positions"),
    Array("phi_mass", "float64", (), "—", "—", "∫_A φ, the upper bound of H"),
    Array("routing_final", "float64", ("N", "N+K"), "—", "end",
          "T_ij at the last step, columns robots then APs", f"N <= {DENSE_ROUTING_MAX}"),
    Array("routing_final_src", "int64", ("L",), "—", "end",
          "links with R_ij > 0 at the last step: sender", f"N > {DENSE_ROUTING_MAX}"),
    Array("routing_final_dst", "int64", ("L",), "—", "end",
          "receiver (≥ N: an AP)", f"N > {DENSE_ROUTING_MAX}"),
    Array("routing_final_T", "float64", ("L",), "—", "end", "T_ij on those links",
          f"N > {DENSE_ROUTING_MAX}"),
)  # fmt: skip


def _schema(
    n: int, rigid_bodies: bool, traffic: bool = False
) -> dict[str, tuple[str, tuple[int, ...]]]:
    """The recorder's schema of :data:`SERIES` for N robots (row shapes, S dropped)."""
    size = {"N": n}
    when = {"always": True, "rigid bodies": rigid_bodies, "traffic enabled": traffic}
    return {
        a.name: (a.dtype, tuple(size.get(d, d) for d in a.shape[1:]))
        for a in SERIES
        if when[a.when]
    }


class TimeseriesSink:
    """Writes ``timeseries.npz`` (the arrays of :data:`SERIES` and :data:`CONSTANTS`).

    Parameters
    ----------
    path : Path
        The ``.npz`` to write.
    rigid_bodies : bool
        Also record the chassis (``headings``, ``body_positions``, ``point_speed``,
        ``body_speed``): worlds whose robots have bodies of their own.
    """

    name = "timeseries"

    def __init__(self, path: Path, *, rigid_bodies: bool) -> None:
        self.path = Path(path)
        self.rigid_bodies = bool(rigid_bodies)
        self._recorder: Recorder | None = None

    def start(self, sim: Simulation) -> None:
        self._recorder = None
        self._traffic = sim.scenario.traffic.enabled
        try:
            schema = _schema(sim.n_robots, self.rigid_bodies, self._traffic)
            self._recorder = Recorder(self.path, schema=schema)
        except BaseException:  # interrupted or failed half-way: leave nothing behind
            Recorder.discard(self.path)
            raise
        self._last: StepRecord | None = None

    def on_step(self, record: StepRecord) -> None:
        out = record.scored
        if out is None:
            return
        report = record.world
        row = dict(
            t=record.t_s,
            positions=record.positions,
            targets=out.targets,
            moving=out.plan.moving,
            coverage=out.coverage.coverage,
            rates=out.coverage.rates,
            constraint=out.routing.c,
            multipliers=out.routing.lam,
            status=out.plan.status,
            tracking_error=record.tracking_error,
            outside_safe=record.outside_safe,
            min_point_separation=report.min_point_separation_m,
            min_body_gap=report.min_body_gap_m,
            max_point_speed=report.max_point_speed,
            contact_events=_contact_counts(report.contacts),
        )
        if self.rigid_bodies:  # the chassis at t_k, like every state in the row
            start = record.start
            row.update(
                headings=start.headings,
                body_positions=start.body_positions,
                point_speed=start.point_speed,
                body_speed=start.body_speed,
            )
        if self._traffic:
            row["queues"] = out.comms.traffic.queues
        self._recorder.append(**row)
        self._last = record

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        if self._recorder is None:
            return {}
        constants: dict[str, np.ndarray] = {
            "access_points": sim.scenario.access_points(),
            "phi_mass": np.array(sim.phi_mass),
        }
        if self._last is not None:
            last = self._last.scored
            lk = last.links
            if sim.n_robots <= DENSE_ROUTING_MAX:
                constants["routing_final"] = dense(lk, last.routing.T)
            else:  # (N, N+K) would be mostly zeros: the links with R > 0, as COO triplets
                constants["routing_final_src"] = lk.src
                constants["routing_final_dst"] = lk.dst
                constants["routing_final_T"] = last.routing.T
        try:
            self._recorder.finalize(constants=constants)
        except OSError as e:
            raise OSError(e.errno, f"{self.path.name}: {e.strerror or e}") from None
        return {"coverage": settling_times(self.path, sim.control_period_s)}


def _contact_counts(contacts: tuple[ContactEvent, ...]) -> np.ndarray:
    """(3,) contact events of an interval by kind (robot–robot, robot–wall, robot–AP)."""
    if not contacts:
        return _NO_CONTACTS
    counts = np.zeros(len(CONTACT_KINDS), dtype=np.int64)
    for c in contacts:
        counts[_COLUMN[c.kind]] += 1
    return counts


def settling_times(path: Path, dt: float) -> dict[str, float | None]:
    """Times at which H first came within 1 % and 0.1 % of its total gain, s."""
    try:
        with np.load(path) as z:
            h = z["coverage"]
    except (OSError, KeyError, ValueError):
        return {"t99_s": None, "t999_s": None}
    if h.size < 2:
        return {"t99_s": None, "t999_s": None}
    gain = h[-1] - h[0]
    out: dict[str, float | None] = {}
    for key, frac in (("t99_s", 0.01), ("t999_s", 0.001)):
        out[key] = float(np.argmax(h >= h[-1] - frac * abs(gain)) * dt)
    return out
