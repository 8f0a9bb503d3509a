"""The SUMO installation sumo_grid runs: the ``eclipse-sumo`` wheel's, one version for all.

A ``SUMO_HOME`` the user has set for another SUMO is deliberately not used: the four SUMO
wheels (eclipse-sumo, libsumo, sumolib, traci) must share one version, and libsumo is the
wheel's.
"""

from __future__ import annotations

import os
from pathlib import Path


def sumo_home() -> Path:
    """``SUMO_HOME`` of the eclipse-sumo wheel (its ``bin/``, ``data/xsd/``, ``tools/``)."""
    import sumo

    return Path(sumo.SUMO_HOME)


def sumo_binary(name: str) -> str:
    """Absolute path of a SUMO tool (``sumo``, ``sumo-gui``, ``netconvert``) from the wheel."""
    return str(sumo_home() / "bin" / name)


def sumo_xsd(name: str) -> Path:
    """Path of one of the XSD schemas that the SUMO wheel ships (``net_file.xsd``...)."""
    return sumo_home() / "data" / "xsd" / name


def sumo_environment() -> dict[str, str]:
    """Process environment with SUMO_HOME set, so SUMO's tools find their schemas."""
    return {**os.environ, "SUMO_HOME": str(sumo_home())}


__all__ = ["sumo_binary", "sumo_environment", "sumo_home", "sumo_xsd"]
