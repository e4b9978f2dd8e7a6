"""Worker-process hygiene: workers die with their parent; stale temporaries are swept, never replayed.

A SIGKILLed batch parent runs no clean-up of its own, so everything here works
from the other side (shared/NOTES.md: a killed ``concurrent.futures`` parent
left its forkserver, workers and resource tracker running for minutes):

* :func:`die_with_parent` -- a pool ``initializer``. It asks the kernel for
  SIGTERM when the worker's parent dies (``prctl(PR_SET_PDEATHSIG)`` through
  ctypes; with the ``forkserver`` start method that parent is the fork server)
  and watches the *batch* process itself (a ``pidfd`` where the kernel has one,
  else polling): when it is gone, the worker is terminated and, when its
  parent is the fork server of that batch, so is the fork server. The
  resource tracker then sees its last pipe close and exits by itself.
  SIGTERM raises :class:`SystemExit` in the worker, so a trial's ``finally``
  blocks still remove its temporary files.
* :func:`is_temporary` -- the name pattern of :func:`assistdlo.files.atomic_path`
  (``.<name>.<random>.tmp<suffix>``) and of ``.partial`` recordings: a folder
  scan must never take these for trials.
* :func:`remove_stale_temporaries` -- removes such temporaries older than an
  age (0 while :func:`folder_lock` is held: no other writer can own them).
  ``.partial`` recordings are data and are never removed.
* :func:`folder_lock` -- one batch per output folder (``flock``), so the sweep
  cannot race another live batch.

>>> is_temporary(".trial_01.mcap.k3j_x9ab.tmp.mcap"), is_temporary("trial_01.mcap")
(True, False)
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from assistdlo.errors import InputError
from assistdlo.files import ATOMIC_TMP_RE

__all__ = ["PR_SET_PDEATHSIG", "die_with_parent", "folder_lock", "is_temporary",
           "remove_stale_temporaries", "set_parent_death_signal", "worker_init"]

#: linux/prctl.h
PR_SET_PDEATHSIG = 1

#: ``.<target name>.<mkstemp's 8 random characters>.tmp<suffix>`` (assistdlo.files.atomic_path)
_ATOMIC_TMP = ATOMIC_TMP_RE
#: a recording still being written, or whose writer died (assistdlo.online.record)
_PARTIAL = ".partial"
#: the lock file of :func:`folder_lock`
LOCK_NAME = ".assistdlo.lock"


def set_parent_death_signal(sig: int = signal.SIGTERM) -> bool:
    """``prctl(PR_SET_PDEATHSIG, sig)``: the kernel sends ``sig`` when the parent thread exits.

    Returns False where there is no such call (not Linux); the watchdog of
    :func:`die_with_parent` still works there.
    """
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG) failed: {os.strerror(err)}")
    return True


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _wait_for_exit(pid: int, poll_s: float) -> None:
    """Block until process ``pid`` is gone (pidfd: woken by the kernel; else polling)."""
    pidfd = None
    if hasattr(os, "pidfd_open"):
        try:
            pidfd = os.pidfd_open(pid)
        except OSError:
            pidfd = None
    if pidfd is not None:
        import select

        try:
            select.select([pidfd], [], [])
        finally:
            os.close(pidfd)
        return
    while _alive(pid):
        time.sleep(poll_s)


def _on_term(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def die_with_parent(batch_pid: int, grace_s: float = 5.0, poll_s: float = 0.5) -> None:
    """Pool initializer: this worker (and its fork server) end when process ``batch_pid`` ends.

    Use as ``ProcessPoolExecutor(..., initializer=die_with_parent, initargs=(os.getpid(),))``
    (wrap it when the pool has its own initializer).

    Parameters
    ----------
    batch_pid : int
        The process that owns the pool (``os.getpid()`` where the pool is made).
    grace_s : float
        After SIGTERM, a worker still running this long later is ended with ``os._exit``.
    poll_s : float
        Polling period where ``pidfd_open`` is not available (s).
    """
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_term)
    set_parent_death_signal(signal.SIGTERM)
    parent = os.getppid()
    if not _alive(batch_pid) or parent == 1:
        os._exit(1)  # the batch died before this worker started

    def watch() -> None:
        _wait_for_exit(batch_pid, poll_s)
        ppid = os.getppid()
        if ppid not in (1, batch_pid):
            # our parent is the batch's fork server (forkserver start method): it would
            # fork workers for nobody; it has no clean-up of its own to run
            with contextlib.suppress(OSError):
                os.kill(ppid, signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace_s)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watchdog", daemon=True).start()


def worker_init(batch_pid: int, then: Callable[[], None] | None = None) -> None:
    """:func:`die_with_parent`, then the pool's own initializer ``then`` (a module-level function).

    The one-line form for an existing pool: ``ProcessPoolExecutor(..., initializer=worker_init,
    initargs=(os.getpid(), _worker_init))``.
    """
    die_with_parent(batch_pid)
    if then is not None:
        then()


def is_temporary(path: str | Path) -> bool:
    """True for an atomic-write temporary or a ``.partial`` recording (never a trial)."""
    name = Path(path).name
    return bool(_ATOMIC_TMP.match(name)) or name.endswith(_PARTIAL)


def remove_stale_temporaries(folder: str | Path, min_age_s: float,
                             now: float | None = None) -> list[Path]:
    """Remove atomic-write temporaries directly in ``folder`` not modified for ``min_age_s``.

    ``.partial`` recordings are kept (they hold recoverable data), and so is
    anything that does not match the temporary pattern.

    Returns
    -------
    list of Path
        What was removed (sorted).
    """
    folder = Path(folder)
    if not min_age_s >= 0:
        raise InputError(f"min_age_s must be >= 0 seconds, got {min_age_s!r}")
    now = time.time() if now is None else now
    removed = []
    try:
        entries = sorted(folder.iterdir())
    except FileNotFoundError:
        return []
    for p in entries:
        if not _ATOMIC_TMP.match(p.name):
            continue
        try:
            age = now - p.lstat().st_mtime
        except FileNotFoundError:
            continue
        if age < min_age_s:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
        removed.append(p)
    return removed


@contextlib.contextmanager
def folder_lock(folder: str | Path) -> Iterator[Path]:
    """Hold an exclusive ``flock`` on ``folder/.assistdlo.lock`` (released when the process dies).

    Raises
    ------
    InputError
        Another process holds it (another batch writes to the same folder).
    """
    import fcntl

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EWOULDBLOCK, errno.EACCES):
                raise InputError(f"{folder}: another batch is writing to this folder "
                                 f"(it holds {path}); wait for it or choose another --out") from err
            raise
        yield path
    finally:
        os.close(fd)
