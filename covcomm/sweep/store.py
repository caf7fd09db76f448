"""The sweep directory: its layout, its lock, atomic commits of runs, and what resume skips.

::

    DIR/
      sweep.toml          the sweep file, verbatim
      plan.json           the sweep (grid, seeds, world) and every run: id, grid values, seed
      runs/<id>/          one ordinary run directory per run (scenario.toml, summary.json,
                          timeseries.npz, trace.rrd if enabled; no figures: covcomm report
                          DIR/runs/<id> draws them); a run that failed also has failure.json
      sweep.csv           one row per run        (covcomm.sweep.aggregate)
      summary.json        statistics per grid point
      table.md            median [min–max] per grid point of the headline metrics
      figures/            covcomm.sweep.figures
      .staging/           runs being written (emptied when a sweep starts)
      .lock               held while a sweep or a report works on DIR

A run is written into ``.staging/<id>-<random>/`` and renamed to ``runs/<id>/`` when it ends:
a run directory appears whole or not at all, whatever kills the sweep (a run stopped before it
wrote its summary is not committed at all). A run is *finished* when
``runs/<id>/summary.json`` has status ``"complete"`` (`covcomm.sweep.task.run_status`) and there
is no ``failure.json``; re-running the sweep skips exactly those, and redoes failed, interrupted
and missing runs (a half-written run never left ``.staging``). A finished run whose scenario is
not the one the sweep file now gives is an error: a sweep directory never mixes scenarios.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

from covcomm.sweep.spec import PlannedRun, Sweep, SweepError
from covcomm.sweep.task import TOKEN_FILE, RunOutcome, RunTask, run_status

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock
    fcntl = None  # type: ignore[assignment]

__all__ = [
    "SweepStore",
    "check_plan",
    "is_sweep_dir",
    "read_json",
    "run_state",
    "write_atomic",
]

PLAN = "plan.json"
FAILURE = "failure.json"


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (never half-written)."""
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def read_json(path: Path) -> dict[str, Any] | None:
    """The JSON object at ``path``, or None if it is missing or unreadable."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def is_sweep_dir(path: Path) -> bool:
    """True for a directory a sweep wrote (it has ``plan.json`` and ``runs/``)."""
    return (path / PLAN).is_file() and (path / "runs").is_dir()


def run_state(run_dir: Path) -> str:
    """``"complete"``, ``"failed"``, ``"interrupted"`` or ``"missing"`` for a run directory."""
    if not run_dir.is_dir():
        return "missing"
    if (run_dir / FAILURE).exists():
        return "failed"
    summary = read_json(run_dir / "summary.json")
    if summary is None:
        return "failed" if any(run_dir.iterdir()) else "missing"
    return run_status(summary)


class SweepStore:
    """A sweep directory opened for a sweep: locked, checked against the sweep, staging ready.

    Use as a context manager (the lock is released on exit).
    """

    def __init__(self, root: Path, *, flag: str = "--out") -> None:
        self.root = Path(root)
        self.flag = flag
        self.runs = self.root / "runs"
        self.staging = self.root / ".staging"
        self._lock: Any = None
        self.token = ""

    # ------------------------------------------------------------------ opening

    def lock(self) -> None:
        """Take the directory's lock, or raise SweepError if another process holds it."""
        self.root.mkdir(parents=True, exist_ok=True)
        if fcntl is None:  # pragma: no cover
            return
        fh = open(self.root / ".lock", "a")  # noqa: SIM115 - held until close()
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise SweepError(
                f"{self.flag} {self.root}: another covcomm sweep or report is working on it"
            ) from None
        self._lock = fh

    def open_for(self, sweep: Sweep) -> None:
        """Check the directory against ``sweep``, lock it, write ``sweep.toml`` and
        ``plan.json``, and empty the staging area.

        Raises
        ------
        SweepError
            The directory is a file, a non-empty directory that is not a sweep directory,
            locked, or holds a finished run of a different scenario.
        """
        root = self.root
        if root.exists() and not root.is_dir():
            raise SweepError(f"{self.flag} {root} exists and is not a directory")
        if root.is_dir() and any(root.iterdir()) and not is_sweep_dir(root):
            raise SweepError(
                f"{self.flag} {root} exists and is not a sweep directory; choose a new directory"
            )
        self.lock()
        self.check_finished(sweep)
        self.runs.mkdir(exist_ok=True)
        if self.staging.exists():
            shutil.rmtree(self.staging, ignore_errors=True)
        self.staging.mkdir(exist_ok=True)
        self.token = secrets.token_hex(16)
        (self.staging / TOKEN_FILE).write_text(self.token)
        write_atomic(root / "sweep.toml", sweep.text)
        write_atomic(root / PLAN, json.dumps(plan_json(sweep), indent=2) + "\n")

    def check_finished(self, sweep: Sweep) -> None:
        """Every finished run of ``sweep`` in the directory has the scenario the sweep gives."""
        from covcomm.scenario import ScenarioError, from_dict, to_dict

        for run in sweep.runs:
            d = self.runs / run.id
            if run_state(d) != "complete":
                continue
            try:
                done = from_dict(tomllib.loads((d / "scenario.toml").read_text()))
            except (OSError, ValueError, ScenarioError):
                done = None  # unreadable: treated as different
            if done is not None and run.scenario.world is None:
                done = replace(done, world=None)  # a run directory records its world
            summary = read_json(d / "summary.json") or {}
            if done == run.scenario and summary.get("world", sweep.world) == sweep.world:
                continue
            what = "an unreadable scenario.toml"
            if done is not None:
                what = f"world {summary.get('world')}"
                a, b = _flat(to_dict(done)), _flat(to_dict(run.scenario))
                for key in sorted(a.keys() | b.keys()):
                    if a.get(key) != b.get(key):
                        what = f"{key}={a.get(key)!r} (the sweep file now gives {b.get(key)!r})"
                        break
            raise SweepError(
                f"{self.flag} {self.root}: finished run {run.id} has {what}; use a new "
                f"directory or delete {d}"
            )

    def close(self) -> None:
        """Release the lock; remove the staging area if nothing is left in it."""
        if self.staging.is_dir() and [p.name for p in self.staging.iterdir()] == [TOKEN_FILE]:
            shutil.rmtree(self.staging, ignore_errors=True)
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def __enter__(self) -> SweepStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ runs

    def todo(self, sweep: Sweep) -> list[PlannedRun]:
        """The runs of ``sweep`` that are not finished."""
        return [r for r in sweep.runs if run_state(self.runs / r.id) != "complete"]

    def orphans(self, sweep: Sweep) -> list[str]:
        """Run directories under ``runs/`` that ``sweep`` does not plan (left as they are)."""
        planned = {r.id for r in sweep.runs}
        if not self.runs.is_dir():
            return []
        return sorted(p.name for p in self.runs.iterdir() if p.name not in planned)

    def task(self, run: PlannedRun, world: str) -> RunTask:
        """The task of ``run`` with a fresh staging directory name."""
        from covcomm.scenario import dump_toml

        staging = self.staging.resolve() / f"{run.id}-{secrets.token_hex(4)}"
        return RunTask(
            run_id=run.id,
            scenario_toml=dump_toml(run.scenario),
            world=world,
            staging=str(staging),
            token=self.token,
        )

    def commit(
        self, task: RunTask, outcome: RunOutcome, *, exit_info: str | None = None
    ) -> Path | None:
        """Move the task's staging directory to ``runs/<id>/`` (replacing an unfinished one),
        writing the files an outcome carries and, for a failed run, ``failure.json``.

        A run that did not fail and left no ``summary.json`` (a worker stopped before its run
        began, or killed in the middle) has nothing to say: its staging directory is removed
        and nothing is committed (None), so ``runs/`` never holds an empty or speechless run
        directory; a resumed sweep redoes it.
        """
        staging = Path(task.staging)
        summary_there = (staging / "summary.json").is_file() or "summary.json" in (
            outcome.files or {}
        )
        if outcome.status != "failed" and not summary_there:
            shutil.rmtree(staging, ignore_errors=True)
            return None
        staging.mkdir(parents=True, exist_ok=True)
        if outcome.files:
            for name, data in outcome.files.items():
                target = staging / name
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(data)
        if outcome.status == "failed":
            failure = {
                "status": "failed",
                "error": outcome.error,
                "worker": outcome.worker,
                "traceback": outcome.traceback,
            }
            (staging / FAILURE).write_text(json.dumps(failure, indent=2) + "\n")
        final = self.runs / task.run_id
        if final.exists():
            old = self.staging / f"{task.run_id}-old-{secrets.token_hex(4)}"
            os.replace(final, old)
            shutil.rmtree(old, ignore_errors=True)
        os.replace(staging, final)
        return final


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def plan_json(sweep: Sweep) -> dict[str, Any]:
    """``plan.json``: the sweep and its runs (what ``covcomm report DIR`` reads)."""
    return {
        "format": 1,
        "sweep": sweep.describe(),
        "grid_keys": list(sweep.grid_keys),
        "runs": [
            {"id": r.id, "point": r.point, "grid": dict(r.grid), "seed": r.seed} for r in sweep.runs
        ],
    }


