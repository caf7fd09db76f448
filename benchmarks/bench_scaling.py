"""The closed loop against team size on the scaled paper family: per control step, per phase,
start-up and finish, in the kinematic world and in MuJoCo.

Run ``python benchmarks/bench_scaling.py --world mujoco`` (or ``--world kinematic``;
``--quick`` for a smoke run: the two smallest of the sizes up to N = 100, 0.1 s, no
figures). Writes ``benchmarks/results/scaling_<world>.json`` (``--out FILE.json`` elsewhere).
``--tracker-periods 1 2 5``: the MuJoCo world's ``advance`` with the point tracker every 1, 2, 5
physics steps, interleaved on the same states (``benchmarks/results/scaling_tracker.json``).
``--controller`` keeps the earlier benchmark: `Network.step` alone on recorded kinematic
states, N = 14 … 1000, and its growth exponent (``benchmarks/results/scaling.json``).

Family (`common.scaled_scenario`, base ``guarded-slow``, ``--base`` another built-in): arena side
2·sqrt(N/14) m, ceil(N/7) APs on a grid (N = 14: the paper's two APs, i.e. the built-in
scenario itself), the paper density stretched with the arena, the paper's l, u, σ, ρ, robots
started on 7-robot rings of radius 0.2 m around the APs.

Every N runs in a fresh process (``--child``), so that imports, start-up and peak memory are
those of a real run. The child calls ``covcomm.run.run_scenario`` exactly as ``covcomm run``
does (trace at ``--trace-stride``, figures on, convergence stop off) and times it from the
outside: imports (``covcomm.cli``), the start check (`check_feasible_start`), the world's
construction (MuJoCo: model compile and settle), the rest of the set-up (run directory,
``scenario.toml``, every sink's ``start``: the trace's density image and rerun), the loop, the
sinks' ``finish`` (``timeseries.npz``, ``trace.rrd``), the figures and the summary. Inside the
loop a probe sink (after every output sink) keeps each step's timings; the step's wall time is
from its start to the next step's start (so the timing sink, the stop condition and the loop
itself are in it) minus the probe's own time. The controller's step is
`PaperController.plan` (geometry, coverage, routing, motion and the network's own work);
everything else in the step — the world, the sinks, the loop's bookkeeping — is "not the
controller", reported as a ratio to the controller in the same run, with the trace counted
only on the steps it does not log ("off-stride") and, separately, in full.

MuJoCo only, *bare physics on the same states*: the probe saves the MuJoCo state (integration
state, wheel commands included) after every ``--sample``-th interval; after the run, from each
saved state, the interval's physics steps are timed as bare ``mj_step`` calls (no tracker, no
copies, no monitors), and as the world steps them (``mj_step1`` + ``mj_step2`` per physics step,
one ``mj_kinematics``). Every loop phase is also given as a ratio to that bare physics.

Start-up and finish are everything outside the loop: imports, the start check, the world, the
rest of the set-up, the sinks' finish, figures, summary (the interpreter's own start is given
apart: ``process_s`` is the child's wall time as the parent saw it).

``--compare DIR`` runs every N also with the covcomm package found in DIR (an export of another
revision, put first on ``PYTHONPATH``), interleaved with this one, ``--repeat`` times each, and
reports both (medians over repeats).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

_T0 = time.perf_counter()  # before any heavy import: the child's imports are timed from here

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from ensembles import cpu_model  # noqa: E402  (light: platform, re, pathlib)

SIZES = {
    "kinematic": (14, 50, 100, 200, 400, 1000, 2000, 5000, 10000),
    "mujoco": (14, 50, 100, 200, 400),
}
#: Simulated seconds per run, by team size (the largest teams run fewer steps).
DURATIONS = ((400, 2.0), (2000, 1.0), (5000, 0.4), (10**9, 0.2))
#: Growth exponents are fitted over these team sizes (the kinematic world).
FIT = (1000, 10000)
TARGETS = {
    "startup_finish_s_at_100": "<= 1.5 s + 0.1 x loop wall time",
    "not_controller_ratio_n14": 0.3,
    "not_controller_ratio_n_ge_1000": 0.15,
    "step_s_n10000": 1.0,
    "peak_rss_mb_n10000": 4096,
    "exponent_1000_10000": 1.1,
    "mujoco_loop_over_physics_n100": 1.5,
    "mujoco_loop_over_physics_n400": 1.3,
}


def default_duration(n: int) -> float:
    return next(d for limit, d in DURATIONS if n <= limit)


# ----------------------------------------------------------------------------- the child


def child(args: argparse.Namespace) -> dict[str, Any]:
    """One run of N robots in this process; returns the measurements (module docstring)."""
    import resource
    import tempfile

    import numpy as np

    import covcomm.cli  # noqa: F401 - what `covcomm run` imports
    import covcomm.loop.simulation as simulation
    import covcomm.run as run
    import covcomm.scenario as scenario_pkg
    from covcomm.loop import PaperController, SinkBase

    t_imports = time.perf_counter()
    from common import scaled_scenario

    from covcomm.scenario import apply_overrides

    sc = apply_overrides(
        scaled_scenario(args.n, base=args.base, paper_aps_for_14=True),
        [f"trace.stride={args.trace_stride}", "run.stop_when_converged=false"],
    )
    t_scenario = time.perf_counter()
    clock = time.perf_counter
    marks: dict[str, float] = {}
    spans: dict[str, float] = {}

    def timed(name: str, fn: Any) -> Any:
        def wrapper(*a: Any, **kw: Any) -> Any:
            t = clock()
            try:
                return fn(*a, **kw)
            finally:
                spans[name] = spans.get(name, 0.0) + clock() - t
                marks[f"{name}_end"] = clock()

        return wrapper

    scenario_pkg.check_feasible_start = timed("feasibility", scenario_pkg.check_feasible_start)
    # The world's construction: `perturbed_world` (the world and its wrappers) since the
    # realism merge, `build_world` before it (``--compare`` with an older revision).
    for fn in ("perturbed_world", "build_world"):
        if hasattr(simulation, fn):
            setattr(simulation, fn, timed("world_build", getattr(simulation, fn)))
            break
    run._figures = timed("figures", run._figures)
    sim_run = simulation.Simulation.run

    def run_wrapper(self: Any, *a: Any, **kw: Any) -> Any:
        marks["run_enter"] = clock()
        try:
            return sim_run(self, *a, **kw)
        finally:
            marks["run_exit"] = clock()

    simulation.Simulation.run = run_wrapper
    plan_s: list[float] = []
    plan = PaperController.plan

    def plan_wrapper(self: Any, *a: Any, **kw: Any) -> Any:
        t = clock()
        try:
            return plan(self, *a, **kw)
        finally:
            plan_s.append(clock() - t)

    PaperController.plan = plan_wrapper
    world_name = args.world

    class Probe(SinkBase):
        name = "probe"

        def start(self, sim: Any) -> None:
            marks["loop_start"] = clock()
            self.sim = sim
            self.rows: list[tuple[float, float, dict[str, float]]] = []
            self.probe_s: list[float] = []
            self.states: list[Any] = []

        def on_step(self, record: Any) -> None:
            t = clock()
            self.rows.append((record.clock_s, t, dict(record.timings)))
            if world_name == "mujoco" and record.k % args.sample == args.sample - 1:
                import mujoco

                w = self.sim.world
                spec = mujoco.mjtState.mjSTATE_INTEGRATION
                s = np.empty(mujoco.mj_stateSize(w.model, spec))
                mujoco.mj_getState(w.model, w.data, s, spec)
                self.states.append((s, record.velocities.copy()))
            marks["last_step"] = clock()
            self.probe_s.append(marks["last_step"] - t)

    probe = Probe()
    with tempfile.TemporaryDirectory(prefix="bench_scaling_") as tmp:
        t_run = clock()
        res = run.run_scenario(
            sc,
            world=args.world,
            out_dir=Path(tmp) / "run",
            duration_s=args.duration,
            figures=not args.no_figures,
            sinks=[probe],
        )
        t_end = clock()
        rrd = Path(tmp) / "run" / "trace.rrd"
        trace_mb = rrd.stat().st_size / 1e6 if rrd.exists() else None
    summary = res.summary
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    # Per step: wall time (start to the next start, minus the probe), its parts.
    rows = probe.rows
    starts = np.array([r[0] for r in rows] + [marks["run_exit"]])
    wall = np.diff(starts) - np.array(probe.probe_s)
    wall[-1] = rows[-1][1] - rows[-1][0]  # the last step: up to the probe (no next start)
    ctrl = np.array(plan_s[-len(rows) :])
    phase_names = sorted({k for r in rows for k in r[2]} - {"probe"})
    phases = {k: np.array([r[2].get(k, 0.0) for r in rows]) for k in phase_names}
    trace = phases.get("trace", np.zeros(len(rows)))
    k = np.arange(len(rows))
    on_stride = k % args.trace_stride == 0
    own = ("geometry", "coverage", "routing", "motion", "world")
    sinks = sum(phases[p] for p in phase_names if p not in own)
    not_ctrl = wall - ctrl
    not_ctrl_off = not_ctrl - np.where(on_stride, trace, 0.0)
    mean = {p: float(v.mean()) for p, v in phases.items()}
    mean["controller"] = float(ctrl.mean())
    mean["controller_other"] = mean["controller"] - sum(
        mean.get(p, 0.0) for p in ("geometry", "coverage", "routing", "motion")
    )
    mean["loop_other"] = float((wall - ctrl - phases.get("world", 0.0) - sinks).mean())
    mean["step"] = float(wall.mean())
    mean["not_controller"] = float(not_ctrl.mean())
    mean["not_controller_off_stride"] = float(not_ctrl_off.mean())
    mean["trace_on_stride"] = float(trace[on_stride].mean()) if on_stride.any() else 0.0
    mean["trace_off_stride"] = float(trace[~on_stride].mean()) if (~on_stride).any() else 0.0
    median = {p: float(np.median(v)) for p, v in phases.items()}
    median["controller"] = float(np.median(ctrl))
    median["step"] = float(np.median(wall))
    median["not_controller"] = float(np.median(not_ctrl))

    loop_s = marks["last_step"] - marks["loop_start"]
    setup_rest = (marks["loop_start"] - t_run) - spans.get("feasibility", 0.0)
    setup_rest -= spans.get("world_build", 0.0)
    outside = {
        "imports_s": t_imports - _T0,
        "scenario_s": t_scenario - t_imports,
        "feasibility_s": spans.get("feasibility", 0.0),
        "world_build_s": spans.get("world_build", 0.0),
        "setup_other_s": setup_rest,
        "sinks_finish_s": marks["run_exit"] - marks["last_step"],
        "figures_s": spans.get("figures", 0.0),
        "summary_s": t_end - marks["run_exit"] - spans.get("figures", 0.0),
    }
    startup_finish = (t_end - t_run) - loop_s + outside["imports_s"]
    out: dict[str, Any] = {
        "n": args.n,
        "world": args.world,
        "n_access_points": sc.n_access_points,
        "steps": int(summary["steps"]),
        "duration_s": args.duration,
        "trace_stride": args.trace_stride,
        "loop_s": loop_s,
        "summary_wall_time_s": summary["wall_time_s"],
        "startup_finish_s": startup_finish,
        "startup_finish_budget_s": 1.5 + 0.1 * loop_s,
        "outside_loop": outside,
        "peak_rss_mb": peak_mb,
        "trace_mb": trace_mb,
        "ms_mean": {k: 1e3 * v for k, v in mean.items()},
        "ms_median": {k: 1e3 * v for k, v in median.items()},
        "not_controller_ratio": mean["not_controller"] / mean["controller"],
        "not_controller_ratio_off_stride": mean["not_controller_off_stride"] / mean["controller"],
        "final_ratio": summary["coverage"]["final_ratio"],
        "covcomm": str(Path(run.__file__).resolve().parents[1]),
    }
    if args.world == "mujoco":
        out["physics"] = bare_physics(probe.sim.world, probe.states)
        phys = out["physics"]["bare_ms"]
        out["over_physics"] = {k: v / phys for k, v in out["ms_mean"].items()}
    return out


def bare_physics(world: Any, states: list[Any]) -> dict[str, float]:
    """Bare physics of one control interval from each saved state (median over states of the
    best of 3), ms: ``mj_step`` only, and the split the world runs."""
    import mujoco
    import numpy as np

    model, data = world.model, world.data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    substeps = round(world.control_period_s / world.timestep_s)
    clock = time.perf_counter

    def bare() -> float:
        t = clock()
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        return clock() - t

    def split() -> float:
        t = clock()
        for _ in range(substeps):
            mujoco.mj_step1(model, data)
            mujoco.mj_step2(model, data)
        mujoco.mj_kinematics(model, data)
        return clock() - t

    def advance(u: np.ndarray) -> float:
        t = clock()
        world.advance(u, world.control_period_s)
        return clock() - t

    out: dict[str, list[float]] = {"bare": [], "split": [], "advance": []}
    for s, u in states:
        for name, fn in (("bare", bare), ("split", split), ("advance", lambda u=u: advance(u))):
            best = np.inf
            for _ in range(3):
                mujoco.mj_setState(model, data, s, spec)
                mujoco.mj_forward(model, data)
                best = min(best, fn())
            out[name].append(best)
    return {
        "states": len(states),
        "bare_ms": 1e3 * float(np.median(out["bare"])),
        "split_ms": 1e3 * float(np.median(out["split"])),
        "advance_ms": 1e3 * float(np.median(out["advance"])),
        "substeps": substeps,
    }


# ---------------------------------------------------------------------------- the parent


def run_child(
    world: str, n: int, duration: float, args: argparse.Namespace, pythonpath: str | None
) -> dict[str, Any]:
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child",
        "--world",
        world,
        "--n",
        str(n),
        "--duration",
        str(duration),
        "--trace-stride",
        str(args.trace_stride),
        "--sample",
        str(args.sample),
        "--base",
        args.base,
    ]
    if args.no_figures:
        cmd.append("--no-figures")
    env = dict(os.environ, MPLBACKEND="Agg")
    if pythonpath is not None:
        env["PYTHONPATH"] = os.pathsep.join(
            [pythonpath, *filter(None, [os.environ.get("PYTHONPATH")])]
        )
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"N = {n} ({pythonpath or 'this tree'}) failed:\n{proc.stderr[-4000:]}")
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["process_s"] = elapsed
    return row


def _median_rows(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Key-by-key median of numeric leaves over repeated rows (the others from the first)."""
    import numpy as np

    first = rows[0]
    out: dict[str, Any] = {}
    for key, value in first.items():
        if isinstance(value, dict):
            out[key] = _median_rows([r[key] for r in rows])
        elif isinstance(value, bool) or not isinstance(value, int | float):
            out[key] = value
        else:
            out[key] = float(np.median([r[key] for r in rows]))
    if len(rows) > 1 and "ms_mean" in first:
        out["repeats"] = len(rows)
        out["step_ms_samples"] = [r["ms_mean"]["step"] for r in rows]
    return out


