"""What the ensemble scripts share (``paper_claims.py``, ``realism.py``, ``comms_verdict.py``,
``generalisation.py``, ``robust_verdict.py``,
``comms_remedies.py``, ``verdict_table.py``, the ``bench_*.py`` scripts): the CPU's name for the
results, the shortened sweep file of their ``--quick`` smoke runs, running a sweep file and
reading its complete runs, and the generated regions of the documents they fill."""

from __future__ import annotations

import json
import platform
import re
import subprocess
import tomllib
from pathlib import Path
from typing import Any

__all__ = ["complete_runs", "cpu_model", "replace_region", "run_sweep", "shortened_sweep"]

ROOT = Path(__file__).resolve().parents[1]


def run_sweep(path: Path, out: Path, *, workers: int = 1) -> None:
    """``covcomm sweep PATH --out OUT --workers N --quiet`` from the repository's root, the
    command printed first; a sweep with failed runs does not stop the caller (they are
    recorded in its directory, and a later call resumes it)."""
    cmd = ["covcomm", "sweep", str(path), "--out", str(out), "--workers", str(workers)]
    print("+", " ".join(cmd), flush=True)
    subprocess.run([*cmd, "--quiet"], check=False, cwd=ROOT)


def complete_runs(sweep_dir: Path) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """The complete runs under ``sweep_dir/runs``, by name: (run id, summary, resolved
    scenario); runs without both files, or not ``complete``, are left out."""
    out = []
    runs = sweep_dir / "runs"
    for d in sorted(runs.iterdir()) if runs.is_dir() else ():
        try:
            summary = json.loads((d / "summary.json").read_text())
            scenario = tomllib.loads((d / "scenario.toml").read_text())
        except (OSError, ValueError):
            continue
        if summary.get("status") == "complete":
            out.append((d.name, summary, scenario))
    return out


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def shortened_sweep(path: Path, into: Path, *, seeds: int, duration_s: float) -> Path:
    """A copy of the sweep file ``path`` in the folder ``into`` with ``seeds`` seeds of
    ``duration_s`` each (the same grid and settings): what ``--quick`` runs."""
    text = re.sub(r"(?m)^duration_s = .*\n", "", path.read_text())
    text, found = re.subn(
        r"(?m)^seeds = .*$", f"seeds = {seeds}\nduration_s = {duration_s}", text, count=1
    )
    if not found:
        raise ValueError(f"{path}: no top-level seeds = ... line to shorten")
    short = into / path.name
    short.write_text(text)
    return short


def replace_region(path: Path, name: str, body: str) -> None:
    """Replace what stands between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` in the
    file ``path`` with ``body`` (the rest of the file is left as it is).

    Raises
    ------
    SystemExit
        The file does not hold each marker exactly once.
    """
    text = path.read_text(encoding="utf-8")
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    if text.count(start) != 1 or text.count(end) != 1:
        raise SystemExit(f"{path} must hold the markers {start} and {end} once each")
    i, j = text.index(start) + len(start), text.index(end)
    path.write_text(text[:i] + "\n" + body.rstrip("\n") + "\n" + text[j:], encoding="utf-8")