def check_plan(plan: dict[str, Any] | None, path: Path) -> dict[str, Any]:
    """``plan`` as read from ``path`` (``plan.json``), checked to have the shape
    :func:`plan_json` writes.

    Raises
    ------
    SweepError
        Unreadable, or a field of the wrong type (named, with its value).
    """
    if plan is None:
        raise SweepError(f"{path}: unreadable sweep plan")

    def bad(field: str, value: Any, want: str) -> SweepError:
        return SweepError(f"{path}: {field} = {json.dumps(value)[:40]} must be {want}")

    def need(field: str, value: Any, kind: type | tuple[type, ...], want: str) -> None:
        if not isinstance(value, kind) or isinstance(value, bool):
            raise bad(field, value, want)

    for key in ("runs", "grid_keys", "sweep"):
        if key not in plan:
            raise SweepError(f"{path}: unreadable sweep plan (no {key})")
    need("runs", plan["runs"], list, "an array of runs")
    need("grid_keys", plan["grid_keys"], list, "an array of scenario keys")
    for i, k in enumerate(plan["grid_keys"]):
        need(f"grid_keys[{i}]", k, str, "a string")
    sweep = plan["sweep"]
    need("sweep", sweep, dict, "an object")
    need("sweep.grid", sweep.get("grid"), dict, "an object")
    for k, values in sweep["grid"].items():
        need(f"sweep.grid.{k}", values, list, "an array of values")
    need("sweep.seeds", sweep.get("seeds"), list, "an array of seeds")
    need("sweep.world", sweep.get("world"), str, "a string")
    for i, run in enumerate(plan["runs"]):
        need(f"runs[{i}]", run, dict, "an object")
        for key, kind, want in (
            ("id", str, "a string"),
            ("point", str, "a string"),
            ("seed", int, "an integer"),
            ("grid", dict, "an object"),
        ):
            need(f"runs[{i}].{key}", run.get(key), kind, want)
    return plan
