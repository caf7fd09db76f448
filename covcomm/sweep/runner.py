"""Running a sweep: plan, skip what is finished, execute the rest, aggregate, draw.

:func:`run_sweep` is what ``covcomm sweep`` calls; :func:`report_sweep` is what
``covcomm report SWEEP_DIR`` calls (aggregation and figures again, from the run directories).
"""

from __future__ import annotations

import json
import os
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TextIO

from covcomm.sweep import aggregate
from covcomm.sweep.local import LocalExecutor, StopFlag, default_workers
from covcomm.sweep.spec import Sweep, SweepError, load_sweep
from covcomm.sweep.store import (
    PLAN,
    SweepStore,
    check_plan,
    is_sweep_dir,
    read_json,
    write_atomic,
)
from covcomm.sweep.task import RunOutcome, RunTask, execute_run

__all__ = ["SweepResult", "default_out_dir", "report_sweep", "run_sweep"]

_CSV_EVERY_S = 2.0


@dataclass(frozen=True)
class SweepResult:
    """What a sweep did.

    Attributes
    ----------
    out_dir : Path
    status : "complete", "failed" (some runs failed) or "incomplete" (interrupted)
    runs : dict
        Counts by status over the whole sweep: ``total``, ``complete``, ``failed``,
        ``interrupted``, ``pending``.
    skipped : int
        Runs finished before this invocation (not run again).
    orphans : tuple of str
        Run directories under ``runs/`` that the sweep does not plan (a grid value or seed
        removed from the file): left as they are, not aggregated.
    summary : dict
        The sweep's ``summary.json``.
    table : str
        ``table.md``.
    """

    out_dir: Path
    status: str
    runs: dict[str, int]
    skipped: int
    orphans: tuple[str, ...]
    summary: dict[str, Any]
    table: str

    @property
    def interrupted(self) -> bool:
        return self.status == "incomplete"


def default_out_dir(sweep_path: str | os.PathLike[str]) -> Path:
    """``runs/sweep-<stem of the sweep file>``: the same for every invocation, so re-running
    the same command resumes."""
    return Path("runs") / f"sweep-{Path(sweep_path).stem}"


class _Progress:
    """Runs ended (complete or failed) / total on stderr: a bar redrawn in place on a terminal,
    else one line per run."""

    def __init__(self, total: int, done: int, todo: int, stream: TextIO | None) -> None:
        self.total, self.done, self.todo, self.stream = total, done, todo, stream
        self.failed = 0
        self.ran = 0
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and stream.isatty())
        if stream is not None and done:
            print(f"sweep: {done} of {total} runs already finished, skipped", file=stream)
        self._draw()

    def _draw(self, last: str = "") -> None:
        if self.stream is None or not self.tty:
            return
        width = 28
        fill = int(width * self.done / max(self.total, 1))
        elapsed = time.monotonic() - self.t0
        eta = ""
        if self.ran:
            left = elapsed / self.ran * (self.todo - self.ran)
            eta = f"  eta {_clock(left)}"
        failed = f"  {self.failed} failed" if self.failed else ""
        line = (
            f"\rsweep [{'#' * fill}{'.' * (width - fill)}] {self.done}/{self.total}{failed}"
            f"  {_clock(elapsed)}{eta}  {last}"
        )
        self.stream.write(line[:160].ljust(100))
        self.stream.flush()

    def update(self, outcome: RunOutcome) -> None:
        self.ran += 1
        if outcome.status in ("complete", "failed"):
            self.done += 1
        if outcome.status == "failed":
            self.failed += 1
        if self.stream is None:
            return
        if self.tty:
            self._draw(outcome.run_id if outcome.status == "complete" else "")
            if outcome.status == "failed":
                self.stream.write(f"\n  {outcome.run_id}: failed: {outcome.error}\n")
        else:
            tail = f": {outcome.error}" if outcome.status != "complete" else ""
            print(
                f"sweep [{self.done}/{self.total}] {outcome.run_id} {outcome.status} "
                f"({outcome.wall_s:.1f} s){tail}",
                file=self.stream,
                flush=True,
            )

    def close(self) -> None:
        if self.stream is not None and self.tty:
            self.stream.write("\n")
            self.stream.flush()


