"""The rerun trace of a run (``trace.rrd``): the loop's records mapped onto
:class:`covcomm.trace.TraceWriter` every ``stride``-th control step.

Steps of the message-passing controller also draw its failed robots, dead APs and the messages
lost between nodes within the channel's outer radius (pairs farther apart could not talk under
the paper's channel, and would hide the rest), and with traffic the queues.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from covcomm.sim.registry import world_kind

if TYPE_CHECKING:
    from covcomm.loop import RunStatus, Simulation, StepRecord
    from covcomm.scenario import Scenario
    from covcomm.trace import TraceWriter

__all__ = ["LIVE_FLUSH_EVERY", "LiveTraceSink", "TraceSink", "density_image"]

#: Logged steps a live stream buffers before it sends them (the file's writer: 250).
LIVE_FLUSH_EVERY = 10


def density_image(scenario: Scenario, size: int = 200) -> tuple[np.ndarray, tuple]:
    """φ on a ``size`` × ``size`` grid over the arena's bounding box, and that box."""
    xmin, ymin, xmax, ymax = scenario.arena().bounds
    gx = np.linspace(xmin, xmax, size)
    gy = np.linspace(ymin, ymax, size)
    q = np.stack(np.meshgrid(gx, gy), axis=-1)
    return scenario.density()(q), (xmin, ymin, xmax, ymax)


class TraceSink:
    """Logs the scene once and every ``stride``-th controller step to a ``.rrd`` file.

    Parameters
    ----------
    path : Path
        The ``.rrd`` to write.
    stride : int
        Log every stride-th control step (k = 0, stride, 2 stride, …).
    """

    name = "trace"

    def __init__(self, path: Path, *, stride: int = 1) -> None:
        self.path = Path(path)
        self.stride = int(stride)
        self._writer: TraceWriter | None = None

    def start(self, sim: Simulation) -> None:
        self._bodies = world_kind(sim.world_name).rigid_bodies
        self._reach_m = sim.scenario.channel.outer_m
        self._aps = sim.scenario.access_points()
        image, extent = density_image(sim.scenario)
        self._writer = None
        try:
            self._writer = self._open(sim, image, extent)
        except BaseException:  # interrupted or failed half-way: leave nothing behind
            self.path.unlink(missing_ok=True)
            raise

    def _open(self, sim: Simulation, image: np.ndarray, extent: tuple, **live: Any) -> TraceWriter:
        from covcomm.trace import TraceWriter

        s = sim.scenario
        return TraceWriter(
            None if live else self.path,
            arena_vertices=s.arena.vertices,
            density_image=image,
            extent=extent,
            access_points=s.access_points(),
            ap_keepout_m=s.motion.ap_keepout_m,
            two_rho_m=2 * s.motion.safety_margin_m,
            alpha_mps=s.motion.speed_mps,
            phi_mass=sim.phi_mass,
            n_robots=sim.n_robots,
            stride=1,  # on_step already calls it every stride-th step only
            world=sim.world_name,
            chassis_radius_m=s.robot.body_radius_m,
            recording_name=s.name,
            **live,
        )

    def on_step(self, record: StepRecord) -> None:
        out = record.scored
        if out is None or record.k % self.stride:
            return
        report = record.world
        tess, safe = out.tessellation, out.safe
        bodies = self._bodies
        self._writer.log_step(
            record.k,
            record.t_s,
            positions=record.positions,
            targets=out.targets,
            voronoi_edges=(tess.positions, tess.edge_start, tess.cell_start),
            safe_halfspaces=(safe.normal, safe.offset, safe.cell_start),
            link_src=out.links.src,
            link_dst=out.links.dst,
            link_weight=out.routing.T * out.links.reliability,
            coverage=out.coverage.coverage,
            constraint=out.routing.c,
            multipliers=out.routing.lam,
            rates=out.coverage.rates,
            moving=out.plan.moving,
            point_speed=report.max_point_speed,
            headings=record.start.headings if bodies else None,  # the chassis at t_k
            body_positions=record.start.body_positions if bodies else None,
            contacts=[c.as_trace_tuple() for c in report.contacts] or None,
            **self._comms(record),
        )

    def _comms(self, record: StepRecord) -> dict[str, Any]:
        """The message-passing step's faults, lost messages and queues, as log_step takes
        them (nothing for the paper's controller)."""
        rep = record.scored.comms
        if rep is None:
            return {}
        n = rep.failed.size
        x = record.positions
        # Robot pairs i < j: both directions together; then robot i ← AP k beacons.
        lost = rep.lost[:, :n] + rep.lost[:, :n].T
        sent = rep.sent[:, :n] + rep.sent[:, :n].T
        i, j = np.nonzero(np.triu(lost > 0, 1))
        d = np.linalg.norm(x[i] - x[j], axis=1)
        near = d < self._reach_m
        bi, bk = np.nonzero(rep.lost[:, n:] > 0)
        bd = np.linalg.norm(x[bi] - self._aps[bk], axis=1)
        bnear = bd < self._reach_m
        traffic = rep.traffic
        return {
            "failed": rep.failed,
            "dead_aps": rep.dead_aps,
            "lost_src": np.concatenate([i[near], bi[bnear]]),
            "lost_dst": np.concatenate([j[near], n + bk[bnear]]),
            "lost_weight": np.concatenate(
                [
                    lost[i[near], j[near]] / sent[i[near], j[near]],
                    rep.lost[bi[bnear], n + bk[bnear]] / rep.sent[bi[bnear], n + bk[bnear]],
                ]
            ),
            "queues": None if traffic is None else traffic.queues,
        }

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        if self._writer is not None:
            self._writer.close()
        return {}


