"""Atomic writes: a reader sees the old file or the new one, never half of either.

Every file the project writes that another process (or a resumed run) may read goes
through here: the data is written to a hidden temporary file beside the target, flushed
to disk, and renamed over it (``os.replace`` is atomic on POSIX and Windows).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any


def _umask_mode(base: int = 0o666) -> int:
    """``base`` less the process umask: the mode ``open`` would give a new file.

    ``mkstemp`` creates files readable by their owner only; results are meant to be shared.
    """
    mask = os.umask(0)
    os.umask(mask)
    return base & ~mask


class DiskFullError(OSError):
    """A write that found no space left on its filesystem: names the file being written,
    the space it needs (``needed``, where the writer knows it; else more than the
    ``written`` bytes it had written when the disk filled) and what is free there. The
    partial file is removed, so the same command resumes once space is freed."""

    def __init__(self, path: str | Path, needed: int | None, written: int,
                 free: int | None) -> None:
        self.path, self.needed, self.written, self.free = Path(path), needed, written, free
        need = (f"it needs {_mb(needed)}" if needed else
                f"it needs more than the {_mb(written)} written when the disk filled")
        have = "" if free is None else f", {_mb(free)} free there"
        super().__init__(
            f"{self.path}: no space left on the device while writing it ({need}{have}). "
            "Fix: free space on that filesystem (or point out= elsewhere) and rerun the same "
            "command: finished stages are kept")

    def __reduce__(self) -> tuple:
        return type(self), (self.path, self.needed, self.written, self.free)

    def moved(self, path: Path) -> DiskFullError:
        """The same error naming ``path`` (the file's final name, not its temporary one)."""
        return DiskFullError(path, self.needed, self.written, self.free)


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n / 1e3:.0f} kB"


LOW_SPACE = 1_000_000
"""Bytes free below which a failed write is taken for a full disk (``disk_full``)."""


def disk_full(err: BaseException, path: str | Path | None = None) -> bool:
    """Whether ``err`` is a write that ran out of space (ENOSPC or a quota), however the
    library that wrote reports it: safetensors and pyarrow say so only in their message,
    and torch's writer not at all (``unexpected pos``), so a write to ``path`` that failed
    with less than ``LOW_SPACE`` left on its filesystem counts too."""
    import errno

    if not isinstance(err, Exception):
        return False  # an interrupt is not a full disk
    for e in (err, err.__cause__, err.__context__):
        if isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if e is not None and ("No space left on device" in str(e)
                              or "Disk quota exceeded" in str(e)):
            return True
    if path is None:
        return False
    try:
        return shutil.disk_usage(Path(path).parent).free < LOW_SPACE
    except OSError:
        return False


def _free(path: Path) -> int | None:
    try:
        return shutil.disk_usage(path.parent).free
    except OSError:
        return None


def _full(path: Path, partial: Path, needed: int | None = None) -> DiskFullError:
    """The ``DiskFullError`` of writing ``path`` (``partial``: its temporary file or
    folder, whose bytes say how far the write got)."""
    if partial.is_dir():
        written = sum(f.stat().st_size for f in partial.rglob("*") if f.is_file())
    else:
        written = partial.stat().st_size if partial.exists() else 0
    return DiskFullError(path, needed, written, _free(path))


@contextmanager
def _replacing(path: str | Path) -> Iterator[str]:
    """A temporary file name beside ``path``; once the block succeeds the file is synced,
    given the umask's mode and renamed over ``path``; on an exception it is removed (a
    full disk is raised as ``DiskFullError``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, _umask_mode())
        os.replace(tmp, path)
    except BaseException as err:
        full = _full(path, Path(tmp)) if disk_full(err, path) else None
        Path(tmp).unlink(missing_ok=True)
        if full is not None:
            raise full from None
        raise


@contextmanager
def atomic_file(path: str | Path, mode: str = "wb") -> Iterator[IO]:
    """Open a temporary file beside ``path`` for writing; on success it replaces ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    with _replacing(path) as tmp, open(tmp, mode) as fh:
        yield fh


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_file(path, "w") as fh:
        fh.write(text)


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write ``data`` as indented, key-sorted JSON to ``path`` atomically."""
    with atomic_file(path, "w") as fh:
        json.dump(data, fh, indent=2, sort_keys=True, default=str)


def write_with_atomic(path: str | Path, writer: Callable[[str], None]) -> None:
    """Let ``writer(tmp_path)`` write a file by name (pyarrow, safetensors, matplotlib
    want a path, not a handle), then rename it over ``path``."""
    with _replacing(path) as tmp:
        writer(tmp)


@contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """Build a folder under a temporary name beside ``path``; on success it replaces
    ``path`` (an older folder of that name is removed first), so readers see a complete
    folder or none."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial"))
    try:
        yield tmp
        os.chmod(tmp, _umask_mode(0o777))
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException as err:
        full = None
        if isinstance(err, DiskFullError) and err.path.is_relative_to(tmp):
            full = err.moved(path / err.path.relative_to(tmp))
        elif disk_full(err, path) and not isinstance(err, DiskFullError):
            # The file being written is the folder's newest one.
            files = sorted((f for f in tmp.rglob("*") if f.is_file()),
                           key=lambda f: f.stat().st_mtime_ns)
            name = files[-1].relative_to(tmp) if files else None
            full = _full(path / name if name else path, tmp)
        shutil.rmtree(tmp, ignore_errors=True)
        if full is not None:
            raise full from None
        raise
