"""A one-line progress bar on stderr: simulated time, H/∫φ and the real-time factor."""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    from covcomm.loop import RunStatus, Simulation, StepRecord

__all__ = ["ProgressSink"]


class ProgressSink:
    """Redraws the bar at most every ``interval_s`` of wall time.

    Parameters
    ----------
    total_s : float, s
        Simulated time the bar counts up to.
    stream : text stream
        Default ``sys.stderr``.
    interval_s : float, s
        Minimum wall time between redraws.
    """

    name = "progress"

    def __init__(
        self, total_s: float, *, stream: TextIO | None = None, interval_s: float = 0.2
    ) -> None:
        self.total = float(total_s)
        self.stream = stream
        self.interval_s = float(interval_s)

    def start(self, sim: Simulation) -> None:
        self._dt = sim.control_period_s
        self._phi_mass = sim.phi_mass
        self._start = time.perf_counter()
        self._last = 0.0
        self._drawn = False

    def on_step(self, record: StepRecord) -> None:
        now = time.perf_counter()
        if now - self._last < self.interval_s or record.scored is None:
            return
        self._last = now
        t = (record.k + 1) * self._dt
        frac = min(1.0, t / self.total) if self.total > 0 else 1.0
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        rate = t / max(now - self._start, 1e-9)
        ratio = record.scored.coverage.coverage / self._phi_mass
        out = self.stream or sys.stderr
        out.write(
            f"\r[{bar}] {100 * frac:5.1f}%  t={t:7.2f}/{self.total:.0f} s  "
            f"H/∫φ={ratio:.4f}  {rate:5.2f}× real time"
        )
        out.flush()
        self._drawn = True

    def finish(self, sim: Simulation, status: RunStatus) -> dict[str, Any]:
        if self._drawn:
            out = self.stream or sys.stderr
            out.write("\n")
            out.flush()
        return {}
