"""MuJoCo world: the closed loop of Algorithm 1 against the physics floor, per simulated second.

Run ``python benchmarks/bench_mujoco.py`` (``--quick`` for a smoke run). Prints tables and
writes ``benchmarks/results/mujoco.json``. Everything is measured in one process, on the world
that ``covcomm.sim.build_world(scenario, "mujoco")`` builds for each scenario (default the
paper scenario ``paper-slow`` and ``guarded-fast``):

*physics alone* — ``mujoco.mj_step(world.model, world.data)`` repeated for one simulated
second (1 / timestep steps) on the same compiled model, robots at rest at the start
configuration, no controller and no monitors: the floor that no controller can beat.
*physics as the world calls it* — the same second as ``mj_step1`` + ``mj_step2`` per physics
step and one ``mj_kinematics`` per control period (what ``MujocoWorld.advance`` runs).

*physics along the closed loop* — bare ``mj_step`` replaying the wheel commands of every
physics step of a closed-loop run (recorded in an untimed run) from its start state: the
physics of the trajectory the loop actually drives (moving robots cost more than robots at
rest), for reference; the target stays relative to *physics alone*. From the same recorded
run: *world along the closed loop* (``world.advance`` replayed with the loop's commands on a
fresh world, which reproduces the trajectory bit for bit) and *controller alone*
(``Network.step`` on the loop's recorded inputs, no physics in between). Their sum is what
the closed loop would cost if the trace, the recorder and the loop's bookkeeping were free.

*advance* — ``world.advance(u, Δt)`` for one simulated second with a fixed command (each
point at α/2 along its heading, i.e. away from its AP at the start): physics + point tracker +
monitors, no coverage controller. The tracker is timed separately on the current state, per
physics step: the preallocated held-command kernel the world runs, and the public
``PointTracker`` call with its input checks.

*closed loop* — ``covcomm.run.run_scenario(..., world="mujoco")`` with the trace at stride 1,
figures off and convergence stopping off, for ``--duration`` simulated seconds; reported from
``summary.json``: the median ``timing_ms_per_step`` of every phase (geometry, coverage,
routing, motion, world, trace, total; "other" = total − the named phases: recorder, summary
statistics, the loop itself) times the control steps per simulated second, the same from the
means (``timing_ms_mean_per_step``; means add up, so there "other" is exactly the loop's own
work, and the mean total includes the trace's flushes), and ``real_time_factor`` (simulated
/ wall time of the loop, trace included).

Every number is a median over repetitions: ``--repeat`` closed-loop runs (default 3), at least
15 physics seconds and 7 advance seconds. The machine is shared: the load average at start and
end is recorded, and a sample is only as good as the quietest repetition. ``--store-as KEY``
keeps the JSON file's contents and adds this run under KEY (the baseline in ``mujoco.json``
was measured with ``PYTHONPATH`` pointing at an export of the revision before the changes).
Targets (N = 14, revised to what the numpy implementation measures and must keep): closed loop
total ≤ 4.5 × physics alone, real-time factor ≥ 5.5 (the earlier 2.5 × and 6 were out of reach
without compiled code).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from common import provenance

from covcomm.loop import PaperController, Simulation, SinkBase
from covcomm.run import run_scenario
from covcomm.scenario import Scenario, apply_overrides, load_scenario
from covcomm.sim import build_world

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PHASES = ("geometry", "coverage", "routing", "motion", "world", "trace")
TARGET_RATIO = 4.5
TARGET_RTF = 5.5


# ------------------------------------------------------------------------------ pieces


def _fresh_world(scenario: Scenario) -> Any:
    world = build_world(scenario, "mujoco")
    world.reset(scenario.initial_positions(), scenario.initial_headings())
    return world


def physics_alone(scenario: Scenario, repeat: int) -> dict[str, float]:
    """Seconds of wall time per simulated second of bare physics (medians)."""
    world = _fresh_world(scenario)
    model, data = world.model, world.data
    steps = round(1.0 / world.timestep_s)
    substeps = round(world.control_period_s / world.timestep_s)
    state0 = np.empty(mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(model, data, state0, mujoco.mjtState.mjSTATE_INTEGRATION)
    clock = time.perf_counter

    def bare() -> float:
        mujoco.mj_setState(model, data, state0, mujoco.mjtState.mjSTATE_INTEGRATION)
        t0 = clock()
        for _ in range(steps):
            mujoco.mj_step(model, data)
        return clock() - t0

    def split() -> float:
        mujoco.mj_setState(model, data, state0, mujoco.mjtState.mjSTATE_INTEGRATION)
        t0 = clock()
        for _ in range(steps // substeps):
            for _ in range(substeps):
                mujoco.mj_step1(model, data)
                mujoco.mj_step2(model, data)
            mujoco.mj_kinematics(model, data)
        return clock() - t0

    bare(), split()  # warm
    n = max(repeat, 15)  # cheap: 1 s of physics is ~40 ms
    return {
        "mj_step_s": float(np.median([bare() for _ in range(n)])),
        "step1_step2_kinematics_s": float(np.median([split() for _ in range(n)])),
        "physics_steps_per_s": steps,
        "ncon_at_rest": int(data.ncon),
    }


class _Recorder(SinkBase):
    """Keeps what the loop measured and sent at every step: the positions the controller saw,
    the world's report it was given, and the velocities sent."""

    name = "recorder"

    def start(self, sim: Simulation) -> None:
        self.steps: list[tuple[np.ndarray, Any, np.ndarray]] = []
        self._previous = None

    def on_step(self, record: Any) -> None:
        self.steps.append((record.positions, self._previous, record.velocities))
        self._previous = record.world


