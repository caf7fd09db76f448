"""Ctrl-C and SIGTERM while a process owns a run directory: always a clean end.

Inside ``with Interrupts() as interrupts:`` SIGINT and SIGTERM are alike, and what a signal
does depends on the phase the run is in:

- **held** (the default: claiming the run directory, building the summary, the last writes):
  the signal is only noted in :attr:`Interrupts.requested`; nothing is raised, so no code
  outside a phase that expects an interrupt can ever be cut short;
- **raising** (set-up, figures; :meth:`Interrupts.raising`): ``KeyboardInterrupt`` at once,
  or at the phase's entry for a signal noted before it;
- **deferred** (the loop, and its sinks finishing; :meth:`Interrupts.deferred`): the first
  signal is noted and the loop ends at the next step boundary
  (:meth:`Interrupts.raise_if_requested`, asked after every step's sinks), so every output holds
  the same steps; a second signal raises at once.

The handler drops back to *held* before it raises, so once an interrupt is on its way nothing
more is raised: the code that catches it (and builds the summary) runs held, whatever arrives
next. Only the main thread can own signal handlers; elsewhere every phase is a no-op. A SIGINT
the process was told to ignore (a worker of a sweep) stays ignored.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType, TracebackType

__all__ = ["Interrupts", "Terminated"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_HELD, _RAISING, _DEFERRED = "held", "raising", "deferred"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C."""


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _interrupt(signum: int) -> KeyboardInterrupt:
    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


class Interrupts:
    """The handlers of SIGINT and SIGTERM inside ``with Interrupts() as interrupts:``.

    Attributes
    ----------
    requested : int or None
        The first signal received (None: none), whatever the phase.
    """

    def __init__(self) -> None:
        self.requested: int | None = None
        self._mode = _HELD
        self._previous: dict[int, object] = {}

    def __enter__(self) -> Interrupts:
        if _main_thread():
            for s in _SIGNALS:
                previous = signal.getsignal(s)
                if s == signal.SIGINT and previous is signal.SIG_IGN:
                    continue
                self._previous[s] = previous
                signal.signal(s, self._handle)
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for s, previous in self._previous.items():
            signal.signal(s, previous)  # type: ignore[arg-type]
        self._previous.clear()

    def _handle(self, signum: int, frame: FrameType | None) -> None:  # noqa: ARG002
        first = self.requested is None
        if first:
            self.requested = signum
        if self._mode == _RAISING or (self._mode == _DEFERRED and not first):
            self._mode = _HELD  # one interrupt on its way: the handler raises no other
            raise _interrupt(signum)

    @contextmanager
    def _phase(self, mode: str) -> Iterator[None]:
        self._mode = mode
        try:
            yield
        finally:
            self._mode = _HELD

    @contextmanager
    def raising(self) -> Iterator[None]:
        """Inside, a signal raises ``KeyboardInterrupt`` at once; one noted before raises on
        entry."""
        with self._phase(_RAISING):
            if self.requested is not None:
                self._mode = _HELD
                raise _interrupt(self.requested)
            yield

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Inside, the first signal is only noted (see :meth:`raise_if_requested`); a second
        raises at once."""
        with self._phase(_DEFERRED):
            yield

    def raise_if_requested(self) -> None:
        """Raise the noted signal as ``KeyboardInterrupt`` (a step boundary)."""
        if self.requested is not None:
            self._mode = _HELD
            raise _interrupt(self.requested)
