"""Algorithm 1 on explicit messages: :class:`MessageController`.

Every control step each working robot sends its neighbours what they need of it — its position,
its routes and multiplier after each primal–dual iteration, its constraint
(:mod:`covcomm.comms.messages`) — through the loss model, the delay and its own update
instants; every robot then plans from its own view (:mod:`covcomm.comms.views`): its cell
among the positions it holds, its routes on the multipliers it holds, its constraint with the
inflows its neighbours announced, the protection rows of the constraints they sent.

When every message of a step arrives at once and nothing has failed, every view is the truth:
the step runs :meth:`covcomm.network.Network.step`, bit for bit the paper's controller. Only
steps whose deliveries differ build the per-robot views.

What the step reports (``ControlStep``) is the truth the robots act in: the true H and r_i (of
the robots that sense), the links that exist (none to a silent robot or a dead AP), and the
true c_i of the routes they chose (eq. 8) — so a route to a neighbour that has gone silent
shows as a violation. What each robot believed is in ``ControlStep.comms``
(:class:`~covcomm.comms.report.CommsReport`), with the messages lost, the faults and the
packet traffic.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import numpy as np

from covcomm import seeding
from covcomm.channel import Links, links
from covcomm.comms.faults import FaultSchedule, FaultState
from covcomm.comms.loss import LinkLoss, LossModel
from covcomm.comms.messages import Inbox, MessageKind, Radio, rounds_per_step
from covcomm.comms.report import CommsReport
from covcomm.comms.traffic import PacketQueues, TrafficReport
from covcomm.comms.views import (
    ViewLinks,
    dual_steps,
    neighbour_rows,
    view_cells,
    view_coverage,
    view_links,
)
from covcomm.coverage import Coverage, evaluate
from covcomm.geometry import Tessellation, voronoi
from covcomm.loop.margins import MarginPolicy
from covcomm.network import AgentState, ControlStep, Network
from covcomm.routing import RoutingResult, RoutingStatus, StepRule, constraint

if TYPE_CHECKING:
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World, WorldStepReport

__all__ = ["MessageController"]

_POS, _BEACON = 0, 1


class MessageController:
    """Algorithm 1 for a team whose robots act on the messages they received.

    Parameters
    ----------
    network : Network
        The algorithm's pieces (geometry, coverage, routing, motion) and the fast path.
    loss : LossModel
    faults : FaultSchedule
    seed : int
        The scenario's seed: streams ``"comms_loss"``, ``"comms_phase"``, ``"traffic"``.
    control_period_s : float, s
    delay_steps : int
        Messages arrive this many control steps late.
    update_period_s : float, s
        Each robot sends only every update_period_s (random phase); ≤ one period: every step.
    stale_after_s : float, s
        Older values are treated as absent.
    dual_damping : bool
        Divide robot i's dual step by 1 + a_i/Δt, a_i the excess age of the oldest λ̃_j it
        routes on (a remedy beyond the paper).
    traffic_slots : int or None
        Simulate the packets with this many slots per control period (None: no traffic).
    margins : MarginPolicy, optional
        The margin and prediction policy (:class:`~covcomm.loop.margins.MarginPolicy`, as the
        paper's controller's); default: none.
    views_always : bool
        Build the per-robot views even when every message arrived (for tests: they must
        then agree with the fast path to rounding).
    repair : bool
        After the dual iterations, a robot that believes itself short (c̃_i < m) spends its
        unused time on its most reliable links into an AP or into a robot whose last
        broadcast c̃_j shows surplus, up to its share of that surplus (the robust
        controller's route repair in its one-hop, message-passing form; the fast path's
        router does the same when it is :class:`~covcomm.teams.robust.RepairRouter`).
    """

    def __init__(
        self,
        network: Network,
        *,
        loss: LossModel,
        faults: FaultSchedule,
        seed: int,
        control_period_s: float,
        delay_steps: int = 0,
        update_period_s: float = 0.0,
        stale_after_s: float = 0.25,
        dual_damping: bool = False,
        traffic_slots: int | None = None,
        margins: MarginPolicy | None = None,
        views_always: bool = False,
        repair: bool = False,
    ) -> None:
        if not control_period_s > 0:
            raise ValueError(f"control_period_s={control_period_s} must be > 0")
        if not stale_after_s > 0:
            raise ValueError(f"stale_after_s={stale_after_s} must be > 0")
        if traffic_slots is not None and int(traffic_slots) < 1:
            raise ValueError(f"traffic_slots={traffic_slots} must be >= 1 or None")
        self.network = network
        self.loss = loss
        self.faults = faults
        self.seed = int(seed)
        self.dt = float(control_period_s)
        self.delay_steps = int(delay_steps)
        self.update_period_s = float(update_period_s)
        self.stale_after_s = float(stale_after_s)
        self.dual_damping = bool(dual_damping)
        self.traffic_slots = None if traffic_slots is None else int(traffic_slots)
        self.margins = margins if margins is not None else MarginPolicy(control_period_s=self.dt)
        self.views_always = bool(views_always)
        self.repair = bool(repair)
        self.state: AgentState | None = None

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: World) -> MessageController:
        """The scenario's controller with its ``[comms]``, ``[faults]`` and ``[traffic]``."""
        from covcomm.loop.controller import build_network

        c, dt = scenario.comms, scenario.motion.control_period_s
        tr = scenario.traffic
        return cls(
            build_network(scenario),
            loss=LossModel(
                kind=c.loss,
                probability=c.loss_probability,
                channel=scenario.channel(),
                burst_start=c.burst_start_probability,
                burst_end=c.burst_end_probability,
                burst_loss=c.burst_loss_probability,
            ),
            faults=scenario.faults.schedule(),
            seed=scenario.seed,
            control_period_s=dt,
            delay_steps=c.delay_steps,
            update_period_s=c.update_period_s,
            stale_after_s=c.stale_after_s,
            dual_damping=c.dual_damping,
            traffic_slots=int(round(tr.link_rate_hz * dt)) if tr.enabled else None,
            margins=MarginPolicy.from_scenario(scenario, world),
        )

    # ------------------------------------------------------------------ the loop's calls

    def reset(self, n_robots: int) -> None:
        net = self.network
        self.n = n = int(n_robots)
        self.k_aps = net.access_points.shape[0]
        self.state = net.initial_state(n)
        self.margins.reset()
        self._k = 0
        self._inbox: Inbox | None = None
        self._radio: Radio | None = None
        self._sync: tuple | None = None
        self._links = LinkLoss(self.loss, seeding.rng(self.seed, "comms_loss"), (n, n + self.k_aps))
        period = self.update_period_s
        self._async = period > self.dt * (1 + 1e-9)
        phase = seeding.rng(self.seed, "comms_phase").random(n) * period
        self._next_update = phase
        self._traffic = None
        if self.traffic_slots is not None:
            self._traffic = PacketQueues(
                n,
                slots=self.traffic_slots,
                link_rate_hz=self.traffic_slots / self.dt,
                rng=seeding.rng(self.seed, "traffic"),
            )
        self._off = ~np.eye(n, dtype=bool)

    def plan(
        self,
        positions: np.ndarray,
        *,
        previous: WorldStepReport | None,
        timings: dict[str, float] | None = None,
    ) -> ControlStep:
        if self.state is None:
            raise RuntimeError("reset() the controller before plan()")
        clock = time.perf_counter
        t0 = clock()
        net, n, k = self.network, self.n, self._k
        t = k * self.dt
        seen = np.asarray(positions, dtype=float)
        x = self.margins.predict(seen)  # what each robot plans from and tells its neighbours
        if self._inbox is None:  # the team starts knowing its start configuration
            self._inbox = Inbox.start(x, self.k_aps)
            self._radio = Radio(self._inbox, self.delay_steps)
        extra = self.margins.extra(previous, n)
        fault = self.faults.at(t, n_robots=n, n_aps=self.k_aps)
        talk = self._due(t) & ~fault.silent
        listen = ~fault.silent
        rounds = rounds_per_step(net.router.iterations)
        nodes = np.concatenate([seen, net.access_points])
        diff = seen[:, None, :] - nodes[None]
        dist = np.sqrt(diff[..., 0] * diff[..., 0] + diff[..., 1] * diff[..., 1])
        arrive = self._links.draw(dist, rounds)
        pair_ok = talk[None, :] & listen[:, None] & self._off
        arrived = arrive[:, :, :n] & pair_ok
        beacon_ok = listen[:, None] & ~fault.dead_aps[None, :]
        beacons = arrive[_BEACON, :, n:] & beacon_ok
        fast = (
            not self.views_always
            and self.delay_steps == 0
            and not fault.any
            and bool(talk.all())
            and bool(arrived[:, self._off].all())
            and bool(beacons.all())
        )
        if timings is not None:
            timings["comms"] = clock() - t0
        if fast:
            out = net.step(x, self.state, extra_margin_m=extra, timings=timings)
            self._sync = (x, out.routing, out.links, t)
            believed = out.routing.c
            heard = np.ones((n, n), dtype=bool)
            chosen = (out.links.src, out.links.dst, out.routing.T)
        else:
            out, believed, heard, chosen = self._view_step(
                x, t, k, fault, arrived, beacons, extra, timings
            )
        sent = np.zeros((n, n + self.k_aps), dtype=np.int64)
        sent[:, :n] = (rounds - 1) * pair_ok
        sent[:, n:] = beacon_ok
        got = np.zeros_like(sent)
        got[:, :n] = np.delete(arrived, _BEACON, axis=0).sum(axis=0)
        got[:, n:] = beacons
        traffic = self._advance_traffic(out, t, fault, timings)
        report = CommsReport(
            fast=fast,
            failed=fault.failed,
            dead_aps=fault.dead_aps,
            heard=heard,
            sent=sent,
            lost=sent - got,
            believed_constraint=believed,
            route_src=chosen[0],
            route_dst=chosen[1],
            route_share=chosen[2],
            traffic=traffic,
        )
        self.state = out.state
        self.margins.record(out.plan.steps)
        self._k = k + 1
        return dataclasses.replace(out, comms=report)

    # ------------------------------------------------------------------ pieces

    def _advance_traffic(
        self, out: ControlStep, t: float, fault: FaultState, timings: dict[str, float] | None
    ) -> TrafficReport | None:
        """The packets of the control period on the routes the step chose (None: no traffic)."""
        if self._traffic is None:
            return None
        t1 = time.perf_counter()
        lk = out.links
        self._traffic.advance(
            t,
            rates=out.coverage.rates,
            src=lk.src,
            dst=lk.dst,
            share=out.routing.T,
            success=lk.reliability,
            silent=fault.silent,
        )
        if timings is not None:
            timings["traffic"] = time.perf_counter() - t1
        return self._traffic.report()

    def _due(self, t: float) -> np.ndarray:
        """(N,) bool: robots with an update instant in (t − Δt, t] (all, when synchronous)."""
        if not self._async:
            return np.ones(self.n, dtype=bool)
        period = self.update_period_s
        due = self._next_update <= t + 1e-9
        if due.any():
            steps = np.floor((t + 1e-9 - self._next_update[due]) / period) + 1.0
            self._next_update[due] += steps * period
        return due

    def _catch_up(self) -> None:
        """Write the last fast step's messages into the inbox (they all arrived)."""
        if self._sync is None:
            return
        x, routing, lk, t = self._sync
        box, n = self._inbox, self.n
        box.position[:] = x[None]
        box.multiplier[:] = routing.lam[None]
        box.constraint[:] = routing.c[None]
        box.routes[:] = 0.0
        rr = lk.dst < n
        box.routes[lk.dst[rr], lk.src[rr]] = routing.T[rr]
        for stamp in box.sent_at.values():
            stamp[:] = t
        self._sync = None

    def _view_routing(
        self, vl: ViewLinks, cov: Coverage, k: int, t: float, arrived: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The primal–dual iterations (eq. 17–18) on every robot's view, exchanging routes and
        multipliers after each; returns T on the view's links, the routes held (receiver i,
        sender j: T̃_ji), λ and the believed c_i (eq. 8), which is then broadcast."""
        n, box, radio, stale = self.n, self._inbox, self._radio, self.stale_after_s
        router = self.network.router
        eps = dual_steps(
            vl,
            rule=StepRule(router.rule),
            step_size=router.step_size,
            weight=router.weight,
            curvature_floor=router.curvature_floor,
        )
        if self.dual_damping and vl.robot_link.any():
            lk, rr = vl.links, vl.robot_link
            age = box.age(MessageKind.MULTIPLIER, t)[lk.src[rr], lk.dst[rr]]
            oldest = np.zeros(n)
            np.maximum.at(oldest, lk.src[rr], age)
            eps = eps / (1.0 + np.maximum(oldest - self.dt, 0.0) / self.dt)
        target = cov.rates + router.margin
        lam = self.state.multipliers
        rr = vl.robot_link
        src_rr, dst_rr = vl.links.src[rr], vl.links.dst[rr]
        for it in range(router.iterations):
            T = vl.primal(lam, box.multiplier, weight=router.weight)
            rows = np.zeros((n, n))
            rows[src_rr, dst_rr] = T[rr]
            radio.exchange(k, 2 + 2 * it, MessageKind.ROUTES, arrived[2 + 2 * it], rows, t)
            held = np.where(box.fresh(MessageKind.ROUTES, t, stale), box.routes, 0.0)
            out_f, in_f = vl.flows(T, held, cov.rates)
            g = out_f - in_f - target
            lam = np.maximum(lam - eps * g, 0.0)
            radio.exchange(k, 3 + 2 * it, MessageKind.MULTIPLIER, arrived[3 + 2 * it], lam, t)
        c_view = g + router.margin
        last = arrived.shape[0] - 1
        radio.exchange(k, last, MessageKind.CONSTRAINT, arrived[last], c_view, t)
        return T, held, lam, c_view

    def _view_repair(
        self, vl: ViewLinks, T: np.ndarray, c_view: np.ndarray, t: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """``repair`` of the class: T on the view's links and the believed c_i after it.

        A receiver's surplus c̃_j − m (as the sender last heard it, fresh) is shared among the
        robots with a link into it (each sender takes at most its 1/k of it), so senders
        that cannot hear one another do not spend the same surplus twice.
        """
        m = self.network.router.margin
        short = m - c_view
        if not (short > 0).any():
            return T, c_view
        lk, n, box = vl.links, self.n, self._inbox
        fresh = box.fresh(MessageKind.CONSTRAINT, t, self.stale_after_s)
        senders = np.bincount(lk.dst, minlength=n + lk.n_aps)
        spare = np.maximum(1.0 - np.bincount(lk.src, weights=T, minlength=n), 0.0)
        T = np.array(T, dtype=float, copy=True)
        c_view = np.array(c_view, dtype=float, copy=True)
        for i in np.flatnonzero(short > 0):
            mine = np.flatnonzero(lk.src == i)
            for e in mine[np.argsort(-lk.reliability[mine], kind="stable")]:
                need = m - c_view[i]
                if need <= 1e-15 or spare[i] <= 1e-15:
                    break
                j, rel = int(lk.dst[e]), float(lk.reliability[e])
                if rel <= 0.0:
                    continue
                if j >= n:
                    room = np.inf
                elif fresh[i, j]:
                    room = (box.constraint[i, j] - m) / max(int(senders[j]), 1)
                else:
                    room = 0.0
                flow = min(need, spare[i] * rel, room)
                if flow <= 1e-15:
                    continue
                T[e] += flow / rel
                spare[i] -= flow / rel
                c_view[i] += flow
        return T, c_view

    def _view_step(
        self,
        x: np.ndarray,
        t: float,
        k: int,
        fault: FaultState,
        arrived: np.ndarray,
        beacons: np.ndarray,
        extra: np.ndarray | None,
        timings: dict[str, float] | None,
    ) -> tuple[ControlStep, np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
        """One step planned by every robot from its own view; returns the step (the truth in
        its coverage, links and routing), the believed c_i, who heard whom and the routes
        chosen (src, dst, T on the robots' own links)."""
        clock = time.perf_counter
        t0 = clock()
        self._catch_up()
        net = self.network
        box, radio, stale = self._inbox, self._radio, self.stale_after_s
        radio.exchange(k, _POS, MessageKind.POSITION, arrived[_POS], x, t)
        radio.exchange(k, _BEACON, MessageKind.BEACON, beacons, None, t)
        off = self._off
        known = box.fresh(MessageKind.POSITION, t, stale) & off
        truth = voronoi(x, net.arena)
        cells = view_cells(
            x, box.position, known, net.arena, net.motion.safety_margin_m, truth=truth
        )
        t1 = clock()
        cov = view_coverage(cells, net.density, net.sensing)
        t2 = clock()
        lam_ok = box.fresh(MessageKind.MULTIPLIER, t, stale)
        ap_ok = box.fresh(MessageKind.BEACON, t, stale)
        vl = view_links(x, box.position, known & lam_ok, net.access_points, ap_ok, net.channel)
        T, held, lam, c_view = self._view_routing(vl, cov, k, t, arrived)
        if self.repair:
            T, c_view = self._view_repair(vl, T, c_view, t)
        silent = fault.silent
        if silent.any():  # a silent robot computes nothing: its multiplier stays
            lam = np.where(silent, self.state.multipliers, lam)
        grad_c = vl.link_gradient(T, held) - cov.grad_rates
        t3 = clock()
        neighbours = None
        if net.motion.protect_neighbours:
            c_ok = box.fresh(MessageKind.CONSTRAINT, t, stale) & off
            neighbours = neighbour_rows(vl, T, held, cells, cov, box.constraint, c_ok)
        plan, state = net.act(
            x,
            self.state,
            grad_coverage=cov.grad_coverage,
            constraint=c_view,
            multipliers=lam,
            grad_constraint=grad_c,
            safe=cells.safe,
            neighbours=neighbours,
            extra_margin_m=extra,
            frozen=fault.frozen,
        )
        t4 = clock()
        tess, cov_true, lk_true = self._truth(x, truth, fault)
        T_true = self._true_routes(vl.links, T, lk_true, silent)
        c_true = constraint(lk_true, T_true, cov_true.rates)
        routing = RoutingResult(
            T=T_true,
            lam=lam,
            c=c_true,
            status=RoutingStatus.FEASIBLE if (c_true >= 0).all() else RoutingStatus.VIOLATED,
            iterations=net.router.iterations,
        )
        if timings is not None:
            timings["geometry"] = t1 - t0
            timings["coverage"] = t2 - t1
            timings["routing"] = t3 - t2
            timings["motion"] = t4 - t3
            timings["truth"] = clock() - t4
        step = ControlStep(
            tessellation=tess,
            safe=cells.safe,
            coverage=cov_true,
            links=lk_true,
            routing=routing,
            grad_constraint=grad_c,
            plan=plan,
            targets=x + plan.steps,
            state=state,
        )
        share = np.where(silent[vl.links.src], 0.0, T)
        return step, c_view, known | ~off, (vl.links.src, vl.links.dst, share)

    def _truth(
        self, x: np.ndarray, truth: Tessellation, fault: FaultState
    ) -> tuple[Tessellation, Coverage, Links]:
        """The team as it is: the partition among the robots that sense (silent robots own no
        cell), their true coverage, and the links that exist (none to or from a silent robot,
        none to a dead AP)."""
        net, n = self.network, self.n
        silent = fault.silent
        tess = truth if not silent.any() else _without(x, silent, net.arena)
        cov = evaluate(tess, net.density, net.sensing)
        lk = links(x, net.access_points, net.channel)
        keep = ~silent[lk.src]
        to_robot = lk.dst < n
        keep &= np.where(to_robot, ~silent[np.minimum(lk.dst, n - 1)], True)
        keep &= np.where(to_robot, True, ~fault.dead_aps[np.maximum(lk.dst - n, 0)])
        if not keep.all():
            lk = Links(
                src=lk.src[keep],
                dst=lk.dst[keep],
                distance=lk.distance[keep],
                reliability=lk.reliability[keep],
                derivative=lk.derivative[keep],
                unit=lk.unit[keep],
                n_robots=lk.n_robots,
                n_aps=lk.n_aps,
            )
        return tess, cov, lk

    def _true_routes(
        self, chosen: Links, T: np.ndarray, true_links: Links, silent: np.ndarray
    ) -> np.ndarray:
        """T of each robot's own links read on the links that exist (0 where a robot does
        not route on an existing link; a silent robot routes nothing)."""
        n = self.n
        dense = np.zeros((n, n + self.k_aps))
        dense[chosen.src, chosen.dst] = T
        dense[silent] = 0.0
        return dense[true_links.src, true_links.dst]


def _without(x: np.ndarray, silent: np.ndarray, arena) -> Tessellation:
    """The Voronoi partition among the robots that are not silent, indexed by robot (silent
    robots own no cell)."""
    n = x.shape[0]
    alive = np.flatnonzero(~silent)
    tess = voronoi(x[alive], arena)
    other = tess.edge_other.copy()
    sh = other >= 0
    other[sh] = alive[other[sh]]
    counts = np.zeros(n, dtype=np.intp)
    counts[alive] = np.diff(tess.cell_start)
    areas = np.zeros(n)
    areas[alive] = tess.areas
    return Tessellation(
        positions=x,
        edge_cell=alive[tess.edge_cell],
        edge_other=other,
        edge_start=tess.edge_start,
        edge_end=tess.edge_end,
        cell_start=np.concatenate([[0], np.cumsum(counts)]).astype(np.intp),
        areas=areas,
    )