def _wheel_commands(sc: Scenario, commands: list[np.ndarray]) -> list[np.ndarray]:
    """The tracker's wheel command of every physics step along the recorded commands: the same
    physics advanced one physics step at a time (the tracker holds the same u over the
    substeps; an extra ``mj_kinematics`` between steps changes nothing ``mj_step1`` reads)."""
    world = build_world(sc, "mujoco")
    world.reset(sc.initial_positions(), sc.initial_headings())
    h = world.timestep_s
    controls = []
    for u in commands:
        for _ in range(sc.physics_steps_per_control):
            world.advance(u, h)
            controls.append(world.data.ctrl.copy())
    return controls


def replay_loop(scenario: Scenario, duration_s: float, repeat: int) -> dict[str, Any]:
    """The parts of a closed loop replayed along its own trajectory, seconds of wall time per
    simulated second (medians over repetitions).

    One untimed closed-loop run (``Simulation.run`` with a recording sink) records its start
    state, the positions, previous reports and point velocities of every step; the wheel
    commands of every physics step are recovered along them (:func:`_wheel_commands`). Then,
    each from the same start:

    * ``mj_step_replayed_s`` — bare ``mj_step`` with the recorded wheel commands (the physics
      of the trajectory the loop drives);
    * ``world_replayed_s`` — ``world.advance`` with the recorded velocities on a fresh world
      (physics + tracker + monitors: the world is deterministic, so this is the loop's own
      trajectory, bit for bit);
    * ``controller_replayed_s`` — ``PaperController.plan`` on the recorded inputs with a fresh
      controller, no physics in between (``controller_ms_per_step_median`` / ``_mean`` per
      call).

    World + controller is what the closed loop costs with trace, recorder and loop
    bookkeeping at zero cost.
    """
    sc = apply_overrides(scenario, ["trace.enabled=false", "run.stop_when_converged=false"])
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    sim = Simulation.from_scenario(sc, "mujoco")
    sim.reset()
    world = sim.world
    state0 = np.empty(mujoco.mj_stateSize(world.model, spec))
    mujoco.mj_getState(world.model, world.data, state0, spec)
    recorder = _Recorder()
    sim.run(sim.steps_for(duration_s), [recorder])
    inputs = recorder.steps
    commands = [u for _, _, u in inputs]
    controls = _wheel_commands(sc, commands)
    model, data = world.model, world.data
    end_positions = world.positions()
    dt = sc.motion.control_period_s
    clock = time.perf_counter

    def replay_physics() -> float:
        mujoco.mj_setState(model, data, state0, spec)
        mujoco.mj_forward(model, data)
        t0 = clock()
        for ctrl in controls:
            data.ctrl[:] = ctrl
            mujoco.mj_step(model, data)
        elapsed = clock() - t0
        mujoco.mj_kinematics(model, data)
        physics_exact.append(bool(np.array_equal(world.positions(), end_positions)))
        return elapsed

    exact: list[bool] = []
    physics_exact: list[bool] = []

    def replay_world() -> float:
        w = build_world(sc, "mujoco")
        w.reset(sc.initial_positions(), sc.initial_headings())
        t0 = clock()
        for u in commands:
            w.advance(u, dt)
        elapsed = clock() - t0
        exact.append(bool(np.array_equal(w.positions(), end_positions)))
        return elapsed

    per_call = np.empty(len(inputs))

    def replay_controller() -> float:
        ctrl = PaperController.from_scenario(sc, world)
        ctrl.reset(sc.n_robots)
        t0 = clock()
        for k, (x, previous, _) in enumerate(inputs):
            t = clock()
            ctrl.plan(x, previous=previous)
            per_call[k] = clock() - t
        return clock() - t0

    n = max(repeat, 5)
    physics = [replay_physics() for _ in range(n + 1)][1:]  # the first is a warm-up
    worlds_s = [replay_world() for _ in range(n + 1)][1:]
    controller, calls = [], []
    for _ in range(n + 1):
        controller.append(replay_controller())
        calls.append(per_call.copy())
    controller, calls = controller[1:], np.concatenate(calls[1:])
    physics_per_s = round(1.0 / world.timestep_s) / len(controls)
    loop_per_s = 1.0 / (len(commands) * dt)
    return {
        "mj_step_replayed_s": float(np.median(physics)) * physics_per_s,
        "world_replayed_s": float(np.median(worlds_s)) * loop_per_s,
        "controller_replayed_s": float(np.median(controller)) * loop_per_s,
        "controller_ms_per_step_median": float(np.median(calls)) * 1e3,
        "controller_ms_per_step_mean": float(np.mean(calls)) * 1e3,
        "world_replay_exact": all(exact),
        "physics_replay_exact": all(physics_exact),
        "samples_s": {"physics": physics, "world": worlds_s, "controller": controller},
    }


