"""A Dask distributed cluster as the sweep's workers (``covcomm sweep --scheduler tcp://…``).

Needs the ``dask`` extra (``pip install 'covcomm[dask]'``). Each run is one task
(`Client.submit` of `covcomm.sweep.task.execute_run`, ``pure=False``), collected with
`distributed.as_completed`; the client keeps as many runs on the cluster as it has worker
threads (re-read as workers come and go), so runs start in the sweep's order and a worker holds
only the run it executes. Dask's workers are persistent processes, so imports are paid once
per worker; their nannies start them with one BLAS/OpenMP thread, as the local pool does.

Worker death: the nanny restarts a worker process that dies, and the scheduler reschedules the
task it held on another worker, up to ``distributed.scheduler.allowed-failures`` times (Dask's
default 3, a setting of the scheduler); a run that kills every worker it lands on then comes
back as `distributed.KilledWorker` and is recorded as a failed run, and the sweep goes on.
Since a worker holds only the run it executes, no other run is suspected with it. An exception
inside the run never reaches Dask: `execute_run` returns it as a failed outcome.

Speed: a Dask worker runs the same runs more slowly than a local worker process; its
statistical profiler (``distributed.worker.profile.enabled``, on by default) samples every
thread's stack every 10 ms (measured: ``python benchmarks/bench_sweep.py``,
``docs/performance.md``). Start the workers of a sweep cluster with
``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False``; on one machine the local pool is the
better choice, Dask is for more machines than one.

Files: the workers write the runs straight into the sweep directory when they share its
filesystem, else the files come back with the outcome (`covcomm.sweep.task`).

Stopping: a stop request cancels every task not yet finished and the client disconnects; runs
already executing on the cluster go on there until they end (Dask does not interrupt a running
task) and their results are dropped — a resumed sweep redoes them.
"""

from __future__ import annotations

import importlib.metadata as md
import re
import socket
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from covcomm.sweep.local import StopFlag
from covcomm.sweep.spec import SweepError
from covcomm.sweep.task import RunOutcome, RunTask, execute_run

__all__ = ["DaskExecutor", "package_versions", "probe_scheduler"]

#: Packages whose versions the client and every worker must share for the runs to be the ones
#: this machine would compute.
CHECKED = ("covcomm", "numpy", "scipy", "shapely", "piqp", "qpsolvers", "mujoco")
_POLL_S = 0.1
#: A Dask handshake's first message is a few hundred bytes in one or a few frames; a length
#: or frame count beyond these is not Dask's protocol.
_HANDSHAKE_MAX_BYTES = 1 << 20
_HANDSHAKE_MAX_FRAMES = 64


def probe_scheduler(address: str, timeout_s: float) -> None:
    """Check that ``tcp://host:port`` speaks Dask's protocol before a client connects.

    A Dask scheduler (any Dask server) sends its handshake as soon as a connection is
    accepted: an 8-byte length, then the frame count (`distributed.comm.tcp`). Something else
    at the address — a web server, a listener that never answers — sends nothing or something
    else, and Dask's own client would wait for ever or read a text as a length (and try to
    allocate exabytes); here it is refused within ``timeout_s``.

    Raises
    ------
    SweepError
        Unreachable, silent for ``timeout_s``, closed without a word, or not Dask's framing.
    """
    scheme, _, rest = address.partition("://")
    if scheme != "tcp":  # tls:// and the others start with their own handshake
        return
    host, _, port = rest.rpartition(":")
    try:
        sock = socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s)
    except OSError as e:  # refused, unreachable, or no answer (TimeoutError)
        why = f"no answer within {timeout_s:g} s" if isinstance(e, TimeoutError) else e.strerror
        raise SweepError(f"--scheduler {address}: cannot connect: {why or e}") from None
    head = b""
    deadline = time.monotonic() + timeout_s
    with sock:
        try:
            while len(head) < 16 and (left := deadline - time.monotonic()) > 0:
                sock.settimeout(left)
                chunk = sock.recv(16 - len(head))
                if not chunk:
                    break
                head += chunk
        except TimeoutError:
            pass
        except OSError as e:
            raise SweepError(f"--scheduler {address}: {e.strerror or e}") from None
    if not head:
        raise SweepError(
            f"--scheduler {address} is not a Dask scheduler: it sent no handshake within "
            f"{timeout_s:g} s"
        )
    if len(head) < 16:
        raise SweepError(
            f"--scheduler {address} is not a Dask scheduler: it sent {head!r} and no handshake"
        )
    length, frames = struct.unpack("<QQ", head)
    if not (0 < length <= _HANDSHAKE_MAX_BYTES and 0 < frames <= _HANDSHAKE_MAX_FRAMES):
        raise SweepError(
            f"--scheduler {address} is not a Dask scheduler: it answered {head[:12]!r}, not "
            "Dask's handshake"
        )


