"""The one seam between sumo_grid and a running SUMO: libsumo or TraCI, chosen by config.

libsumo runs SUMO inside this process and is fast, but holds one simulation per process and
is not thread safe (eclipse-sumo/sumo #7694, #14176). TraCI talks to a SUMO (or sumo-gui)
subprocess over a socket: slower, but any number per process, and it can show the GUI.
Both expose the same API (``conn.vehicle``, ``conn.simulation``, ``conn.simulationStep``).

The default backend, ``auto``, is libsumo while this process has no other libsumo
simulation open, and TraCI (with one ``SimulatorFallbackWarning``) for a second one, so
that tools which build two environments side by side (PettingZoo's ``seed_test``,
Gymnasium's ``check_env``) work unchanged; ``backend="libsumo"`` refuses the second one
(``SimulatorInUseError``). Both backends give the same trajectories.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import warnings
import weakref
from typing import Any

from sumo_grid.sumo_home import sumo_binary

BACKENDS = ("auto", "libsumo", "traci")
_labels = itertools.count()
_libsumo_owner: weakref.ref | None = None


class SimulatorInUseError(RuntimeError):
    """A second libsumo simulation was requested in a process that already runs one."""


class SimulatorFallbackWarning(UserWarning):
    """``backend="auto"`` ran a second simulation of this process over TraCI."""


def _import_libsumo() -> Any:
    # libsumo warns on stdout about pyarrow's version; Parquet and libsumo work together here
    # (the record stage writes Parquet beside a running libsumo), so keep the user's console
    # clean. The variable would also make ``import traci`` load libsumo, so it is set only
    # for this import.
    previous = os.environ.get("LIBSUMO_AS_TRACI")
    os.environ["LIBSUMO_AS_TRACI"] = "quiet"
    try:
        import libsumo
    finally:
        if previous is None:
            del os.environ["LIBSUMO_AS_TRACI"]
        else:
            os.environ["LIBSUMO_AS_TRACI"] = previous
    return libsumo


def constants() -> Any:
    """TraCI constants (identical for both backends)."""
    from traci import constants as tc

    return tc


class Simulator:
    """A running SUMO behind one API, whatever the backend.

    ``conn`` is the libsumo module or a TraCI connection; callers use it directly on the hot
    path, so the seam costs nothing per call.
    """

    def __init__(self, backend: str = "auto", gui: bool = False) -> None:
        if backend not in BACKENDS:
            raise ValueError(f"backend={backend!r}; use one of {BACKENDS}")
        if gui and backend == "libsumo":
            raise ValueError("the SUMO GUI needs backend='traci'")
        self.requested = "traci" if gui else backend
        self.backend = self.requested
        """The backend in use ("auto" until the first start picks one)."""
        self.gui = gui
        self.conn: Any = None
        self._label: str | None = None

    @property
    def running(self) -> bool:
        """Whether a simulation has been started and not closed."""
        return self.conn is not None

    def start(self, args: list[str]) -> None:
        """Start SUMO with command-line ``args`` (without the binary), or reload it."""
        if self.running:
            self.conn.load(args)
            return
        binary = sumo_binary("sumo-gui" if self.gui else "sumo")
        global _libsumo_owner
        owner = _libsumo_owner() if _libsumo_owner is not None else None
        taken = owner is not None and owner is not self and owner.running
        if self.requested == "auto":  # chosen afresh at each start, kept across reloads
            self.backend = "traci" if taken else "libsumo"
            if taken:
                warnings.warn("another sumo_grid environment in this process holds libsumo's "
                              "one simulation; this one runs SUMO over TraCI (same results, "
                              "slower). Pass backend='traci' to choose it, or close the "
                              "other first", SimulatorFallbackWarning, stacklevel=4)
        if self.backend == "libsumo":
            if taken:
                raise SimulatorInUseError(
                    "libsumo runs one simulation per process and another sumo_grid "
                    "environment in this process still has one open. Close it first "
                    "(env.close()), pass backend='traci' to run several in one process, or "
                    "run each environment in its own process.")
            libsumo = _import_libsumo()
            if owner is None and libsumo.isLoaded():
                libsumo.close()  # left open by an environment that was never closed
            libsumo.start([binary, *args])
            self.conn = libsumo
            _libsumo_owner = weakref.ref(self)
        else:
            import traci

            self._label = f"sumo_grid_{os.getpid()}_{next(_labels)}"
            traci.start([binary, *args], label=self._label)
            self.conn = traci.getConnection(self._label)

    def close(self) -> None:
        """Close the simulation; safe to call twice."""
        if self.conn is None:
            return
        # A SUMO that already died must not stop the caller's cleanup.
        with contextlib.suppress(Exception):
            self.conn.close()
        self.conn = None

    def __del__(self) -> None:
        self.close()
