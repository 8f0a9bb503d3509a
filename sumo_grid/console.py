"""What the command line writes: an error on a line of its own, output that outlives a reader,
progress bars only where someone watches them.

Three failures a user meets in the first hour: the ``error:`` line glued to the end of a
progress bar (tqdm draws bars without a newline), ``python -m sumo_grid.run ... | head``
ending the stage with ``BrokenPipeError`` as soon as ``head`` has read enough, and a log
redirected to a file filled with redrawn bars.
"""

from __future__ import annotations

import io
import os
import sys
from typing import Any

PROGRESS_ENV = "SUMO_GRID_PROGRESS"
"""Environment variable that turns progress bars on (1) or off (0) where the config leaves
it to the terminal (``progress=null``, the default)."""


def error_line(text: str) -> None:
    """Write ``text`` to stderr on a line of its own, the last thing on it.

    The bars still open (the failed stage's) are closed first: ``tqdm.write`` alone would
    redraw them after the line, and their closing at exit would draw them once more.
    """
    from tqdm import tqdm

    with tqdm.get_lock():
        # tqdm keeps no public list of its open bars; _instances is the one it redraws.
        bars = list(getattr(tqdm, "_instances", ()))
    for bar in bars:
        bar.close()
    print(text, file=sys.stderr, flush=True)


def show_progress(setting: bool | None) -> bool:
    """Whether to draw progress bars: ``setting`` if given, else ``SUMO_GRID_PROGRESS``
    (1/0, true/false) if set, else only when stderr is a terminal, so that a redirected
    log holds results, not thousands of redrawn bars."""
    if setting is not None:
        return bool(setting)
    value = os.environ.get(PROGRESS_ENV, "").strip().lower()
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    if value:
        raise ValueError(f"{PROGRESS_ENV}={value!r}: use 1 or 0 (or unset it: bars only "
                         "when stderr is a terminal)")
    return bool(sys.stderr is not None and sys.stderr.isatty())


class _PipeSafe(io.TextIOBase):
    """A text stream that drops output once its reader has gone (a closed pipe)."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream
        self.closed_pipe = False

    def _drop(self) -> None:
        # Point the descriptor at /dev/null: the pending buffer and every later write
        # (this process's and its children's) go there instead of raising again.
        self.closed_pipe = True
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, self._stream.fileno())
        os.close(devnull)

    def write(self, text: str) -> int:
        """Write ``text``; after the reader has gone, swallow it."""
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            self._drop()
            return len(text)

    def flush(self) -> None:
        """Flush; after the reader has gone, do nothing."""
        try:
            self._stream.flush()
        except BrokenPipeError:
            self._drop()

    def fileno(self) -> int:
        """The descriptor of the wrapped stream."""
        return self._stream.fileno()

    def isatty(self) -> bool:
        """Whether the wrapped stream is a terminal."""
        return self._stream.isatty()

    @property
    def encoding(self) -> str:  # type: ignore[override]
        """The wrapped stream's encoding."""
        return self._stream.encoding


def survive_closed_pipe() -> None:
    """Once the reader of stdout goes away (``| head``), drop further output and carry on.

    The run keeps working and writing its results; only what it prints is lost.
    """
    if not isinstance(sys.stdout, _PipeSafe) and sys.stdout is not None:
        sys.stdout = _PipeSafe(sys.stdout)
