"""Run directories: claimed atomically, replaced only when asked, released when done.

A run directory belongs to one run from the moment it is claimed: :func:`claim` creates it
(``mkdir``, atomic) or, if it exists and is empty, creates the lock file ``.covcomm.lock`` in it
with ``O_EXCL`` (atomic too), so two runs can never write into one directory. The lock holds the
owner's pid, host and process start time and is removed by :func:`release` once the run's
summary is written; a directory left locked was abandoned by a killed process (SIGKILL, a power
loss). A lock whose owner is gone from this host (no such pid, or a pid since reused by a process
started later) is stale: ``--force`` takes such a directory over; a live owner, or one on another
host, is always refused. :func:`default_run_dir` claims a fresh directory under a root with a
name that cannot collide.

The lock also reserves room for the summary: it is allocated :data:`RESERVE_BYTES` long, and
:func:`unreserve` gives that room back just before the summary is written, so a run that filled
its file system can still say so in ``summary.json``.
"""

from __future__ import annotations

import errno
import os
import resource
import shutil
import socket
from datetime import datetime
from pathlib import Path

__all__ = [
    "LOCK_NAME",
    "RunDirError",
    "check_claimable",
    "claim",
    "claimed",
    "default_run_dir",
    "is_run_dir",
    "release",
    "unreserve",
]

LOCK_NAME = ".covcomm.lock"
#: Bytes the lock file reserves on disk for the run's ``summary.json`` (about 4 kB plus 24
#: bytes per robot: 250 kB for 10 000 robots).
RESERVE_BYTES = 1 << 20
#: Files whose presence makes a directory a covcomm run directory (for ``--force``).
_MARKERS = ("scenario.toml", "summary.json", "timeseries.npz", LOCK_NAME)


#: The run directories this process claimed, in order (see :func:`claimed`).
_CLAIMED: list[Path] = []


def claimed() -> tuple[Path, ...]:
    """The run directories this process has claimed so far (released or not): what a late
    interrupt's message must speak of."""
    return tuple(_CLAIMED)


class RunDirError(ValueError):
    """A run directory that cannot be claimed (the message names it and why)."""


def is_run_dir(path: Path) -> bool:
    """True if ``path`` holds any file a run writes (so ``--force`` may replace it)."""
    return any((Path(path) / m).exists() for m in _MARKERS)


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def check_claimable(path: Path, *, force: bool = False) -> None:
    """The cheap early check of :func:`claim`, changing nothing (the claim itself is atomic
    and checks again).

    Raises
    ------
    RunDirError
        ``path`` is a file, a dangling link or a link loop, not empty (without ``force``), not a
        run directory (with ``force``), locked, or its nearest existing ancestor is not a
        writable directory.
    """
    path = Path(path)
    try:
        if path.is_symlink() or (path.exists() and not path.is_dir()):
            if not path.is_dir():
                raise RunDirError(f"--out {path} {_not_a_directory(path)}")
        parent = path
        while not parent.is_symlink() and not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise RunDirError(f"--out {path}: {parent} {_not_a_directory(parent)}")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise RunDirError(f"--out {path}: {parent} is not writable")
        if path.is_dir() and any(path.iterdir()):
            if not force:
                _refuse_locked(path, force=False)
                raise RunDirError(
                    f"--out {path} exists and is not empty; choose a new directory or add --force"
                )
            if not is_run_dir(path):
                raise RunDirError(
                    f"--out {path} is not a run directory; --force replaces only those"
                )
            _refuse_locked(path, force=True)
    except OSError as e:  # a name too long, a file system that refuses to say
        raise RunDirError(f"--out {path}: {_why(e)}") from None


def claim(path: Path, *, force: bool = False) -> Path:
    """Make ``path`` this process's run directory and lock it.

    Parameters
    ----------
    path : Path
        Absent (created, with its parents) or an empty directory.
    force : bool
        Replace an existing run directory (one holding a run's files) first. A directory that
        is not a run directory is never deleted.

    Returns
    -------
    Path
        The lock file.

    Raises
    ------
    RunDirError
        The path is a file, is not empty (without ``force``), is locked by another run, is not
        a run directory (with ``force``), or cannot be created (permissions, a read-only or
        virtual file system, a dangling symlink or a symlink loop, a name too long).
    """
    path = Path(path)
    if force and path.is_dir() and any(path.iterdir()):
        if not is_run_dir(path):
            raise RunDirError(f"--out {path} is not a run directory; --force replaces only those")
        _refuse_locked(path, force=True)
        try:
            shutil.rmtree(path)
        except OSError as e:
            raise RunDirError(f"--out {path}: cannot replace it: {_why(e)}") from None
    try:
        path.mkdir(parents=True)
    except FileExistsError:
        if not path.is_dir():
            raise RunDirError(f"--out {path} {_not_a_directory(path)}") from None
    except OSError as e:
        raise RunDirError(f"--out {path}: cannot create the directory: {_why(e)}") from None
    lock = path / LOCK_NAME
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        raise _in_use(path) from None
    except OSError as e:
        raise RunDirError(f"--out {path}: cannot write in it: {_why(e)}") from None
    try:
        with os.fdopen(fd, "w") as f:
            f.write(_owner_line())
            f.flush()
            _reserve(f.fileno())
    except OSError as e:
        lock.unlink(missing_ok=True)
        raise RunDirError(f"--out {path}: cannot write in it: {_why(e)}") from None
    others = [p.name for p in path.iterdir() if p.name != LOCK_NAME]
    if others:
        lock.unlink()
        raise RunDirError(
            f"--out {path} exists and is not empty ({', '.join(sorted(others)[:3])}"
            f"{', …' if len(others) > 3 else ''}); choose a new directory or add --force"
        )
    _CLAIMED.append(path)
    return lock


