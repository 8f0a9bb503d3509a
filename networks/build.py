"""Build every network in this folder from its plain-XML sources with SUMO's netconvert.

Usage: python networks/build.py [NAME ...]. The authored ``NAME.nod.xml`` and
``NAME.edg.xml`` (with ``NAME.con.xml`` lane connections and ``NAME.netccfg`` netconvert
options where a network needs them) are the source; ``NAME.net.xml`` is committed so that
loading a scenario needs no build step, and tests/test_networks.py checks that rebuilding
reproduces it.
"""

from __future__ import annotations

import sys
from pathlib import Path

from sumo_grid.scenario.network_build import build_sources

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    names = sys.argv[1:] or sorted(p.name[: -len(".nod.xml")] for p in HERE.glob("*.nod.xml"))
    for name in names:
        out = build_sources(HERE, name, HERE / f"{name}.net.xml")
        print(f"built {out.name}")