def _exponent(rows: list[dict[str, Any]], key: str) -> float | None:
    import numpy as np

    fit = [r for r in rows if FIT[0] <= r["n"] <= FIT[1]]
    if len(fit) < 2:
        return None
    n = np.log([r["n"] for r in fit])
    slope, _ = np.polyfit(n, np.log([r["ms_mean"][key] for r in fit]), 1)
    return float(slope)


def _print_row(label: str, r: dict[str, Any]) -> None:
    m = r["ms_mean"]
    names = ("geometry", "coverage", "routing", "motion", "world", "stats", "timeseries", "trace")
    parts = "  ".join(f"{k} {m[k]:.2f}" for k in names if k in m)
    phys = ""
    if "physics" in r:
        bare = r["physics"]["bare_ms"]
        phys = f"  physics {bare:.2f} (loop {m['step'] / bare:.2f}x)"
    print(
        f"{label} N = {r['n']:5.0f}: step {m['step']:8.2f} ms  controller {m['controller']:.2f}"
        f"  not-controller {m['not_controller']:.2f} ({r['not_controller_ratio']:.2f}x; off-stride"
        f" {r['not_controller_ratio_off_stride']:.2f}x){phys}\n      {parts}\n"
        f"      start-up+finish {r['startup_finish_s']:.2f} s"
        f" (budget {r['startup_finish_budget_s']:.2f})"
        f"  loop {r['loop_s']:.2f} s  peak {r['peak_rss_mb']:.0f} MB",
        flush=True,
    )