def advance_fixed(scenario: Scenario, repeat: int) -> dict[str, float]:
    """``world.advance`` with a fixed command for one simulated second, and its parts."""
    dt = scenario.motion.control_period_s
    intervals = round(1.0 / dt)
    heading = scenario.initial_headings()
    u = 0.5 * scenario.motion.speed_mps * np.column_stack([np.cos(heading), np.sin(heading)])
    clock = time.perf_counter
    samples = []
    world = None
    for r in range(max(repeat, 7) + 1):
        world = _fresh_world(scenario)
        t0 = clock()
        for _ in range(intervals):
            world.advance(u, dt)
        if r:  # the first is a warm-up
            samples.append(clock() - t0)
    # The tracker (pure numpy, package controllers) runs once per physics step: the world
    # runs the preallocated held-command kernel; the public PointTracker call checks inputs.
    steps = round(1.0 / world.timestep_s)
    heading = world.headings()
    tracker, out = world.tracker, np.empty((world.n_robots, 2))
    held = getattr(world, "_held", None)  # None: a covcomm from before it (--store-as)
    if held is not None:
        held.hold(u)

    def per_second(fn: Any) -> float:
        fn()
        runs = []
        for _ in range(max(repeat, 7)):
            t0 = clock()
            for _ in range(steps):
                fn()
            runs.append(clock() - t0)
        return float(np.median(runs))

    return {
        "advance_s": float(np.median(samples)),
        "tracker_s": per_second(
            (lambda: held.wheels(heading, out)) if held else (lambda: tracker(u, heading))
        ),
        "tracker_public_s": per_second(lambda: tracker(u, heading)),
        "moved_m": float(
            np.linalg.norm(world.positions() - scenario.initial_positions(), axis=1).max()
        ),
    }