def _clock(s: float) -> str:
    s = int(round(s))
    return (
        f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"
    )


def _provenance(executor: str | None, rows: list[dict[str, Any]], root: Path) -> dict[str, Any]:
    from covcomm.sweep.cluster import git_revision, package_versions

    revisions = set()
    for r in rows:
        if r["status"] == "complete":
            s = read_json(root / "runs" / r["id"] / "summary.json") or {}
            revisions.add(s.get("provenance", {}).get("git_revision"))
    return {
        "versions": package_versions(),
        "git_revision": git_revision(),
        "run_git_revisions": sorted(revisions, key=str),
        "python": platform.python_version(),
        "host": platform.node(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "executor": executor,
        "written": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _write_outputs(
    root: Path,
    plan: dict[str, Any],
    rows: list[dict[str, Any]],
    *,
    executor: str | None,
    figures_dir: Path | None,
) -> tuple[dict[str, Any], str, list[Path]]:
    """Write sweep.csv, summary.json, table.md and (``figures_dir`` not None) the figures."""
    write_atomic(root / "sweep.csv", aggregate.csv_text(rows, plan["grid_keys"]))
    summary = aggregate.summarize(rows, plan)
    summary["provenance"] = _provenance(executor, rows, root)
    write_atomic(root / "summary.json", json.dumps(summary, indent=2) + "\n")
    table = aggregate.markdown_table(summary)
    write_atomic(root / "table.md", table)
    paths: list[Path] = []
    if figures_dir is not None and summary["runs"]["complete"]:
        from covcomm.sweep.figures import make_figures

        paths = make_figures(rows, plan, figures_dir, summary=summary)
    return summary, table, paths


def _signals(stop: StopFlag) -> Callable[[], None]:
    """Route SIGINT and SIGTERM to ``stop`` (main thread only); return the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def handler(signum: int, frame: Any) -> None:  # noqa: ARG001
        stop.request()
        what = "stopping now" if stop.forced else "stopping after the running runs (again: now)"
        print(f"\nsweep: {signal.Signals(signum).name}, {what}", file=sys.stderr, flush=True)

    saved = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def undo() -> None:
        for s, h in saved.items():
            signal.signal(s, h)

    return undo


def _checking(stream: TextIO) -> Callable[[int, int], None]:
    """Progress of checking the grid points, at most a line a second (none for a small
    grid checked within the first second)."""
    t0 = time.monotonic()
    last = [t0]

    def show(done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] >= 1.0 or (done == total and last[0] > t0):
            print(f"sweep: checked {done} of {total} grid points", file=stream, flush=True)
            last[0] = now

    return show


def run_sweep(
    sweep: Sweep | str | os.PathLike[str],
    *,
    out_dir: str | os.PathLike[str] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    figures: bool = True,
    task_function: Callable[[RunTask], RunOutcome] = execute_run,
) -> SweepResult:
    """Run a sweep into ``out_dir`` (`covcomm.sweep.store` has the layout), resuming it.

    Parameters
    ----------
    sweep : Sweep or path of a sweep file
        Validated before anything is written (`covcomm.sweep.spec.load_sweep`).
    out_dir : default :func:`default_out_dir`
        New, empty, or a directory of this sweep (its finished runs are skipped).
    workers : local worker processes (default: the cores this process may use); not with
        ``scheduler``
    scheduler : ``tcp://host:port`` of a Dask scheduler: run on its cluster instead
    progress : a progress bar (a line per run when stderr is not a terminal) on stderr
    figures : draw ``figures/`` at the end (not when interrupted)
    task_function : what a worker calls on each task (module-level, importable)

    Ctrl-C or SIGTERM stop the sweep (a second one at once): running runs end at their next
    step, every finished run stays, the outputs are written for what has finished, and the
    result's status is ``"incomplete"``. Run the same call again to resume.

    Raises
    ------
    SweepError
        Bad sweep file, ``out_dir`` or executor options (nothing is written then).
    """
    if not isinstance(sweep, Sweep):
        source = sweep
        sweep = load_sweep(sweep, progress=_checking(sys.stderr) if progress else None)
    else:
        source = sweep.source
    root = Path(out_dir) if out_dir is not None else default_out_dir(source)
    store = SweepStore(root)
    executor = _executor(workers, scheduler, task_function)
    stop = StopFlag()
    undo = _signals(stop)  # from the directory's opening to its last write: a stop, no raise
    try:
        store.open_for(sweep)
        plan = read_json(root / PLAN)
        assert plan is not None
        todo = store.todo(sweep)
        orphans = store.orphans(sweep)
        # Seed-major: an interrupted sweep holds every grid point at roughly equal depth.
        todo.sort(key=lambda r: sweep.seeds.index(r.seed))
        described = executor.describe()
        rows = _run_tasks(store, sweep, plan, todo, executor, stop, progress)
        summary, table, _ = _write_outputs(
            root,
            plan,
            aggregate.ordered(rows, plan),
            executor=described,
            figures_dir=root / "figures" if figures and not stop.requested else None,
        )
    finally:
        undo()
        if hasattr(executor, "close"):
            executor.close()
        store.close()
    status = summary["status"] if not stop.requested else "incomplete"
    return SweepResult(
        out_dir=root,
        status=status,
        runs=summary["runs"],
        skipped=len(sweep.runs) - len(todo),
        orphans=tuple(orphans),
        summary=summary,
        table=table,
    )


def _executor(
    workers: int | None, scheduler: str | None, task_function: Callable[[RunTask], RunOutcome]
) -> Any:
    """The local pool, or the Dask cluster at ``scheduler``."""
    if scheduler is not None and workers is not None:
        raise SweepError("--workers is for local workers; with --scheduler the cluster's run")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers {workers} must be >= 1")
    if scheduler is not None:
        from covcomm.sweep.cluster import DaskExecutor

        return DaskExecutor(scheduler, function=task_function)
    return LocalExecutor(workers or default_workers(), function=task_function)


def _run_tasks(
    store: SweepStore,
    sweep: Sweep,
    plan: dict[str, Any],
    todo: list[Any],
    executor: Any,
    stop: StopFlag,
    progress: bool,
) -> dict[str, dict[str, Any]]:
    """Run the runs of ``todo``, committing each as it ends; returns every run's row."""
    root = store.root
    bar = _Progress(
        len(sweep.runs), len(sweep.runs) - len(todo), len(todo), sys.stderr if progress else None
    )
    tasks = [store.task(r, sweep.world) for r in todo]
    rows = aggregate.collect(root, plan)  # updated run by run as they end
    last_csv = [time.monotonic()]

    def on_done(task: RunTask, outcome: RunOutcome) -> None:
        store.commit(task, outcome)
        rows.update(aggregate.collect(root, plan, only={task.run_id}))
        bar.update(outcome)
        now = time.monotonic()
        if now - last_csv[0] > _CSV_EVERY_S:  # sweep.csv can be read while it runs
            text = aggregate.csv_text(aggregate.ordered(rows, plan), plan["grid_keys"])
            write_atomic(root / "sweep.csv", text)
            last_csv[0] = now

    try:
        executor.run(tasks, on_done, stop)
    finally:
        bar.close()
    return rows


def report_sweep(
    root: str | os.PathLike[str], out_dir: str | os.PathLike[str] | None = None
) -> list[Path]:
    """Aggregate the sweep directory ``root`` again (``sweep.csv``, ``summary.json``,
    ``table.md``) and draw its figures into ``out_dir`` (default ``root/figures``).

    Raises
    ------
    SweepError
        ``root`` is not a sweep directory, or a sweep is running in it.
    """
    root = Path(root)
    if not is_sweep_dir(root):
        raise SweepError(f"{root} is not a sweep directory (no plan.json and runs/)")
    plan = check_plan(read_json(root / PLAN), root / PLAN)
    store = SweepStore(root, flag="SWEEP_DIR")
    store.lock()
    try:
        figures_dir = Path(out_dir) if out_dir is not None else root / "figures"
        previous = read_json(root / "summary.json") or {}
        executor = previous.get("provenance", {}).get("executor")
        rows = aggregate.ordered(aggregate.collect(root, plan), plan)
        return _write_outputs(root, plan, rows, executor=executor, figures_dir=figures_dir)[2]
    finally:
        store.close()
