"""The run driver: scenario → :class:`~covcomm.loop.Simulation` + sinks → run directory.

`run_scenario` wires the loop to its outputs: it claims the run directory, writes the resolved
``scenario.toml``, runs the loop through the default sinks (:mod:`covcomm.sinks`:
``timeseries.npz``, ``trace.rrd``, statistics, timing, progress) and the convergence stop,
then writes ``summary.json`` and the figures. Ctrl-C or SIGTERM stop the loop at the next step
boundary and still leave every file, with ``"incomplete": true``.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
from collections.abc import Iterable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from covcomm.interrupts import Interrupts
from covcomm.loop import Converged, RunOutcome, RunStatus, Simulation, Sink, StepRecord
from covcomm.rundir import claim, default_run_dir, release
from covcomm.scenario import Scenario, dump_toml
from covcomm.sim.registry import world_kind
from covcomm.sinks import (
    ProgressSink,
    SceneSink,
    StatsSink,
    TimeseriesSink,
    TimingSink,
    TraceSink,
)
from covcomm.summary import verdict

__all__ = ["RunFailed", "RunResult", "default_sinks", "run_scenario"]


@dataclass(frozen=True)
class RunResult:
    """Where a run wrote its outputs, and its summary."""

    out_dir: Path
    summary: dict[str, Any]

    @property
    def incomplete(self) -> bool:
        return bool(self.summary.get("incomplete"))


def default_sinks(
    sim: Simulation, out_dir: Path, *, duration_s: float, progress: bool = False
) -> list[Sink]:
    """The outputs of a run directory: the world's model file (if it has one), statistics,
    ``timeseries.npz``, ``trace.rrd`` (unless the scenario's trace is disabled) and, with
    ``progress``, the progress bar."""
    kind = world_kind(sim.world_name)
    sinks: list[Sink] = [] if kind.model_file is None else [SceneSink(out_dir / kind.model_file)]
    sinks += [
        StatsSink(),
        TimeseriesSink(out_dir / "timeseries.npz", rigid_bodies=kind.rigid_bodies),
    ]
    if sim.scenario.trace.enabled:
        sinks.append(TraceSink(out_dir / "trace.rrd", stride=sim.scenario.trace.stride))
    if progress:
        sinks.append(ProgressSink(duration_s))
    return sinks


class RunFailed(RuntimeError):
    """The run started and then failed; its directory holds what was written, and a summary
    with ``"status": "failed"`` and the error.

    Attributes
    ----------
    result : RunResult
    """

    def __init__(self, message: str, result: RunResult) -> None:
        super().__init__(message)
        self.result = result


def run_scenario(
    scenario: Scenario,
    *,
    world: str | None = None,
    out_dir: Path | None = None,
    runs_root: Path = Path("runs"),
    force: bool = False,
    progress: bool = False,
    duration_s: float | None = None,
    figures: bool = True,
    sinks: Iterable[Sink] = (),
) -> RunResult:
    """Run a scenario and write its run directory.

    Everything that can be checked is checked before the directory is claimed (the scenario,
    routing feasibility of the start, the world, the duration); from then on the run always
    ends with a ``summary.json`` whose ``status`` says how: ``complete``, ``interrupted``
    (KeyboardInterrupt, or SIGTERM in the main thread) or ``failed`` (with the error).

    Parameters
    ----------
    scenario : Scenario
    world : a registered world (:func:`covcomm.sim.world_names`); default the scenario's
        ``world``, else mujoco
    out_dir : Path, optional
        The run directory: absent or empty (claimed atomically). Default: a new directory
        ``runs_root/<name>-<world>-<stamp>`` that cannot collide with another run's.
    force : replace ``out_dir`` if it holds an earlier run
    progress : draw a progress bar on stderr
    duration_s : overrides ``scenario.run.duration_s``
    figures : write ``figures/*.png`` at the end
    sinks : more sinks, called after the default ones every step (tests, custom monitors)

    Raises
    ------
    ScenarioError, RunDirError, ValueError
        Before anything is written.
    RunFailed
        After the directory was claimed (its summary says ``failed``).
    """
    world = world or scenario.world or "mujoco"
    sim = Simulation.from_scenario(scenario, world)
    duration = scenario.run.duration_s if duration_s is None else float(duration_s)
    steps = sim.steps_for(duration) if duration > 0 else 0
    if steps < 1:
        raise ValueError(
            f"duration_s={duration} holds no control period "
            f"(motion.control_period_s={sim.control_period_s})"
        )
    with Interrupts() as interrupts, interrupts.blocked():  # claimed ⇒ a summary, always
        if out_dir is None:
            out_dir, lock = default_run_dir(runs_root, scenario.name, world, force=force)
        else:
            out_dir, lock = Path(out_dir), claim(Path(out_dir), force=force)
        outcome, problem = _execute(sim, out_dir, steps, progress, tuple(sinks), interrupts)
        summary = _summary(sim, outcome, problem, out_dir, figures=figures)
        if problem is None and figures and "timeseries.npz" not in summary["missing"]:
            problem, notes = _figures(out_dir, summary)
            summary = _summary(sim, outcome, problem, out_dir, figures=figures, notes=notes)
    with Interrupts.ignored():
        _write_json(out_dir / "summary.json", summary)
        release(lock)
    result = RunResult(out_dir=out_dir, summary=summary)
    if summary["status"] == "failed":
        raise RunFailed(f"{summary['error']} (outputs so far in {out_dir})", result)
    return result


def _execute(
    sim: Simulation,
    out_dir: Path,
    steps: int,
    progress: bool,
    sinks: tuple[Sink, ...],
    interrupts: Interrupts,
) -> tuple[RunOutcome, tuple[RunStatus, str] | None]:
    """The phases after the claim: set-up and loop. Returns the loop's outcome and, for a
    stop requested while the loop's outputs were being finished, that problem."""
    empty = RunOutcome(status=RunStatus.INTERRUPTED, steps=0, wall_time_s=0.0, summary={})
    try:
        interrupts.unblock()  # a signal held since the claim is raised here, inside the try
        (out_dir / "scenario.toml").write_text(dump_toml(_as_run(sim.scenario, sim, steps)))
    except KeyboardInterrupt:
        return empty, None
    except OSError as e:
        return replace(empty, status=RunStatus.FAILED, error=e, errors=(e,)), None
    converged = Converged.from_scenario(sim.scenario)
    duration = steps * sim.control_period_s
    chain = [
        *default_sinks(sim, out_dir, duration_s=duration, progress=progress),
        converged,
        *sinks,
        TimingSink(),
    ]

    def stop(record: StepRecord) -> bool:  # at a step boundary: every sink has seen it
        interrupts.raise_if_requested()
        return converged(record)

    try:
        with interrupts.deferred():
            outcome = sim.run(steps, chain, stop=stop)
    except Exception:  # noqa: BLE001 - the outcome holds it
        outcome = sim.last_outcome
    if interrupts.requested is not None and outcome.status.finished:
        return outcome, (RunStatus.INTERRUPTED, "interrupted while writing the outputs")
    return outcome, None


def _as_run(scenario: Scenario, sim: Simulation, steps: int) -> Scenario:
    """The scenario that repeats this run: its world and its duration recorded."""
    duration = steps * sim.control_period_s
    run = scenario.run
    if not math.isclose(run.duration_s, duration, rel_tol=1e-12):
        run = replace(run, duration_s=duration)
    return replace(scenario, world=sim.world_name, run=run)


def _figures(
    out_dir: Path, summary: dict[str, Any]
) -> tuple[tuple[RunStatus, str] | None, list[str]]:
    """Draw figures/, whole or not at all (into a hidden folder, renamed when all are done).

    Returns the problem (interrupted or failed, with the reason) or None, and one line per
    figure or part of one that could not be drawn.
    """
    from covcomm.report import make_figures

    partial = out_dir / ".figures.partial"
    try:
        shutil.rmtree(partial, ignore_errors=True)
        report = make_figures(out_dir, partial, summary=summary)
        partial.rename(out_dir / "figures")
        return None, report.lines()
    except KeyboardInterrupt:
        return (RunStatus.INTERRUPTED, "interrupted while drawing figures"), []
    except Exception as e:  # noqa: BLE001 - recorded in the summary
        return (RunStatus.FAILED, f"drawing figures: {_line(e)}"), []
    finally:
        shutil.rmtree(partial, ignore_errors=True)


def _line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically (a reader sees the old file or the new one, never half of one)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


def _summary(
    sim: Simulation,
    outcome: RunOutcome,
    problem: tuple[RunStatus, str] | None,
    out_dir: Path,
    *,
    figures: bool,
    notes: list[str] | None = None,
) -> dict[str, Any]:
    """summary.json: what ran and how it ended, then the sinks' fragments, the verdict, what
    the figures left out, then provenance."""
    frag = dict(outcome.summary)
    if "coverage" not in frag:  # ended before the sinks started: their empty fragments
        stats = StatsSink()
        stats.start(sim)
        frag = {**stats.fragment(sim, None), **frag}
    status = "complete" if outcome.status.finished else outcome.status.value
    errors = [_line(e) for e in outcome.errors] or (
        ["interrupted"] if outcome.status is RunStatus.INTERRUPTED else []
    )
    if problem is not None:
        errors.append(problem[1])
        if status != "failed":
            status = problem[0].value
    steps = frag.pop("steps", outcome.steps)
    sim_time = frag.pop("sim_time_s", steps * sim.control_period_s)
    wall = outcome.wall_time_s
    head = {
        "scenario": sim.scenario.name,
        "world": sim.world_name,
        "controller": sim.scenario.controller,
        "status": status,
        "error": errors[0] if errors else None,
        "errors": errors,
        "incomplete": status == "interrupted",
        "missing": _missing_outputs(sim, out_dir, figures=figures),
        "steps": steps,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall > 0 else None,
        "converged": frag.pop("converged", False),
        "convergence_time_s": frag.pop("convergence_time_s", None),
    }
    if not head["converged"]:  # settling times relative to an H that is not the run's end
        frag["coverage"].update(t99_s=None, t999_s=None)
    out = {**head, **frag}
    v = sim.scenario.verdict
    out["verdict"] = verdict(out, n_robots=sim.n_robots, violation_fraction=v.violation_fraction)
    out["figures_omitted"] = list(notes or [])
    return {**out, "provenance": _provenance(), "pid": os.getpid()}


def _missing_outputs(sim: Simulation, out_dir: Path, *, figures: bool) -> list[str]:
    """The run directory's outputs that are not there (summary.json aside)."""
    expected = ["scenario.toml", "timeseries.npz"]
    model_file = world_kind(sim.world_name).model_file
    if model_file is not None:
        expected.append(model_file)
    if sim.scenario.trace.enabled:
        expected.append("trace.rrd")
    if figures:
        expected.append("figures")
    return [name for name in expected if not (out_dir / name).exists()]


def _provenance() -> dict[str, Any]:
    import importlib.metadata as md

    versions = {}
    packages = ("covcomm", "numpy", "scipy", "shapely", "piqp", "qpsolvers", "mujoco", "rerun-sdk")
    for pkg in (*packages, "gymnasium", "pettingzoo", "av"):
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