def git_revision() -> str | None:
    """HEAD of the checkout this covcomm runs from (None for an installed copy)."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def package_versions() -> dict[str, str | None]:
    """Versions of the :data:`CHECKED` packages in this process (None: not installed), and
    ``covcomm git``: the revision of a covcomm checkout."""
    out: dict[str, str | None] = {}
    for pkg in CHECKED:
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    out["covcomm git"] = git_revision()
    return out


class DaskExecutor:
    """Runs tasks on the Dask cluster whose scheduler is at ``address`` (module docstring).

    Parameters
    ----------
    address : str
        ``tcp://host:port`` of the scheduler.
    function : callable
        What a worker calls on each task (default `covcomm.sweep.task.execute_run`).
    timeout_s : float
        For connecting and for the first worker to appear, s.

    Raises
    ------
    SweepError
        Dask not installed, the scheduler unreachable or not a Dask scheduler
        (:func:`probe_scheduler`), no worker, or a worker whose package
        versions (or covcomm checkout's git revision) differ from this process's: its runs
        would not be the ones this machine computes.
    """

    def __init__(
        self,
        address: str,
        *,
        function: Callable[[RunTask], RunOutcome] = execute_run,
        timeout_s: float = 10.0,
    ) -> None:
        try:
            from distributed import Client
        except ImportError:
            raise SweepError(
                "--scheduler needs Dask's distributed scheduler: pip install 'covcomm[dask]'"
            ) from None
        if not re.fullmatch(r"[a-z]+://[^\s/]+:\d+", address):
            raise SweepError(f"--scheduler {address} must be an address tcp://HOST:PORT")
        self.address = address
        self.function = function
        probe_scheduler(address, timeout_s)
        try:
            self.client = Client(address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError(f"--scheduler {address}: cannot connect: {e}") from None
        try:
            self._check_workers(timeout_s)
        except BaseException:
            self.client.close()
            raise

    def _check_workers(self, timeout_s: float) -> None:
        try:
            self.client.wait_for_workers(1, timeout=timeout_s)
        except TimeoutError:
            raise SweepError(f"--scheduler {self.address}: the cluster has no workers") from None
        try:
            versions = self.client.run(package_versions)
        except Exception as e:
            raise SweepError(
                f"--scheduler {self.address}: a worker cannot run covcomm: {type(e).__name__}: {e}"
            ) from None
        mine = package_versions()
        for worker, theirs in versions.items():
            for pkg, v in mine.items():
                if theirs.get(pkg) != v:
                    raise SweepError(
                        f"--scheduler {self.address}: worker {worker} has {pkg} "
                        f"{theirs.get(pkg)}, this machine {v}; install the same versions"
                    )

    def describe(self) -> str:
        n = len(self.client.scheduler_info().get("workers", {}))
        return f"dask {self.address}, {n} worker{'s' if n != 1 else ''}"

    def run(
        self,
        tasks: Iterable[RunTask],
        on_done: Callable[[RunTask, RunOutcome], None],
        stop: StopFlag,
    ) -> None:
        """Run every task (unless stopped), calling ``on_done`` here as each ends."""
        from distributed import as_completed

        pending = deque(tasks)
        running: dict[Any, RunTask] = {}
        done = as_completed(loop=self.client.loop)
        last_top_up = 0.0

        def top_up() -> None:
            # As many runs on the cluster as it has threads: a worker holds only the run it
            # executes, and runs start in the sweep's order.
            limit = max(1, sum(self.client.nthreads().values()))
            while pending and len(running) < limit:
                t = pending.popleft()
                f = self.client.submit(
                    self.function, t, key=f"covcomm-run-{t.staging[-8:]}", pure=False
                )
                running[f] = t
                done.add(f)

        while pending or running:
            if stop.requested:
                self.client.cancel(list(running))
                return
            now = time.monotonic()
            if now - last_top_up > 1.0:  # workers may have joined
                top_up()
                last_top_up = now
            if not done.has_ready():
                time.sleep(_POLL_S)
                continue
            future = next(done)
            task = running.pop(future)
            on_done(task, self._outcome(future, task))
            top_up()

    @staticmethod
    def _outcome(future: Any, task: RunTask) -> RunOutcome:
        from distributed import KilledWorker

        try:
            return future.result()
        except KilledWorker as e:
            n = e.allowed_failures + 1
            error = (
                f"worker process died running it (Dask KilledWorker: {n} "
                f"attempt{'s' if n != 1 else ''}, the last on {e.last_worker.address})"
            )
        except Exception as e:
            error = f"{type(e).__name__}: {' '.join(str(e).split())}"
        return RunOutcome(run_id=task.run_id, status="failed", error=error, worker="dask")

    def close(self) -> None:
        self.client.close()