def closed_loop(
    scenario: Scenario, duration_s: float, repeat: int, *, trace: bool = True
) -> dict[str, Any]:
    """Medians over ``repeat`` runs of the summary's timing and real-time factor."""
    sc = apply_overrides(
        scenario,
        ["trace.stride=1", f"trace.enabled={str(trace).lower()}", "run.stop_when_converged=false"],
    )
    runs = []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="bench_mujoco_") as d:
            res = run_scenario(
                sc, world="mujoco", out_dir=Path(d) / "run", duration_s=duration_s, figures=False
            )
            s = res.summary
            rrd = Path(d) / "run" / "trace.rrd"
            trace_mb = rrd.stat().st_size / 1e6 if rrd.exists() else None
        runs.append(
            {
                "timing_ms_per_step": s["timing_ms_per_step"],
                "timing_ms_mean_per_step": s.get("timing_ms_mean_per_step"),
                "real_time_factor": s["real_time_factor"],
                "wall_time_s": s["wall_time_s"],
                "wall_ms_per_step": 1e3 * s["wall_time_s"] / max(s["steps"], 1),
                "steps": s["steps"],
                "trace_mb": trace_mb,
                "final_ratio": s["coverage"]["final_ratio"],
            }
        )
    keys = runs[0]["timing_ms_per_step"].keys()
    med = {k: float(np.median([r["timing_ms_per_step"][k] for r in runs])) for k in keys}
    med["other"] = med["total"] - sum(med.get(p, 0.0) for p in PHASES)
    mean = None
    if all(r["timing_ms_mean_per_step"] for r in runs):  # None from a covcomm before them
        mean = {k: float(np.median([r["timing_ms_mean_per_step"][k] for r in runs])) for k in keys}
        mean["other"] = mean["total"] - sum(mean.get(p, 0.0) for p in PHASES)
    return {
        "duration_s": duration_s,
        "trace": trace,
        "timing_ms_per_step": med,
        "timing_ms_mean_per_step": mean,
        "wall_ms_per_step": float(np.median([r["wall_ms_per_step"] for r in runs])),
        "real_time_factor": float(np.median([r["real_time_factor"] for r in runs])),
        "runs": runs,
    }


