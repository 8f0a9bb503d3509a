"""What the command line writes: an error on a line of its own, output that outlives a reader.

Two failures a user meets in the first hour: the ``error:`` line glued to the end of a
progress bar (tqdm draws bars without a newline), and ``python -m sumo_grid.run ... | head``
ending the stage with ``BrokenPipeError`` as soon as ``head`` has read enough.
"""

from __future__ import annotations

import io
import os
import sys
from typing import Any


def error_line(text: str) -> None:
    """Write ``text`` to stderr on a line of its own, even while a tqdm bar is drawn.

    ``tqdm.write`` clears the bars on that stream, writes the line and redraws them.
    """
    from tqdm import tqdm

    tqdm.write(text, file=sys.stderr)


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