def parent(args: argparse.Namespace) -> None:
    from common import results_path, write_json

    load_start = list(os.getloadavg())
    sizes = args.sizes or SIZES[args.world]
    if args.quick:  # a smoke run: the two smallest teams up to 100, 0.1 s, no figures
        sizes = sorted(n for n in sizes if n <= 100)[:2] or list(SIZES[args.world][:2])
        args.no_figures = True
    variants: list[tuple[str, str | None]] = [("current", None)]
    if args.compare:
        variants.append(("compare", str(Path(args.compare).resolve())))
    results: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in variants}
    for n in sizes:
        duration = args.duration or (0.1 if args.quick else default_duration(n))
        samples: dict[str, list[dict[str, Any]]] = {name: [] for name, _ in variants}
        for _ in range(args.repeat):
            for name, path in variants:
                samples[name].append(run_child(args.world, n, duration, args, path))
        for name, _ in variants:
            row = _median_rows(samples[name])
            results[name].append(row)
            _print_row(f"{name:8s}", row)
    name = args.out or f"scaling_{args.world}"
    if args.append and results_path(name).exists():
        # Rows of other team sizes from the earlier file (its provenance is replaced).
        old = json.loads(results_path(name).read_text())
        for key, rows in (("current", old.get("rows", [])), ("compare", old.get("compare_rows"))):
            if key in results and rows:
                have = {r["n"] for r in results[key]}
                results[key] = sorted(
                    [r for r in rows if r["n"] not in have] + results[key], key=lambda r: r["n"]
                )
    out: dict[str, Any] = {
        "world": args.world,
        "family": f"scaled {args.base} (common.scaled_scenario)",
        "trace_stride": args.trace_stride,
        "targets": TARGETS,
        "cpu": cpu_model(),
        "load_average_start": load_start,
        "load_average_end": list(os.getloadavg()),
        "rows": results["current"],
    }
    if args.world == "kinematic":
        out["exponent_step_1000_10000"] = _exponent(results["current"], "step")
        out["exponent_controller_1000_10000"] = _exponent(results["current"], "controller")
    if args.compare:
        out["compare_covcomm"] = str(Path(args.compare).resolve())
        out["compare_rows"] = results["compare"]
        if args.world == "kinematic":
            out["compare_exponent_step_1000_10000"] = _exponent(results["compare"], "step")
    for key in ("exponent_step_1000_10000", "exponent_controller_1000_10000"):
        if out.get(key) is not None:
            print(f"{key}: {out[key]:.3f}")
    print(f"wrote {write_json(name, out)}")


