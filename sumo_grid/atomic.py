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


@contextmanager
def _replacing(path: str | Path) -> Iterator[str]:
    """A temporary file name beside ``path``; once the block succeeds the file is synced,
    given the umask's mode and renamed over ``path``; on an exception it is removed."""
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
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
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
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
