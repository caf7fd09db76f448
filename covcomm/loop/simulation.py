"""The closed loop as an object: a world, a controller, and the steps between them.

:class:`Simulation` owns nothing but the loop: no files, no signals, no rerun. At every control
step t_k it reads the controlled points from the world, asks the controller for its step (or
takes the caller's command), holds the command ``u = δ / Δt`` over the interval (eq. 26) and
returns a :class:`~covcomm.loop.StepRecord`. :meth:`Simulation.run` drives many steps through
sinks (:mod:`covcomm.sinks` writes the run directory's outputs as sinks) and a stop condition.

Examples
--------
>>> from covcomm.scenario import load_scenario
>>> sim = Simulation.from_scenario(load_scenario("paper-slow"), world="kinematic")
>>> sim.reset().shape
(14, 2)
>>> record = sim.step()
>>> record.k, record.control is not None, record.velocities.shape
(0, True, (14, 2))
>>> own = sim.step(np.zeros((14, 2)))      # the caller's command: everyone stands still
>>> bool(np.array_equal(own.world.positions, own.positions)), own.control
(True, None)
"""

from __future__ import annotations

import numbers
import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np

from covcomm import proximity
from covcomm.density import phi_mass
from covcomm.geometry import safe_cells, voronoi
from covcomm.loop.controller import Controller
from covcomm.loop.records import RunOutcome, RunStatus, StepRecord
from covcomm.loop.score import Referee, self_scored
from covcomm.loop.sink import Sink
from covcomm.loop.stop import StopCondition
from covcomm.loop.traffic import ScoredTraffic, carries_traffic
from covcomm.network import ControlStep
from covcomm.numeric import real_array, row_norms
from covcomm.sim.wrappers import perturbed_world

if TYPE_CHECKING:
    from covcomm.geometry import SafeCells
    from covcomm.scenario import Scenario
    from covcomm.sim.world import World, WorldSnapshot, WorldStepReport

__all__ = ["Simulation"]

#: Slack below which a controlled point counts as outside its safe cell or AP keep-out, m.
_OUTSIDE_TOL_M = 1e-9
#: Robot–AP tables up to this many entries are computed whole; larger ones from k-d trees.
_DENSE_AP_MAX = 16384