def controller_only(args: argparse.Namespace) -> None:
    """`Network.step` on recorded kinematic states, N = 14 … 1000 (``scaling.json``)."""
    import numpy as np
    from common import (
        BASELINE,
        baseline_modules,
        record_states,
        scaled_scenario,
        time_phases,
        use_modules,
        write_json,
    )

    sizes, fit = (14, 50, 100, 200, 500, 1000), (100, 1000)
    before = None if args.no_before else baseline_modules()
    rows = []
    for n in sizes:
        rec = record_states(scaled_scenario(n), 0.1 if args.quick else 1.0)
        inputs = list(rec.subsample(5 if args.quick else 30))
        rounds = 1 if args.quick else (5 if n <= 200 else 2)
        row = {"n": n, "n_access_points": rec.scenario.n_access_points}
        row["current"] = time_phases(rec.network, inputs, rounds=rounds)
        if before is not None:
            undo = use_modules(rec.network, before)
            try:
                row["before"] = time_phases(
                    rec.network, inputs[:: max(1, len(inputs) // 10)], rounds=1
                )
            finally:
                undo()
        rows.append(row)
        b = f"   before {1e3 * row['before']['total']:8.2f} ms" if "before" in row else ""
        ph = "  ".join(f"{k} {1e3 * v:.2f}" for k, v in row["current"].items() if k != "total")
        print(f"N = {n:5d}: step {1e3 * row['current']['total']:8.3f} ms  ({ph}){b}", flush=True)
    sel = [r for r in rows if fit[0] <= r["n"] <= fit[1]]
    slope, _ = np.polyfit(
        np.log([r["n"] for r in sel]), np.log([r["current"]["total"] for r in sel]), 1
    )
    out = {
        "family": "scaled guarded-slow (common.scaled_scenario)",
        "baseline_revision": BASELINE,
        "rows": rows,
        "fit_range": fit,
        "exponent": float(slope),
    }
    print(f"growth exponent (log-log least squares, N = {fit[0]}..{fit[1]}): {slope:.3f}")
    print(f"wrote {write_json('scaling', out)}")


# ------------------------------------------------------------- the tracker's rate


def tracker_periods(args: argparse.Namespace) -> None:
    """``MujocoWorld.advance`` with the point tracker every 1 (default), k, … physics steps
    (``actuation.tracker_period_s`` = k h), from the same saved states of a default run, the
    variants interleaved in this process, against bare ``mj_step`` on the same states
    (``benchmarks/results/scaling_tracker.json``)."""
    import mujoco
    import numpy as np
    from common import scaled_scenario, write_json

    from covcomm.loop import Simulation
    from covcomm.scenario import apply_overrides
    from covcomm.sim.mujoco_world import MujocoWorld

    def inner(world: Any) -> MujocoWorld:
        while not isinstance(world, MujocoWorld):  # the wrappers hold the world they wrap
            world = next(v for v in vars(world).values() if hasattr(v, "advance"))
        return world

    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    sizes = args.sizes or ((14,) if args.quick else (14, 100, 400))
    warm, reps = (20, 2) if args.quick else (120, 7)
    rows = []
    for n in sizes:
        base = scaled_scenario(n, base=args.base, paper_aps_for_14=True)
        h = base.physics.timestep_s
        variants: dict[str, list[str]] = {"1": []}
        for k in args.tracker_periods:
            if k != 1:
                variants[str(k)] = [f"actuation.tracker_period_s={k * h!r}"]
        sims = {}
        for name, over in variants.items():
            sim = Simulation.from_scenario(apply_overrides(base, over), "mujoco")
            sim.reset()
            sims[name] = sim
        ref = sims["1"]
        w0 = inner(ref.world)
        states = []
        for k in range(warm):
            rec = ref.step()
            if k % 10 == 9:
                s = np.empty(mujoco.mj_stateSize(w0.model, spec))
                mujoco.mj_getState(w0.model, w0.data, s, spec)
                states.append((s, rec.velocities.copy()))
        times: dict[str, list[float]] = {name: [] for name in [*variants, "bare"]}
        for s, u in states:
            for _ in range(reps):
                for name, sim in sims.items():
                    w = inner(sim.world)
                    mujoco.mj_setState(w.model, w.data, s, spec)
                    mujoco.mj_forward(w.model, w.data)
                    t = time.perf_counter()
                    w.advance(u, w.control_period_s)
                    times[name].append(time.perf_counter() - t)
                mujoco.mj_setState(w0.model, w0.data, s, spec)
                mujoco.mj_forward(w0.model, w0.data)
                t = time.perf_counter()
                for _ in range(round(w0.control_period_s / h)):
                    mujoco.mj_step(w0.model, w0.data)
                times["bare"].append(time.perf_counter() - t)
        ms = {k: 1e3 * float(np.median(v)) for k, v in times.items()}
        row = {"n": n, "states": len(states), "repeats": reps, "advance_ms": ms}
        row["over_bare"] = {k: v / ms["bare"] for k, v in ms.items()}
        rows.append(row)
        parts = "  ".join(f"every {k}: {row['over_bare'][k]:.3f}x" for k in variants)
        print(f"N = {n:4d}: bare physics {ms['bare']:.2f} ms/control step; advance {parts}")
    out = {
        "family": f"scaled {args.base} (common.scaled_scenario)",
        "tracker_periods_steps": [1, *[k for k in args.tracker_periods if k != 1]],
        "cpu": cpu_model(),
        "load_average_end": list(os.getloadavg()),
        "rows": rows,
    }
    print(f"wrote {write_json(args.out or 'scaling_tracker', out)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--world", choices=("kinematic", "mujoco"), default="kinematic")
    ap.add_argument("--sizes", type=int, nargs="+", help="team sizes (default: by world)")
    ap.add_argument("--duration", type=float, help="simulated seconds (default: by size)")
    ap.add_argument("--trace-stride", type=int, default=10)
    ap.add_argument("--sample", type=int, default=10, help="MuJoCo: save every k-th state")
    ap.add_argument("--base", default="guarded-slow", help="scenario the family grows from")
    ap.add_argument("--repeat", type=int, default=1, help="runs per N (medians)")
    ap.add_argument("--compare", metavar="DIR", help="also run the covcomm found in DIR")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", help="results name or FILE.json (default scaling_<world>)")
    ap.add_argument("--append", action="store_true", help="keep the file's rows of other sizes")
    ap.add_argument("--controller", action="store_true", help="the controller-only benchmark")
    ap.add_argument("--no-before", action="store_true", help="--controller: skip the baseline")
    ap.add_argument(
        "--tracker-periods",
        type=int,
        nargs="+",
        metavar="K",
        help="MuJoCo: time advance with the tracker every K physics steps (scaling_tracker.json)",
    )
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args)))
    elif args.controller:
        controller_only(args)
    elif args.tracker_periods:
        tracker_periods(args)
    else:
        parent(args)


if __name__ == "__main__":
    main()