def _reserve(fd: int) -> None:
    """Allocate :data:`RESERVE_BYTES` to the open lock file (its text, then zero bytes), or
    1/16 or 1/64 of it where the file system or the file-size limit allow no more; nothing on a
    file system that cannot allocate ahead."""
    size = os.fstat(fd).st_size
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]  # past it, SIGXFSZ
    cap = RESERVE_BYTES if limit == resource.RLIM_INFINITY else min(RESERVE_BYTES, limit)
    for n in (cap, cap // 16, cap // 64):
        if n <= size:
            return
        try:
            os.posix_fallocate(fd, 0, n)
            return
        except OSError:
            os.ftruncate(fd, size)


def unreserve(lock: Path) -> None:
    """Give back the room the lock reserved (it keeps its text and stays a lock)."""
    lock = Path(lock)
    try:
        text = lock.read_bytes().split(b"\0", 1)[0]
        os.truncate(lock, len(text))
    except OSError:
        pass


def _start_time(pid: int) -> str | None:
    """When process ``pid`` started (clock ticks since boot, Linux's ``/proc``), None if there
    is no such process or no ``/proc``."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[19]


def _owner_line() -> str:
    pid = os.getpid()
    return f"{pid} {socket.gethostname()} {_start_time(pid) or '-'}\n"


def _owner(lock: Path) -> tuple[str, str | None, str | None]:
    """(pid, host, start time) of a lock's owner as written (``"?"``: unreadable)."""
    try:
        text = lock.read_bytes().split(b"\0", 1)[0].decode("utf-8", "replace")
    except OSError:
        return "?", None, None
    fields = text.split()
    pid = fields[0] if fields else "?"
    host = fields[1] if len(fields) > 1 else None
    start = fields[2] if len(fields) > 2 and fields[2] != "-" else None
    return pid, host, start


def _gone(pid: str, host: str | None, start: str | None) -> bool:
    """True when the owner is known to be gone: on this host, and no process has its pid, or
    the one that has it started at another time (the pid was reused)."""
    if host != socket.gethostname() or not pid.isdigit():
        return False
    n = int(pid)
    if n == os.getpid():
        return False
    try:
        os.kill(n, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # another user's live process
        pass
    now = _start_time(n)
    return start is not None and now is not None and now != start


def _not_a_directory(path: Path) -> str:
    """Why an existing ``path`` cannot be a run directory."""
    if path.is_symlink():
        try:
            path.resolve(strict=True)
        except RuntimeError:  # Python < 3.13 reports a loop so
            return "is a symbolic link loop"
        except OSError as e:
            return (
                "is a symbolic link loop"
                if e.errno == errno.ELOOP
                else "is a dangling symbolic link"
            )
    return "exists and is not a directory"


def _refuse_locked(path: Path, *, force: bool) -> None:
    """Refuse a locked directory, unless ``force`` and its owner is gone from this host."""
    lock = path / LOCK_NAME
    if not lock.exists():
        return
    pid, host, start = _owner(lock)
    if not _gone(pid, host, start):
        raise _in_use(path)
    if not force:
        raise RunDirError(
            f"--out {path} was left locked by a run that is gone (pid {pid} on this host has "
            "ended); add --force to replace it"
        )


def _in_use(path: Path) -> RunDirError:
    lock = path / LOCK_NAME
    pid, host, _ = _owner(lock)
    if host is not None and host != socket.gethostname():
        where = f"pid {pid} on host {host}; if that process is gone, delete {lock}"
    else:
        where = (
            f"pid {pid}, still running"
            if host is not None
            else (f"pid {pid}; if that process is gone, delete {lock}")
        )
    return RunDirError(f"--out {path} is in use by another run ({where})")


def release(lock: Path) -> None:
    """Remove the lock (a missing one is fine)."""
    try:
        Path(lock).unlink()
    except FileNotFoundError:
        pass


def default_run_dir(root: Path, name: str, world: str, *, force: bool = False) -> tuple[Path, Path]:
    """Claim ``root/<name>-<world>-<YYYYmmdd-HHMMSS>`` (``-2``, ``-3``, … if taken).

    Every candidate is claimed with an exclusive ``mkdir``, so concurrent runs of the same
    scenario started in the same second get different directories.

    Returns
    -------
    (directory, lock)
    """
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = f"{name}-{world}-{stamp}"
    root = Path(root)
    for n in range(1, 10_000):
        path = root / (base if n == 1 else f"{base}-{n}")
        try:
            root.mkdir(parents=True, exist_ok=True)
            path.mkdir()
        except FileExistsError:
            continue
        except OSError as e:
            if e.errno == errno.ENAMETOOLONG:
                raise RunDirError(f"run directory name {path.name!r} is too long") from None
            raise RunDirError(f"cannot create {path}: {_why(e)}") from None
        return path, claim(path, force=force)
    raise RunDirError(f"{root}: 9 999 run directories named {base}-*; clean up")
