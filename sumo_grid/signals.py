"""SIGTERM, what a cluster scheduler or ``kill`` sends, ends a run as Ctrl-C does.

Python's default for SIGTERM is to die on the spot: no ``finally`` runs, so environment
workers lose their pipe mid-answer (and print ``BrokenPipeError``), SUMO and the pool's
shared memory are left behind. ``end_on_sigterm`` turns SIGTERM into ``Terminated``, a
``KeyboardInterrupt``: the same unwinding as Ctrl-C (pools closed, shared memory
unlinked, finished stages kept), after passing the signal on to this process's
multiprocessing children (environment workers, which call it too and close their
simulator) instead of leaving them orphaned.
"""

from __future__ import annotations

import multiprocessing
import signal
import threading
from types import FrameType

EXIT_CODE = 128 + signal.SIGTERM
"""The exit status of a run ended by SIGTERM (the shell's convention, 143)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived: unwind as Ctrl-C does."""


def _raise(signum: int, frame: FrameType | None) -> None:
    signal.signal(signum, signal.SIG_IGN)  # once: the unwinding is not interrupted again
    for child in multiprocessing.active_children():
        child.terminate()  # SIGTERM: they end quietly too
    raise Terminated()


def end_on_sigterm() -> None:
    """From now on SIGTERM raises ``Terminated`` in this process (main thread only)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise)

