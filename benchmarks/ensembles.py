"""What the ensemble scripts share (``paper_claims.py``, ``realism.py``, ``comms_verdict.py``,
``comms_remedies.py``, ``verdict_table.py``, the ``bench_*.py`` scripts): the CPU's name for the
results, the shortened sweep file of their ``--quick`` smoke runs, and the generated regions of
the documents they fill."""

from __future__ import annotations

import platform
import re
from pathlib import Path

__all__ = ["cpu_model", "replace_region", "shortened_sweep"]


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
