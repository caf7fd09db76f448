"""The run driver: scenario → :class:`~covcomm.loop.Simulation` + sinks → run directory.

`run_scenario` wires the loop to its outputs: it claims the run directory, writes the resolved
``scenario.toml``, runs the loop through the default sinks (:mod:`covcomm.sinks`:
``timeseries.npz``, ``trace.rrd``, statistics, timing, progress) and the convergence stop,
then draws the figures and writes ``summary.json``.

From the claim of the directory to its release every exit goes through one place
(`_finish`): whatever ends the phases — a signal at any instant (`covcomm.interrupts`: held
outside the set-up and figures phases, deferred to the next step boundary in the loop), any
exception, any OSError — is recorded by `_End.stopped_by`, then ``summary.json`` is written into
the room the lock reserved and the lock is released, with signals held. An interrupted run
keeps the steps its loop finished and leaves without figures (``covcomm report`` draws them);
when even the summary cannot be written, `RunFailed` names it and what is on disk.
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
from covcomm.rundir import LOCK_NAME, claim, default_run_dir, release, unreserve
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
    provenance = _provenance()  # its git subprocesses before the claim: nothing to protect
    with Interrupts() as interrupts:  # held from here on, except inside the raising phases
        if out_dir is None:
            out_dir, lock = default_run_dir(runs_root, scenario.name, world, force=force)
        else:
            out_dir, lock = Path(out_dir), claim(Path(out_dir), force=force)
        end = _End(sim, out_dir, figures=figures, provenance=provenance)
        try:  # claimed ⇒ every exit passes through _finish
            _phases(end, steps, progress, tuple(sinks), interrupts)
        except BaseException as e:  # noqa: BLE001 - any signal at any instant, any error
            end.stopped_by(e)
        result = _finish(end, lock)
    if end.reraise is not None:
        raise end.reraise
    if result.summary["status"] == "failed":
        raise RunFailed(f"{result.summary['error']} (outputs so far in {out_dir})", result)
    return result


class _End:
    """How a claimed run is ending: what the phases left for its summary."""

    def __init__(
        self, sim: Simulation, out_dir: Path, *, figures: bool, provenance: dict[str, Any]
    ) -> None:
        self.sim, self.out_dir, self.figures, self.provenance = sim, out_dir, figures, provenance
        self.phase = "set-up"
        self.outcome: RunOutcome | None = None
        self.problem: tuple[RunStatus, str] | None = None
        self.notes: list[str] = []
        self.reraise: BaseException | None = None

    def stopped_by(self, e: BaseException) -> None:
        """Record what ended the phases early (runs held: nothing raises in here)."""
        doing = _DOING[self.phase]
        if isinstance(e, KeyboardInterrupt):
            problem = (RunStatus.INTERRUPTED, f"interrupted while {doing}")
        else:  # SystemExit and the like are raised again once the summary is out
            problem = (RunStatus.FAILED, f"{doing}: {_line(e)}")
            self.reraise = None if isinstance(e, Exception) else e
        if self.problem is None or self.problem[0] is not RunStatus.FAILED:
            self.problem = problem

    def summary(self) -> dict[str, Any]:
        outcome = self.outcome
        if outcome is None:  # the loop never returned: what it got through
            steps = self.sim.k if self.phase != "set-up" else 0
            outcome = RunOutcome(
                status=RunStatus.INTERRUPTED, steps=steps, wall_time_s=0.0, summary={}
            )
            if self.problem is not None and self.problem[0] is RunStatus.FAILED:
                outcome = replace(outcome, status=RunStatus.FAILED)
        return _summary(
            self.sim,
            outcome,
            self.problem,
            self.out_dir,
            figures=self.figures,
            notes=self.notes,
            provenance=self.provenance,
        )


#: Each phase as a run's error names it (``interrupted while …``, ``…: error``).
_DOING = {
    "set-up": "setting up",
    "loop": "running the loop",
    "summary": "writing the outputs",
    "figures": "drawing figures",
}


def _phases(
    end: _End,
    steps: int,
    progress: bool,
    sinks: tuple[Sink, ...],
    interrupts: Interrupts,
) -> None:
    """The phases after the claim: set-up, loop, figures. Anything they raise is recorded by
    the caller (`_End.stopped_by`); what they finish is recorded in ``end``."""
    sim, out_dir = end.sim, end.out_dir
    with interrupts.raising():
        _write_text(out_dir / "scenario.toml", dump_toml(_as_run(sim.scenario, sim, steps)))
        converged = Converged.from_scenario(sim.scenario)
        chain = [
            *default_sinks(
                sim, out_dir, duration_s=steps * sim.control_period_s, progress=progress
            ),
            converged,
            *sinks,
            TimingSink(),
        ]

    def stop(record: StepRecord) -> bool:  # at a step boundary: every sink has seen it
        interrupts.raise_if_requested()
        return converged(record)

    end.phase = "loop"
    with interrupts.deferred():
        try:
            outcome = sim.run(steps, chain, stop=stop)
        except Exception:  # noqa: BLE001 - the outcome holds it
            outcome = sim.last_outcome
    end.outcome, end.phase = outcome, "summary"
    if interrupts.requested is not None:  # the run stops here; figures later with covcomm report
        if outcome.status.finished:
            end.problem = (RunStatus.INTERRUPTED, "interrupted while writing the outputs")
        return
    if not end.figures or not (out_dir / "timeseries.npz").exists():
        return
    summary = end.summary()
    end.phase = "figures"
    with interrupts.raising():
        end.problem, end.notes = _figures(out_dir, summary)
    end.phase = "summary"


def _finish(end: _End, lock: Path) -> RunResult:
    """The last writes (held): ``summary.json``, then the lock released, whatever fails.

    Raises
    ------
    RunFailed
        ``summary.json`` could not be written; the message names it and what is on disk.
    """
    out_dir = end.out_dir
    shutil.rmtree(out_dir / ".figures.partial", ignore_errors=True)  # figures whole or none
    try:
        summary = end.summary()
    except Exception as e:  # noqa: BLE001 - a summary that says so rather than none
        summary = _bare_summary(end, e)
    result = RunResult(out_dir=out_dir, summary=summary)
    path = out_dir / "summary.json"
    unreserve(lock)  # the room the claim set aside for this file
    failure = None
    try:
        _write_json(path, summary)
    except Exception as e:  # noqa: BLE001 - a full disk, or a value JSON cannot hold
        why = e.strerror if isinstance(e, OSError) and e.strerror else _line(e)
        failure = f"cannot write {path}: {why}"
    finally:
        try:
            release(lock)
        except OSError as e:
            failure = (failure + "; " if failure else "") + (
                f"cannot remove the lock {lock}: {e.strerror or _line(e)}"
            )
    if failure is not None:
        raise RunFailed(f"{failure}; on disk: {_on_disk(out_dir)}", result)
    return result


def _bare_summary(end: _End, e: Exception) -> dict[str, Any]:
    """The summary of a run whose full summary could not be built."""
    errors = [f"writing the summary: {_line(e)}"]
    if end.problem is not None:
        errors.insert(0, end.problem[1])
    return {
        "scenario": end.sim.scenario.name,
        "world": end.sim.world_name,
        "status": "failed",
        "error": errors[0],
        "errors": errors,
        "incomplete": False,
        "missing": _on_disk_or_none(
            lambda: _missing_outputs(end.sim, end.out_dir, figures=end.figures)
        ),
        "steps": end.outcome.steps if end.outcome is not None else None,
        "provenance": end.provenance,
        "pid": os.getpid(),
    }


def _on_disk_or_none(look: Any) -> Any:
    """``look()``, or None when the file system will not say."""
    try:
        return look()
    except OSError:
        return None


def _on_disk(out_dir: Path) -> str:
    """What a run directory holds, for a message."""
    try:
        names = sorted(p.name for p in out_dir.iterdir() if p.name != LOCK_NAME)
    except OSError as e:
        return f"{out_dir} unreadable ({e.strerror})"
    hidden = {
        ".timeseries.partial": ".timeseries.partial (the raw rows of an unfinished timeseries)",
        ".figures.partial": ".figures.partial (unfinished figures)",
    }
    return ", ".join(hidden.get(n, n) for n in names) if names else "nothing"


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

    Returns the problem (failed, with the reason) or None, and one line per figure or part of
    one that could not be drawn. An interrupt is raised (the caller records it); the hidden
    folder left by one is removed by `_finish`.
    """
    partial = out_dir / ".figures.partial"
    try:
        from covcomm.report import make_figures

        shutil.rmtree(partial, ignore_errors=True)
        report = make_figures(out_dir, partial, summary=summary)
        partial.rename(out_dir / "figures")
        return None, report.lines()
    except Exception as e:  # noqa: BLE001 - recorded in the summary
        return (RunStatus.FAILED, f"drawing figures: {_line(e)}"), []


def _write_text(path: Path, text: str) -> None:
    """Write ``text``; an error names the file."""
    try:
        path.write_text(text)
    except OSError as e:
        raise OSError(e.errno, f"writing {path.name}: {e.strerror or e}") from None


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
    provenance: dict[str, Any] | None = None,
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
    provenance = _provenance() if provenance is None else provenance
    return {**out, "provenance": provenance, "pid": os.getpid()}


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