class LiveTraceSink(TraceSink):
    """Streams the trace to a rerun viewer while the run runs: the entities and the blueprint
    of ``trace.rrd`` (``covcomm run … --live [URL]``).

    Parameters
    ----------
    target : str
        ``"spawn"`` (start a local viewer, ``rerun`` from rerun-sdk), a port, or a gRPC URL
        ``rerun+http://HOST:PORT/proxy`` (a viewer; ``rerun --serve-web`` or
        ``rerun --serve-grpc`` on a machine without a display, watched from a browser or with
        ``rerun --connect URL``): :func:`covcomm.trace.writer.live_url`.
    stride : int
        Stream every stride-th control step.

    Nothing of the live view fails a run: a viewer that cannot be reached or goes away costs
    a ``RuntimeWarning`` (once) and the stream stops; ``trace.rrd`` is written as always.
    """

    name = "live"

    def __init__(self, target: str = "spawn", *, stride: int = 1) -> None:
        from covcomm.trace.writer import live_url

        live_url(target)  # a bad target is bad input, before anything runs
        super().__init__(Path("live"), stride=stride)
        self.target = str(target)

    def start(self, sim: Simulation) -> None:
        self._bodies = world_kind(sim.world_name).rigid_bodies
        self._reach_m = sim.scenario.channel.outer_m
        self._aps = sim.scenario.access_points()
        image, extent = density_image(sim.scenario)
        self._writer = None
        try:
            self._writer = self._open(
                sim, image, extent, live=self.target, flush_every=LIVE_FLUSH_EVERY
            )
        except (OSError, RuntimeError) as e:
            self._stop(e)

    def on_step(self, record: StepRecord) -> None:
        if self._writer is None:
            return
        try:
            super().on_step(record)
        except (OSError, RuntimeError) as e:
            self._stop(e)

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        if self._writer is not None:
            try:
                self._writer.close()
            except (OSError, RuntimeError) as e:
                self._stop(e)
        return {}

    def _stop(self, error: BaseException) -> None:
        import warnings

        self._writer = None
        reason = " ".join(str(error).split()) or type(error).__name__
        warnings.warn(f"live view {self.target}: stopped ({reason})", RuntimeWarning, stacklevel=2)
