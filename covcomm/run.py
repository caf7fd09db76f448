"""The run loop: scenario → world + network → run directory.

`run_scenario` closes Algorithm 1 (`covcomm.network.Network`) around a world
(`covcomm.sim.kinematic.KinematicWorld` or the MuJoCo world) and writes the run directory:
``scenario.toml`` (resolved), ``timeseries.npz``, ``summary.json``, ``trace.rrd`` and
``figures/*.png``. Per-step series go to disk incrementally (`covcomm.record.Recorder`), the
summary is accumulated on the fly, so memory stays flat on long runs. Ctrl-C or SIGTERM stop the
loop at the next step boundary and still leave every file, with ``"incomplete": true``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from covcomm.motion import MotionOptions, MotionStatus
from covcomm.network import ControlStep, Network
from covcomm.routing import DualRouter, dense
from covcomm.scenario import Scenario, check_feasible_start, dump_toml

__all__ = [
    "RunResult",
    "RunStats",
    "build_network",
    "build_world",
    "run_scenario",
    "summary_table",
]

WORLDS = ("kinematic", "mujoco")
#: Above this many robots ``routing_final`` is written sparse (``routing_final_src``,
#: ``routing_final_dst``, ``routing_final_T``: the links with R > 0) instead of N × (N+K).
DENSE_ROUTING_MAX = 200
#: Timing samples kept per phase for the medians (a ring buffer: bounded memory).
_TIMING_WINDOW = 20_000
#: Motion statuses as plain ints (enum attribute access is slow in the per-step loop).
_MOVED, _INFEASIBLE, _FAILED, _RECOVERY = (
    int(MotionStatus.MOVED),
    int(MotionStatus.INFEASIBLE),
    int(MotionStatus.FAILED),
    int(MotionStatus.RECOVERY),
)
_N_STATUS = max(int(v) for v in MotionStatus) + 1


@dataclass(frozen=True)
class RunResult:
    """Where a run wrote its outputs, and its summary."""

    out_dir: Path
    summary: dict[str, Any]

    @property
    def incomplete(self) -> bool:
        return bool(self.summary.get("incomplete"))


def build_network(scenario: Scenario) -> Network:
    """The controller of a scenario."""
    m = scenario.motion
    return Network(
        arena=scenario.arena(),
        density=scenario.density(),
        sensing=scenario.sensing(),
        channel=scenario.channel(),
        access_points=scenario.access_points(),
        router=DualRouter(
            weight=scenario.routing.weight,
            rule=scenario.routing.step_rule,
            step_size=scenario.routing.step_size,
            iterations=scenario.routing.iterations_per_step,
            margin=scenario.routing.margin,
        ),
        motion=MotionOptions(
            trust_region_m=m.trust_region_m,
            safety_margin_m=m.safety_margin_m,
            ap_keepout_m=m.ap_keepout_m,
            protect_neighbours=m.protect_neighbours,
            recovery=m.recovery,
        ),
        hessian_min=m.hessian_min,
        hessian_max=m.hessian_max,
        resume_threshold=m.resume_threshold,
    )


def build_world(scenario: Scenario, kind: str):  # noqa: ANN201 - World protocol
    """A world of ``kind`` ("kinematic" or "mujoco") for the scenario, not yet reset."""
    if kind == "kinematic":
        from covcomm.sim.kinematic import KinematicWorld

        return KinematicWorld(
            scenario.arena(),
            scenario.access_points(),
            ap_radius_m=scenario.access_points.radius_m,
            body_radius_m=scenario.robot.body_radius_m,
        )
    if kind == "mujoco":
        from covcomm.sim.mujoco_world import MujocoWorld

        return MujocoWorld.from_scenario(scenario)
    raise ValueError(f"world={kind!r} must be one of {list(WORLDS)}")


class RunStats:
    """Summary statistics accumulated step by step (nothing grows with the run length)."""

    def __init__(self, n: int, dt: float, phi_mass: float) -> None:
        self.n, self.dt, self.phi_mass = n, dt, phi_mass
        self.steps = 0
        self.coverage_initial = math.nan
        self.coverage_final = math.nan
        self.coverage_prev = math.nan
        self.min_coverage_increment = math.inf
        self.min_coverage_increment_feasible = math.inf
        self.min_constraint = math.inf
        self.first_feasible_step: int | None = None
        self.max_violation = 0.0
        self.max_violation_after = 0.0
        self.violation_robot_steps = 0
        self.stationary = np.zeros(n, dtype=np.int64)
        self.switches = np.zeros(n, dtype=np.int64)
        self.prev_moving: np.ndarray | None = None
        self.qp_infeasible = 0
        self.qp_failures = 0
        self.recoveries = 0
        self.stuck_run = np.zeros(n, dtype=np.int64)
        self.max_stuck_steps = np.zeros(n, dtype=np.int64)
        self.outside_steps = np.zeros(n, dtype=np.int64)
        self.max_step = 0.0
        self.max_tracking = 0.0
        self.min_point_separation = math.inf
        self.min_body_gap = math.inf
        self.converged_step: int | None = None
        # Per phase, a ring buffer of the last _TIMING_WINDOW samples, s, written in full at
        # creation (its pages are resident from the start: memory does not creep up).
        self._timing: dict[str, np.ndarray] = {}
        self._timing_count: dict[str, int] = {}

    def add(self, out: ControlStep, tracking: float, outside: np.ndarray, report: Any) -> None:
        k = self.steps
        h = out.coverage.coverage
        c = out.routing.c
        if k == 0:
            self.coverage_initial = h
        else:
            inc = h - self.coverage_prev
            self.min_coverage_increment = min(self.min_coverage_increment, inc)
            if self._feasible_prev:
                self.min_coverage_increment_feasible = min(
                    self.min_coverage_increment_feasible, inc
                )
        self.coverage_prev = self.coverage_final = h
        c_min = float(c.min())  # NaN if any c_i is NaN; then "all feasible" is false
        feasible = c_min >= 0.0
        self._feasible_prev = feasible
        self.min_constraint = min(self.min_constraint, c_min)
        viol = max(0.0, -c_min)
        self.max_violation = max(self.max_violation, viol)
        if self.first_feasible_step is None and feasible:
            self.first_feasible_step = k
        if self.first_feasible_step is not None:
            self.max_violation_after = max(self.max_violation_after, viol)
        if not c_min >= 0.0:  # some c_i < 0 (or NaN)
            self.violation_robot_steps += int(np.count_nonzero(c < 0))
        moving = out.plan.moving
        self.stationary += ~moving
        if self.prev_moving is not None:
            self.switches += moving != self.prev_moving
        self.prev_moving = moving
        status = out.plan.status
        counts = np.bincount(status, minlength=_N_STATUS)
        self.qp_infeasible += int(counts[_INFEASIBLE])
        self.qp_failures += int(counts[_FAILED])
        self.recoveries += int(counts[_RECOVERY])
        if counts[_INFEASIBLE] or counts[_FAILED]:
            stuck = (status == _INFEASIBLE) | (status == _FAILED)
            self.stuck_run = np.where(stuck, self.stuck_run + 1, 0)
            np.maximum(self.max_stuck_steps, self.stuck_run, out=self.max_stuck_steps)
        else:  # nobody stuck: every run ends (the maxima stand)
            self.stuck_run[:] = 0
        self.outside_steps += outside
        steps = out.plan.steps
        # max ‖δ_i‖ as sqrt of the largest squared norm: the same number (sqrt is monotone).
        self.max_step = max(
            self.max_step, float(np.sqrt(np.einsum("ij,ij->i", steps, steps).max()))
        )
        self.max_tracking = max(self.max_tracking, tracking)
        self.min_point_separation = min(self.min_point_separation, report.min_point_separation_m)
        self.min_body_gap = min(self.min_body_gap, report.min_body_gap_m)
        self.steps += 1

    def time(self, phase: str, seconds: float) -> None:
        buf = self._timing.get(phase)
        if buf is None:
            buf = self._timing[phase] = np.full(_TIMING_WINDOW, np.nan)
            self._timing_count[phase] = 0
        k = self._timing_count[phase]
        buf[k % _TIMING_WINDOW] = seconds
        self._timing_count[phase] = k + 1

    @property
    def timings(self) -> dict[str, np.ndarray]:
        """The last (up to ``_TIMING_WINDOW``) samples of every phase, s, in no order."""
        return {
            name: buf[: min(self._timing_count[name], _TIMING_WINDOW)]
            for name, buf in self._timing.items()
        }


def _provenance() -> dict[str, Any]:
    import importlib.metadata as md

    versions = {}
    for pkg in ("covcomm", "numpy", "scipy", "shapely", "piqp", "qpsolvers", "mujoco", "rerun-sdk"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "versions": versions,
        "git_revision": _git_revision(),
        "python": platform.python_version(),
    }


def _git_revision() -> str | None:
    """HEAD of the checkout this package runs from; None for an installed copy (even one
    whose environment happens to sit inside some other git repository)."""
    package_root = Path(__file__).resolve().parent.parent

    def git(*args: str) -> str | None:
        try:
            out = subprocess.run(
                ["git", *args],
                cwd=package_root,
                capture_output=True,
                text=True,
                timeout=5,
                check=False,
            )
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout.strip() or None if out.returncode == 0 else None

    top = git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != package_root:
        return None
    return git("rev-parse", "HEAD")


class _Progress:
    """A one-line progress bar on stderr."""

    def __init__(self, enabled: bool, total_s: float) -> None:
        self.enabled, self.total, self._last = enabled, total_s, 0.0
        self._start = time.perf_counter()

    def update(self, t: float, ratio: float, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < 0.2:
            return
        self._last = now
        frac = min(1.0, t / self.total) if self.total > 0 else 1.0
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        rate = t / max(now - self._start, 1e-9)
        sys.stderr.write(
            f"\r[{bar}] {100 * frac:5.1f}%  t={t:7.2f}/{self.total:.0f} s  "
            f"H/∫φ={ratio:.4f}  {rate:5.2f}× real time"
        )
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _density_image(scenario: Scenario, size: int = 200) -> tuple[np.ndarray, tuple]:
    xmin, ymin, xmax, ymax = scenario.arena().bounds
    gx = np.linspace(xmin, xmax, size)
    gy = np.linspace(ymin, ymax, size)
    q = np.stack(np.meshgrid(gx, gy), axis=-1)
    return scenario.density()(q), (xmin, ymin, xmax, ymax)


def _phi_mass(scenario: Scenario) -> float:
    """∫_A φ exactly: the coverage of one robot with a flat sensor (width → ∞)."""
    from covcomm.coverage import evaluate
    from covcomm.density import Sensing
    from covcomm.geometry import voronoi

    arena = scenario.arena()
    one = voronoi(arena.centroid[None, :], arena)
    return evaluate(one, scenario.density(), Sensing(width_m=1e7)).coverage


class _Stop(Exception):
    """Raised by the SIGTERM handler to end the loop at a step boundary."""


def run_scenario(
    scenario: Scenario,
    *,
    world: str = "mujoco",
    out_dir: Path,
    progress: bool = False,
    duration_s: float | None = None,
    figures: bool = True,
    on_step: Callable[[int, ControlStep], None] | None = None,
) -> RunResult:
    """Run a scenario and write its run directory.

    Parameters
    ----------
    scenario : Scenario
        Validated; its start is checked for routing feasibility before anything is written.
    world : "kinematic" or "mujoco"
    out_dir : Path
        Created if missing (must be empty or absent; the CLI checks).
    progress : draw a progress bar on stderr
    duration_s : overrides ``scenario.run.duration_s``
    figures : write ``figures/*.png`` at the end
    on_step : called after every control step (tests, custom monitors)

    Returns
    -------
    RunResult
    """
    if world not in WORLDS:
        raise ValueError(f"world={world!r} must be one of {list(WORLDS)}")
    check_feasible_start(scenario)
    net = build_network(scenario)
    env = build_world(scenario, world)
    duration = scenario.run.duration_s if duration_s is None else float(duration_s)
    if not duration > 0:
        raise ValueError(f"duration_s={duration} must be positive")

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "scenario.toml").write_text(dump_toml(scenario))

    from covcomm.record import Recorder

    dt = scenario.motion.control_period_s
    n = scenario.n_robots
    x0 = scenario.initial_positions()
    env.reset(x0, scenario.initial_headings())
    phi_mass = _phi_mass(scenario)
    stats = RunStats(n, dt, phi_mass)
    recorder = Recorder(out_dir / "timeseries.npz")
    tracer = None
    if scenario.trace.enabled:
        from covcomm.trace import TraceWriter

        image, extent = _density_image(scenario)
        tracer = TraceWriter(
            out_dir / "trace.rrd",
            arena_vertices=scenario.arena.vertices,
            density_image=image,
            extent=extent,
            access_points=scenario.access_points(),
            ap_keepout_m=scenario.motion.ap_keepout_m,
            two_rho_m=2 * scenario.motion.safety_margin_m,
            alpha_mps=scenario.motion.speed_mps,
            phi_mass=phi_mass,
            n_robots=n,
            stride=1,  # the loop below already calls it every trace.stride-th step only
            world=world,
            chassis_radius_m=scenario.robot.body_radius_m,
            recording_name=scenario.name,
        )

    # Braking-aware margins: a robot moving at v needs v²/2a to stop (a from the motors'
    # torque limits, read from the compiled model); the kinematic world stops instantly.
    decel = getattr(env, "max_deceleration_mps2", None) if scenario.motion.braking_margin else None
    max_steps = int(round(duration / dt))
    window = max(1, int(round(scenario.run.convergence_window_s / dt)))
    history: deque[np.ndarray] = deque(maxlen=window + 1)  # positions over the window
    moved: deque[np.ndarray] = deque(maxlen=window)
    moved_count = np.zeros(n, dtype=np.int64)
    state = net.initial_state(n)
    bar = _Progress(progress, duration)
    incomplete = False
    last_out: ControlStep | None = None
    report = None
    previous_handler = None
    if threading_main():
        previous_handler = signal.signal(signal.SIGTERM, _raise_stop)
    clock = time.perf_counter
    loop_start = clock()
    phase: dict[str, float] = {}
    ap = scenario.access_points()
    keepout = scenario.motion.ap_keepout_m
    try:
        for k in range(max_steps):
            t_step = clock()
            x = env.positions()
            extra = None
            if decel is not None and report is not None:
                extra = report.point_speed**2 / (2.0 * decel)
            out = net.step(x, state, extra_margin_m=extra, timings=phase)
            state = out.state
            t_world = clock()
            report = env.advance(out.plan.steps / dt, dt)
            t_world = clock() - t_world
            tracking = _norms(report.positions - out.targets)
            outside = out.safe.slack(x) < -1e-9
            if ap.size:
                outside |= (_norms(x[:, None] - ap[None]) < keepout - 1e-9).any(1)
            stats.add(out, float(tracking.max()), outside, report)
            row = dict(
                t=k * dt,
                positions=x,
                targets=out.targets,
                moving=out.plan.moving,
                coverage=out.coverage.coverage,
                rates=out.coverage.rates,
                constraint=out.routing.c,
                multipliers=out.routing.lam,
                status=out.plan.status,
                tracking_error=tracking,
                outside_safe=outside,
                min_point_separation=report.min_point_separation_m,
                min_body_gap=report.min_body_gap_m,
                max_point_speed=report.max_point_speed,
            )
            if world == "mujoco":
                row.update(
                    headings=report.headings,
                    body_positions=report.body_positions,
                    point_speed=report.point_speed,
                    body_speed=report.body_speed,
                )
            recorder.append(**row)
            t_trace = clock()
            if tracer is not None and k % scenario.trace.stride == 0:
                tess = out.tessellation
                tracer.log_step(
                    k,
                    k * dt,
                    positions=x,
                    targets=out.targets,
                    voronoi_edges=(tess.positions, tess.edge_start, tess.cell_start),
                    safe_halfspaces=(out.safe.normal, out.safe.offset, out.safe.cell_start),
                    link_src=out.links.src,
                    link_dst=out.links.dst,
                    link_weight=out.routing.T * out.links.reliability,
                    coverage=out.coverage.coverage,
                    constraint=out.routing.c,
                    multipliers=out.routing.lam,
                    rates=out.coverage.rates,
                    moving=out.plan.moving,
                    point_speed=report.max_point_speed,
                    headings=report.headings if world == "mujoco" else None,
                    body_positions=report.body_positions if world == "mujoco" else None,
                    contacts=[c.as_trace_tuple() for c in report.contacts] or None,
                )
            t_trace = clock() - t_trace
            for name, sec in phase.items():
                stats.time(name, sec)
            stats.time("world", t_world)
            stats.time("trace", t_trace)
            stats.time("total", clock() - t_step)
            last_out = out
            if on_step is not None:
                on_step(k, out)
            bar.update((k + 1) * dt, out.coverage.coverage / phi_mass)
            if stats.converged_step is None and _converged(
                out, history, moved, moved_count, window, scenario.run.convergence_step_m
            ):
                stats.converged_step = k + 1 - window
                if scenario.run.stop_when_converged:
                    break
    except (KeyboardInterrupt, _Stop):
        incomplete = True
    finally:
        wall = clock() - loop_start
        bar.close()
        if previous_handler is not None:
            signal.signal(signal.SIGTERM, previous_handler)
        if tracer is not None:
            tracer.close()
        constants = {
            "access_points": ap,
            "phi_mass": np.array(phi_mass),
        }
        if last_out is not None:
            lk = last_out.links
            if n <= DENSE_ROUTING_MAX:
                constants["routing_final"] = dense(lk, last_out.routing.T)
            else:  # (N, N+K) would be mostly zeros: the links with R > 0, as COO triplets
                constants["routing_final_src"] = lk.src
                constants["routing_final_dst"] = lk.dst
                constants["routing_final_T"] = last_out.routing.T
        recorder.finalize(constants=constants)
        monitors = env.monitors if stats.steps else None
        summary = _summary(scenario, world, stats, monitors, wall, incomplete)
        summary["coverage"].update(_settling_times(out_dir / "timeseries.npz", dt))
        (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if figures and stats.steps:
        from covcomm.report import make_figures

        make_figures(out_dir)
    return RunResult(out_dir=out_dir, summary=summary)


def _converged(
    out: ControlStep,
    history: deque[np.ndarray],
    moved: deque[np.ndarray],
    moved_count: np.ndarray,
    window: int,
    tol_m: float,
) -> bool:
    """Converged: over the last ``window`` steps every robot's net displacement per step is
    below ``tol_m``, every robot is feasible now, and every robot was free to move (solved its
    QP) in at least half the window. Robots frozen by Algorithm 1 (c_i < 0) or by an
    infeasible QP do not count as converged; robots dithering around their optimum do."""
    x_next = out.targets
    free = out.plan.status == _MOVED
    if len(moved) == moved.maxlen:
        moved_count -= moved[0]
    moved.append(free)
    moved_count += free
    history.append(x_next)
    if len(history) <= window:
        return False
    net = _norms(history[-1] - history[0]) / window
    return bool(
        (net < tol_m).all() and (out.routing.c >= 0).all() and (2 * moved_count >= window).all()
    )


def _norms(d: np.ndarray) -> np.ndarray:
    """Euclidean norms of the rows of a (..., 2) array ``d``, which it overwrites: the same
    numbers as ``np.linalg.norm(d, axis=-1)`` (``sqrt(d₀² + d₁²)``) with fewer calls."""
    d *= d
    return np.sqrt(d[..., 0] + d[..., 1])


def _settling_times(path: Path, dt: float) -> dict[str, float | None]:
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


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _raise_stop(signum: int, frame: Any) -> None:  # noqa: ARG001
    raise _Stop()


def _median_ms(q: np.ndarray) -> float:
    return float(np.median(q) * 1e3) if q.size else math.nan


def _finite(v: float) -> float | None:
    return None if (v is None or not math.isfinite(v)) else float(v)


def _summary(
    scenario: Scenario,
    world: str,
    st: RunStats,
    mon: Any,
    wall: float,
    incomplete: bool,
) -> dict[str, Any]:
    dt = st.dt
    sim_time = st.steps * dt
    kinds = ("robot_robot", "robot_wall", "robot_ap")
    contacts = {k: 0 for k in kinds}
    onsets = {k: 0 for k in kinds}
    max_pen = {k: 0.0 for k in kinds}
    max_point_speed = max_body_speed = math.nan
    if mon is not None:
        for kind, count in mon.contact_events.items():
            contacts[str(kind)] = int(count)
        for kind, count in mon.contact_onsets.items():
            onsets[str(kind)] = int(count)
        for kind, pen in mon.max_penetration_m.items():
            max_pen[str(kind)] = float(pen)
        max_point_speed = float(np.max(mon.max_point_speed))
        max_body_speed = float(np.max(mon.max_body_speed))
    steps = max(st.steps, 1)
    return {
        "scenario": scenario.name,
        "world": world,
        "incomplete": incomplete,
        "steps": st.steps,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "converged": st.converged_step is not None,
        "convergence_time_s": None if st.converged_step is None else st.converged_step * dt,
        "coverage": {
            "initial": _finite(st.coverage_initial),
            "final": _finite(st.coverage_final),
            "phi_mass": st.phi_mass,
            "final_ratio": _finite(st.coverage_final / st.phi_mass),
            "min_increment": _finite(st.min_coverage_increment),
            "min_increment_while_feasible": _finite(st.min_coverage_increment_feasible),
        },
        "communication": {
            "min_constraint": _finite(st.min_constraint),
            "max_violation": st.max_violation,
            "max_violation_after_feasible": (
                None if st.first_feasible_step is None else st.max_violation_after
            ),
            "first_feasible_s": (
                None if st.first_feasible_step is None else st.first_feasible_step * dt
            ),
            "violation_time_fraction": st.violation_robot_steps / (steps * st.n),
        },
        "stationary_fraction": (st.stationary / steps).tolist(),
        "mean_stationary_fraction": float(np.mean(st.stationary / steps)),
        "chatter_switches_per_s": float(np.mean(st.switches) / max(sim_time, dt)),
        "safety": {
            "contacts": contacts,
            "contact_onsets": onsets,
            "max_penetration_m": max_pen,
            "min_point_separation_m": _finite(st.min_point_separation),
            "two_rho_m": 2 * scenario.motion.safety_margin_m,
            "min_body_gap_m": _finite(st.min_body_gap),
            "time_outside_safe_s": float(st.outside_steps.sum() * dt),
            "robots_outside_safe": int(np.count_nonzero(st.outside_steps)),
        },
        "speed": {
            "alpha_mps": scenario.motion.speed_mps,
            "max_point_speed_mps": _finite(max_point_speed),
            "max_body_speed_mps": _finite(max_body_speed),
            "max_step_m": st.max_step,
            "trust_region_m": scenario.motion.trust_region_m,
        },
        "tracking": {"max_error_m": st.max_tracking},
        "solver": {
            "qp_failures": st.qp_failures,
            "qp_infeasible": st.qp_infeasible,
            "recovery_steps": st.recoveries,
            "max_stuck_s": float(st.max_stuck_steps.max() * dt),
            "robots_stuck_over_0p5s": int(np.count_nonzero(st.max_stuck_steps * dt > 0.5)),
        },
        "timing_ms_per_step": {name: _median_ms(q) for name, q in st.timings.items()},
        # Means add up (per step, total = the named phases + the loop's own work); medians
        # do not.
        "timing_ms_mean_per_step": {
            name: float(np.mean(q) * 1e3) if q.size else math.nan for name, q in st.timings.items()
        },
        "provenance": _provenance(),
        "pid": os.getpid(),
    }


def summary_table(summary: dict[str, Any]) -> str:
    """A short human-readable table of a run's summary."""

    def fmt(v: Any, spec: str = ".4g") -> str:
        return "—" if v is None else format(v, spec)

    cov, com, saf = summary["coverage"], summary["communication"], summary["safety"]
    spd, sol = summary["speed"], summary["solver"]
    c = saf["contacts"]
    rows = [
        (
            "scenario / world",
            f"{summary['scenario']} / {summary['world']}"
            + ("  (INCOMPLETE)" if summary.get("incomplete") else ""),
        ),
        (
            "simulated / wall",
            f"{summary['sim_time_s']:.2f} s / {summary['wall_time_s']:.2f} s"
            f"  ({fmt(summary.get('real_time_factor'), '.1f')}× real time)",
        ),
        ("converged at", fmt(summary["convergence_time_s"], ".2f") + " s"),
        (
            "H final / ∫φ",
            f"{fmt(cov['final'])} / {cov['phi_mass']:.4g} = {fmt(cov['final_ratio'], '.4f')}",
        ),
        (
            "max violation",
            f"{com['max_violation']:.3g} (after first feasible "
            f"{fmt(com['max_violation_after_feasible'], '.3g')})",
        ),
        ("stationary (mean)", f"{summary['mean_stationary_fraction']:.3f}"),
        (
            "contacts r-r / r-wall / r-AP",
            f"{c['robot_robot']} / {c['robot_wall']} / {c['robot_ap']}",
        ),
        ("min separation / 2ρ", f"{fmt(saf['min_point_separation_m'])} / {saf['two_rho_m']:.3g} m"),
        ("max point speed / α", f"{fmt(spd['max_point_speed_mps'])} / {spd['alpha_mps']:.3g} m/s"),
        ("QP infeasible / failed", f"{sol['qp_infeasible']} / {sol['qp_failures']}"),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
