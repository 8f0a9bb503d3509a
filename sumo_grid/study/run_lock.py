"""One writer per run folder: ``RUN/run.lock``, held for the whole run.

The lock file holds who writes the folder (process id, host, start time, the run's config
fingerprint) and is locked with ``flock`` while the run lasts. A second run into the same
folder finds it locked and is refused with one line naming the first. The kernel drops the
``flock`` when its process dies, however it dies (kill -9 included), so a lock file left
behind by a dead process of this host is taken over with a warning. A lock file left by a
process of another host is refused (this host cannot tell whether that process still
runs) with the remedy: delete the file once that run is gone.

``no_writer`` keeps runs out of a folder while something else reads it whole (a carry
being packed or unpacked), without taking the lock over.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import socket
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sumo_grid.study.layout import RunLayout

LOCK = RunLayout(Path()).lock.name
"""The lock file's name in a run folder (``RunLayout.lock``)."""


class RunLockedError(RuntimeError):
    """The run folder is being written by another run (``holder``: who, in words)."""

    def __init__(self, message: str, holder: str = "another process") -> None:
        super().__init__(message)
        self.holder = holder


class StaleLockWarning(UserWarning):
    """A lock file left by a run that died was taken over."""


def read_lock(run_dir: str | Path) -> dict[str, Any] | None:
    """The holder recorded in ``run_dir``'s lock file (None: no lock file, or unreadable)."""
    try:
        info = json.loads(RunLayout(Path(run_dir)).lock.read_text())
    except (OSError, ValueError):
        return None
    return info if isinstance(info, dict) else None


def _describe(info: dict[str, Any] | None) -> str:
    if not info:
        return "another process"
    return (f"process {info.get('pid')} on {info.get('host')} since {info.get('started')} "
            f"(config {info.get('config')})")


def _open_locked(path: Path) -> int:
    """A descriptor of ``path`` holding its ``flock``; RunLockedError when another holds
    it. Retries when the file was replaced between ``open`` and ``flock``."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            holder = _describe(read_lock(path.parent))
            raise RunLockedError(
                f"{path.parent} is being written by {holder}; a run folder takes one run "
                "at a time. Fix: wait for that run to end, or give this one another out=",
                holder) from None
        try:  # the holder may have removed the file we opened before we locked it
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def hold_run_lock(run_dir: str | Path, config: str) -> Iterator[dict[str, Any]]:
    """Hold ``run_dir``'s lock for the block (``config``: the run's config fingerprint);
    yields what the lock file records. Refuses with ``RunLockedError`` while another run
    holds it; takes over, with a ``StaleLockWarning``, a lock its dead holder left."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    path = RunLayout(run_dir).lock
    fd = _open_locked(path)
    host = socket.gethostname()
    previous = read_lock(run_dir)
    if previous and previous.get("host") != host:
        os.close(fd)  # not ours to remove: that host's run may still be writing
        raise RunLockedError(
            f"{path} was left by {_describe(previous)}; this host cannot tell whether that "
            f"run still writes {run_dir}. Fix: once it has ended, delete {path} and rerun")
    if previous:  # holding the flock means its writer has died (the kernel released it)
        warnings.warn(f"{run_dir}: took over the lock of {_describe(previous)}, which "
                      "ended without releasing it; its unfinished stage runs again",
                      StaleLockWarning, stacklevel=3)
    info = {"pid": os.getpid(), "host": host,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "config": config}
    try:
        # Written in place, not by rename: the flock belongs to this very file.
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info, sort_keys=True) + "\n").encode(), 0)
        os.fsync(fd)
        yield info
    finally:
        # Removed before it is unlocked, so that the next run creates a fresh file.
        with contextlib.suppress(FileNotFoundError):
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                path.unlink()
        os.close(fd)


@contextlib.contextmanager
def no_writer(run_dir: str | Path) -> Iterator[None]:
    """Keep runs out of ``run_dir`` for the block, taking nothing over: refuses with
    ``RunLockedError`` while a run of this host writes it. It holds the lock file's
    ``flock`` shared, so a run that starts meanwhile is refused; a lock file left by a dead
    run stays as it was (the run that goes on takes it over). A folder without a lock file
    has no writer (a run creates it before it writes anything) and nothing is held."""
    path = RunLayout(Path(run_dir)).lock
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        fd = None
    if fd is None:
        yield
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _describe(read_lock(run_dir))
            raise RunLockedError(
                f"{run_dir} is being written by {holder}. Fix: stop that run first (Ctrl-C "
                "or SIGTERM: it resumes from where it stopped), then retry", holder) from None
        yield
    finally:
        os.close(fd)