class Simulation:
    """A world and a controller closed into a loop.

    Parameters
    ----------
    scenario : Scenario
        The configuration: control period, start, access points and keep-outs, and what the
        sinks read (∫φ, α, 2ρ, …).
    world : World
        Not yet reset (see :mod:`covcomm.sim`).
    controller : Controller
        Plans each step (:class:`~covcomm.loop.PaperController` is the paper's).
    world_name : str
        The registered name of ``world`` (:func:`covcomm.sim.world_names`), for the outputs.
    """

    def __init__(
        self, scenario: Scenario, world: World, controller: Controller, *, world_name: str
    ) -> None:
        self.scenario = scenario
        self.world = world
        self.controller = controller
        self.world_name = world_name
        self.control_period_s = float(scenario.motion.control_period_s)
        self.n_robots = scenario.n_robots
        self._ap = scenario.access_points()
        self._keepout = scenario.motion.ap_keepout_m
        self._k = 0
        self._ready = False
        self._previous: WorldStepReport | None = None
        self._start: WorldSnapshot | None = None
        self._phi_mass: float | None = None
        self._ap_tree = None
        #: The outcome of the last :meth:`run`, also when it raised.
        self.last_outcome: RunOutcome | None = None
        #: Scores the steps the controller's own account does not (:mod:`covcomm.loop.score`).
        self.referee = Referee(scenario)
        self._self_scored = self_scored(controller)
        #: With ``[traffic] enabled``: the packets of steps that carry none, on their scored
        #: routes (:mod:`covcomm.loop.traffic`).
        self.traffic = ScoredTraffic(scenario) if scenario.traffic.enabled else None

    @classmethod
    def from_scenario(cls, scenario: Scenario, world: str | None = None) -> Simulation:
        """The scenario's loop in a registered world, with the scenario's controller (its key
        ``controller``, built through :func:`covcomm.teams.build_controller`; the default
        ``paper`` is :class:`~covcomm.loop.PaperController` — or, when the scenario's messages
        are imperfect, robots fail or packets are simulated
        (:func:`covcomm.scenario.comms.comms_active`), the message-passing
        :class:`~covcomm.comms.MessageController`).

        Checks first that the start admits routes with every c_i ≥ 0 (the paper's assumption).
        The world is wrapped for the scenario's imperfections (localisation noise, delayed
        commands: :func:`covcomm.sim.perturbed_world`).

        Raises
        ------
        ScenarioError
            An unknown ``controller``, an infeasible start, or a scenario the world cannot
            run (e.g. α above what its wheels reach).
        ValueError
            Unknown ``world`` (default: the scenario's ``world``, else mujoco).
        """
        from covcomm.scenario import check_feasible_start
        from covcomm.teams import build_controller, controller_class

        world = world or scenario.world or "mujoco"
        controller_class(scenario.controller)  # an unknown controller before anything is built
        check_feasible_start(scenario)
        w = perturbed_world(scenario, world)
        return cls(scenario, w, build_controller(scenario, w), world_name=world)

    # ------------------------------------------------------------------ state

    @property
    def k(self) -> int:
        """Control steps since the last reset."""
        return self._k

    @property
    def t_s(self) -> float:
        """t_k = k Δt, s."""
        return self._k * self.control_period_s

    @property
    def phi_mass(self) -> float:
        """∫_A φ, the upper bound of H (computed once)."""
        if self._phi_mass is None:
            self._phi_mass = phi_mass(self.scenario.arena(), self.scenario.density())
        return self._phi_mass

    def steps_for(self, duration_s: float) -> int:
        """Control steps in ``duration_s`` seconds (rounded)."""
        return int(round(float(duration_s) / self.control_period_s))

    def reset(self) -> np.ndarray:
        """Put the robots at the scenario's start, at rest, and forget every agent's state.

        Returns
        -------
        (N, 2) array, m
            The controlled points.
        """
        s = self.scenario
        self.world.reset(s.initial_positions(), s.initial_headings())
        self.controller.reset(self.n_robots)
        if self.traffic is not None:
            self.traffic.reset(self.n_robots)
        self._k = 0
        self._previous = None
        self._start = self.world.snapshot()
        self._ready = True
        return self.world.positions()

    # ------------------------------------------------------------------ stepping

    def step(
        self, velocities: np.ndarray | None = None, *, account: ControlStep | None = None
    ) -> StepRecord:
        """One control step.

        Parameters
        ----------
        velocities : (N, 2) array, m/s, optional
            None: the controller plans the step. Otherwise the caller's command, sent to the
            world as it is (no clipping; in the kinematic world the points move by exactly
            ``velocities Δt``).
        account : ControlStep, optional
            With ``velocities``: the testbed's own account of that command (the environments
            pass their agents' perception, computed by :meth:`Network.perceive`), recorded as
            the step's ``control`` and ``scored``. Without it the step is scored by the
            :class:`~covcomm.loop.score.Referee`.

        Returns
        -------
        StepRecord
        """
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        clock = time.perf_counter
        t_step = clock()
        dt = self.control_period_s
        timings: dict[str, float] = {}
        x = self.world.positions()
        out: ControlStep | None = None
        if velocities is None:
            planned = self.controller.plan(x, previous=self._previous, timings=timings)
            if isinstance(planned, ControlStep):
                out = planned
                u = out.plan.steps / dt
                targets = out.targets
            else:  # bare steps δ, m
                u = self._checked(planned, what="the controller's steps") / dt
                targets = x + u * dt
            trusted = out is not None and self._self_scored
        else:
            u = self._checked(velocities)
            targets = x + u * dt
            out, trusted = account, account is not None
        t_world = clock()
        report = self.world.advance(u, dt)
        timings["world"] = clock() - t_world
        if trusted:
            scored = out
            outside = self._outside_safe(x, out.safe)
        else:
            t_score = clock()
            truth = self._start.positions
            scored = self.referee.score(truth, u * dt, targets, planned=out)
            outside = self._outside_safe(truth, scored.safe)
            timings["score"] = clock() - t_score
        k = self._k
        if self.traffic is not None and not carries_traffic(scored):
            t_traffic = clock()
            scored = self.traffic.advance(k * dt, scored)
            timings["traffic"] = clock() - t_traffic
        record = StepRecord(
            k=k,
            t_s=k * dt,
            positions=x,
            velocities=u,
            targets=targets,
            control=out,
            scored=scored,
            start=self._start,
            world=report,
            tracking_error=row_norms(report.positions - targets),
            outside_safe=outside,
            clock_s=t_step,
            timings=timings,
        )
        self._k = k + 1
        self._previous = report
        self._start = report.end()
        return record

    def _outside_safe(self, seen: np.ndarray, safe: SafeCells) -> np.ndarray:
        """Robots truly outside their safe cell F_i or inside an AP keep-out at t_k, (N,) bool.

        Measured on the true positions: when the controller saw them perturbed, against the
        safe cells of the true positions (one more partition), else against its own cells.
        """
        x = self._start.positions
        if x is not seen and not np.array_equal(x, seen):
            s = self.scenario
            safe = safe_cells(voronoi(x, s.arena()), s.arena(), s.motion.safety_margin_m)
        outside = safe.slack(x) < -_OUTSIDE_TOL_M
        if self._ap.size:
            self._mark_near_aps(x, outside)
        return outside

    def _mark_near_aps(self, x: np.ndarray, outside: np.ndarray) -> None:
        """Set ``outside[i]`` for the robots inside an AP keep-out (small teams: the whole
        (N, K) table; large ones: the candidate pairs of k-d trees, the same arithmetic)."""
        limit = self._keepout - _OUTSIDE_TOL_M
        ap = self._ap
        if x.shape[0] * ap.shape[0] <= _DENSE_AP_MAX or not np.isfinite(x).all():
            outside |= (row_norms(x[:, None] - ap[None]) < limit).any(1)
            return
        if self._ap_tree is None:
            self._ap_tree = proximity.tree(ap)
        i, k = proximity.pairs_within(x, ap, self._keepout, tree_b=self._ap_tree)
        outside[i[row_norms(x[i] - ap[k]) < limit]] = True

    def _checked(self, velocities: np.ndarray, what: str = "velocities") -> np.ndarray:
        u = real_array(velocities, what)
        if u.shape != (self.n_robots, 2):
            raise ValueError(f"{what} must be ({self.n_robots}, 2), got shape {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError(f"{what} must be finite")
        return u

    def run(
        self,
        steps: int,
        sinks: Iterable[Sink] = (),
        stop: StopCondition | None = None,
    ) -> RunOutcome:
        """Run up to ``steps`` controller steps through ``sinks``.

        Resets first if the simulation was never reset; otherwise goes on from where it is.
        Every sink is started, sees every step, and is finished however the run ends: a
        KeyboardInterrupt ends it as ``interrupted`` (returned; one during a sink's ``finish``
        too, and the other sinks are still finished); any other exception, in a step or in a
        sink, ends it as ``failed`` and is raised again once the sinks are finished (the outcome
        is kept in :attr:`last_outcome`).

        Parameters
        ----------
        steps : int
            ≥ 0.
        sinks : iterable of Sink
            Called in order; each sink's ``on_step`` time is added to the record's timings
            under its name before the next sink is called.
        stop : callable, optional
            ``stop(record) -> bool`` after the sinks; True ends the run as ``stopped``.
        """
        if isinstance(steps, bool) or not isinstance(steps, numbers.Integral):
            raise TypeError(f"steps must be an integer number of steps, got {steps!r}")
        steps = int(steps)
        if steps < 0:
            raise ValueError(f"steps={steps} must be >= 0")
        sinks = tuple(sinks)
        clock = time.perf_counter
        started: list[Sink] = []
        status, last, done = RunStatus.COMPLETE, None, 0
        errors: list[BaseException] = []
        t0 = clock()
        try:
            if not self._ready:
                self.reset()
            for sink in sinks:
                sink.start(self)
                started.append(sink)
            for _ in range(steps):
                record = self.step()
                timings = record.timings
                for sink in sinks:
                    t_sink = clock()
                    sink.on_step(record)
                    timings[sink.name] = clock() - t_sink
                last, done = record, done + 1
                if stop is not None and stop(record):
                    status = RunStatus.STOPPED
                    break
        except KeyboardInterrupt:
            status = RunStatus.INTERRUPTED
        except Exception as e:  # finished below, raised again after the sinks
            status = RunStatus.FAILED
            errors.append(e)
        wall = clock() - t0
        summary: dict[str, Any] = {}
        for sink in started:  # every sink is finished, whatever happens to the others
            try:
                _merge(summary, sink.finish(self, status), sink.name)
            except KeyboardInterrupt:
                if status is not RunStatus.FAILED:
                    status = RunStatus.INTERRUPTED
            except Exception as e:
                status = RunStatus.FAILED
                errors.append(e)
        error = errors[0] if errors else None
        outcome = RunOutcome(
            status=status,
            steps=done,
            wall_time_s=wall,
            summary=summary,
            last=last,
            error=error,
            errors=tuple(errors),
        )
        self.last_outcome = outcome
        if error is not None:
            raise error
        return outcome


def _merge(into: dict[str, Any], fragment: dict[str, Any], source: str) -> None:
    """Merge ``fragment`` into ``into``, nested dicts key by key; a leaf written twice is an
    error naming the key and the sink."""
    for key, value in fragment.items():
        if key in into and isinstance(into[key], dict) and isinstance(value, dict):
            _merge(into[key], value, source)
        elif key in into:
            raise ValueError(f"sink {source!r} writes summary key {key!r}, already written")
        else:
            into[key] = value