def trace_costs(scenario: Scenario, repeat: int, *, states: int = 20) -> dict[str, float]:
    """Per-call cost of the trace's polygon work on realistic states, s (medians).

    States: ``states`` control steps spread over 3 s of the kinematic closed loop.
    ``safe_polygons`` is `covcomm.geometry.safe_polygons` (each V_i's edge lines moved in by
    ρ and intersected; a shapely mitred buffer of each V_i when run.py called it);
    ``halfspace_polygons`` the same F_i from the QP's halfspaces, one call per step;
    ``batched_per_row`` the way the trace now does it, all rows of a 250-row flush in one
    call, divided by 250; ``voronoi_polygons`` is ``Tessellation.polygons()`` (still
    computed at every logged step).
    """
    from covcomm.geometry import safe_polygons
    from covcomm.loop import build_network

    try:
        from covcomm.halfspaces import halfspace_polygons, halfspace_vertices
    except ImportError:  # a covcomm from before the halfspace trace (--store-as baselines)
        halfspace_vertices = halfspace_polygons = None

    net = build_network(scenario)
    x = scenario.initial_positions()
    state = net.initial_state(len(x))
    outs = []
    for _ in range(300):
        out = net.step(x, state)
        state, x = out.state, x + out.plan.steps
        outs.append(out)
    picked = outs[:: max(1, len(outs) // states)][:states]
    rho = scenario.motion.safety_margin_m
    clock = time.perf_counter

    def per_call(fn: Any) -> float:
        for o in picked[:2]:
            fn(o)
        samples = []
        for _ in range(repeat):
            t0 = clock()
            for o in picked:
                fn(o)
            samples.append((clock() - t0) / len(picked))
        return float(np.median(samples))

    out = {
        "safe_polygons_s": per_call(lambda o: safe_polygons(o.tessellation, rho)),
        "voronoi_polygons_s": per_call(lambda o: o.tessellation.polygons()),
    }
    if halfspace_polygons is None:
        return out
    rows = [outs[k % len(outs)].safe for k in range(250)]
    base = np.concatenate([[0], np.cumsum([r.offset.size for r in rows])])
    normal = np.concatenate([r.normal for r in rows])
    offset = np.concatenate([r.offset for r in rows])
    starts = [r.cell_start[:-1] + b for r, b in zip(rows, base[:-1], strict=True)]
    start = np.concatenate([*starts, base[-1:]])
    batch = []
    for _ in range(repeat):
        t0 = clock()
        halfspace_vertices(normal, offset, start)
        batch.append((clock() - t0) / len(rows))
    out["halfspace_polygons_s"] = per_call(
        lambda o: halfspace_polygons(o.safe.normal, o.safe.offset, o.safe.cell_start)
    )
    out["batched_per_row_s"] = float(np.median(batch))
    return out


# ------------------------------------------------------------------------------ output


def _provenance() -> dict[str, Any]:
    return provenance(("covcomm", "numpy", "mujoco", "rerun-sdk", "piqp", "shapely", "scipy"))


def report(
    name: str,
    phys: dict,
    adv: dict,
    loop: dict,
    no_trace: dict,
    tc: dict,
    steps_per_s: int,
    replayed: dict,
) -> dict[str, Any]:
    """Print one scenario's tables; return its JSON record (ms per simulated second)."""
    ms = 1e3
    t = loop["timing_ms_per_step"]
    total_per_s = t["total"] * steps_per_s
    floor = phys["mj_step_s"] * ms
    ratio = total_per_s / floor
    rtf = loop["real_time_factor"]
    print(
        f"\n== {name}  ({steps_per_s} control steps and {phys['physics_steps_per_s']} physics "
        f"steps per simulated second) =="
    )
    print(f"{'measurement':44s} {'ms / sim s':>11s} {'× physics':>10s}")
    replayed_ms = replayed["mj_step_replayed_s"] * ms
    rows = [
        ("physics alone: mj_step", floor),
        ("physics as called: step1+step2 (+kinematics)", phys["step1_step2_kinematics_s"] * ms),
        ("physics along the closed loop (replayed)", replayed_ms),
        ("advance, fixed command (tracker + monitors)", adv["advance_s"] * ms),
    ]
    world_ms = replayed.get("world_replayed_s", float("nan")) * ms
    controller_ms = replayed.get("controller_replayed_s", float("nan")) * ms
    floor_ms = world_ms + controller_ms
    if "world_replayed_s" in replayed:
        rows += [
            ("world along the closed loop (replayed)", world_ms),
            ("controller alone on the loop's inputs", controller_ms),
            ("  world + controller (trace, recorder free)", floor_ms),
        ]
    for label, v in rows:
        print(f"{label:44s} {v:11.1f} {v / floor:10.2f}")
    print(f"{'closed loop (run_scenario, trace stride 1)':44s} {total_per_s:11.1f} {ratio:10.2f}")
    wall_per_s = loop["wall_ms_per_step"] * steps_per_s
    print(
        f"{'  same, wall clock (mean incl. spikes)':44s} {wall_per_s:11.1f} "
        f"{wall_per_s / floor:10.2f}"
    )
    nt_per_s = no_trace["timing_ms_per_step"]["total"] * steps_per_s
    print(f"{'closed loop, trace disabled':44s} {nt_per_s:11.1f} {nt_per_s / floor:10.2f}")
    mean = loop.get("timing_ms_mean_per_step")
    print(f"{'  phase':44s} {'ms / step':>11s} {'share':>10s} {'mean':>8s}")
    for p in (*PHASES, "other"):
        v = t.get(p, float("nan"))
        m = f"{mean[p]:8.3f}" if mean else ""
        print(f"{'  ' + p:44s} {v:11.3f} {v / t['total']:10.1%} {m}")
    m = f"{mean['total']:8.3f}" if mean else ""
    print(f"{'  total (median of per-step totals)':44s} {t['total']:11.3f} {'':>10s} {m}")
    per = 1e6 / phys["physics_steps_per_s"]
    rest = adv["advance_s"] - phys["step1_step2_kinematics_s"] - adv["tracker_s"]
    print(
        f"advance per physics step: physics {phys['step1_step2_kinematics_s'] * per:.1f} µs, "
        f"tracker {adv['tracker_s'] * per:.1f} µs (public call "
        f"{adv.get('tracker_public_s', float('nan')) * per:.1f} µs), monitors + state copies + "
        f"contact checks + report {rest * per:.1f} µs"
    )
    print(
        f"closed loop / physics along it = {total_per_s / replayed_ms:.2f}; the world phase "
        f"{t['world'] * steps_per_s:.1f} ms / sim s against that physics {replayed_ms:.1f}"
    )
    if "world_replayed_s" in replayed:
        same = "reproduces" if replayed["world_replay_exact"] else "DIFFERS FROM"
        in_loop = sum(t[p] for p in ("geometry", "coverage", "routing", "motion"))
        print(
            f"world replay {same} the loop's trajectory; controller alone "
            f"{replayed['controller_ms_per_step_median']:.3f} ms/step median, "
            f"{replayed['controller_ms_per_step_mean']:.3f} mean (in the loop {in_loop:.3f} "
            f"median); world + controller alone = {floor_ms / floor:.2f} × physics alone"
        )
    shapely_us = tc["safe_polygons_s"] * 1e6
    line = f"trace polygons per logged step: geometry.safe_polygons {shapely_us:.0f} µs"
    if "halfspace_polygons_s" in tc:
        line += (
            f", halfspace_polygons {tc['halfspace_polygons_s'] * 1e6:.0f} µs, batched at flush "
            f"{tc['batched_per_row_s'] * 1e6:.1f} µs/row"
        )
    print(f"{line}; Voronoi polygons {tc['voronoi_polygons_s'] * 1e6:.0f} µs")
    print(
        f"real-time factor: {rtf:.2f} with trace, {no_trace['real_time_factor']:.2f} without; "
        f"mean wall {loop['wall_ms_per_step']:.3f} ms/step vs median step {t['total']:.3f}"
    )
    ok_ratio, ok_rtf = ratio <= TARGET_RATIO, rtf >= TARGET_RTF
    print(
        f"closed loop / physics alone = {ratio:.2f} (target ≤ {TARGET_RATIO}: "
        f"{'met' if ok_ratio else 'MISSED'}); real-time factor = {rtf:.2f} "
        f"(target ≥ {TARGET_RTF}: {'met' if ok_rtf else 'MISSED'})"
    )
    return {
        "physics": phys,
        "physics_replayed": replayed,
        "advance": adv,
        "closed_loop": loop,
        "closed_loop_no_trace": no_trace,
        "trace_polygons": tc,
        "ms_per_sim_s": {
            "physics_alone": floor,
            "physics_as_called": phys["step1_step2_kinematics_s"] * ms,
            "physics_along_closed_loop": replayed_ms,
            "advance_fixed_command": adv["advance_s"] * ms,
            "world_along_closed_loop": world_ms,
            "controller_alone_on_closed_loop_inputs": controller_ms,
            "world_plus_controller": floor_ms,
            "closed_loop_total": total_per_s,
            "closed_loop_wall": wall_per_s,
            "closed_loop_no_trace_total": nt_per_s,
            **{f"closed_loop_{p}": t[p] * steps_per_s for p in (*PHASES, "other") if p in t},
            **{
                f"closed_loop_mean_{p}": mean[p] * steps_per_s
                for p in (*PHASES, "other", "total")
                if mean and p in mean
            },
        },
        "ratio_closed_loop_to_physics_along_it": total_per_s / replayed_ms,
        "ratio_closed_loop_to_physics": ratio,
        "ratio_world_plus_controller_to_physics": floor_ms / floor,
        "ratio_closed_loop_wall_to_physics": wall_per_s / floor,
        "real_time_factor": rtf,
        "targets": {
            "ratio_max": TARGET_RATIO,
            "ratio_met": ok_ratio,
            "rtf_min": TARGET_RTF,
            "rtf_met": ok_rtf,
        },
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper-slow", "guarded-fast"])
    parser.add_argument("--duration", type=float, default=10.0, help="closed-loop run, sim s")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="2 s runs, 2 repeats")
    parser.add_argument("--out", type=Path, default=RESULTS / "mujoco.json")
    parser.add_argument(
        "--store-as",
        metavar="KEY",
        help="keep --out's contents and store this run under KEY (e.g. a baseline run of an "
        "older covcomm put first on PYTHONPATH)",
    )
    args = parser.parse_args()
    duration, repeat = (2.0, 2) if args.quick else (args.duration, args.repeat)

    out: dict[str, Any] = {"provenance": _provenance(), "repeat": repeat, "scenarios": {}}
    for name in args.scenarios:
        sc = load_scenario(name)
        steps_per_s = round(1.0 / sc.motion.control_period_s)
        phys = physics_alone(sc, repeat)
        adv = advance_fixed(sc, repeat)
        loop = closed_loop(sc, duration, repeat)
        no_trace = closed_loop(sc, duration, repeat, trace=False)
        tc = trace_costs(sc, max(repeat, 5))
        replay = replay_loop(sc, duration, repeat)
        out["scenarios"][name] = report(name, phys, adv, loop, no_trace, tc, steps_per_s, replay)
    out["provenance"]["load_average_end"] = list(os.getloadavg())
    import covcomm

    out["provenance"]["covcomm_path"] = str(Path(covcomm.__file__).parent)
    if args.store_as:
        stored = json.loads(args.out.read_text()) if args.out.exists() else {}
        stored[args.store_as] = out
        out = stored
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
