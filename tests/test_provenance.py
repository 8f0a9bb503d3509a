"""Results are stamped with the package version, the commit (from a clone), machine, date."""

from __future__ import annotations

import json
import subprocess

import sumo_grid
from sumo_grid.provenance import SOURCE_ROOT, provenance, provenance_line


def test_stamp_from_this_clone():
    stamp = provenance()
    json.dumps(stamp)  # JSON-ready
    assert stamp["version"] == sumo_grid.__version__
    head = subprocess.run(["git", "-C", str(SOURCE_ROOT), "rev-parse", "HEAD"],
                          capture_output=True, text=True, check=False).stdout.strip()
    assert stamp["commit"] == (head or None)
    assert stamp["machine"]["cpus"] >= 1 and stamp["date"].endswith("Z")
    assert stamp["libraries"]["eclipse-sumo"].startswith("1.28")
    line = provenance_line(stamp)
    assert sumo_grid.__version__ in line and stamp["date"] in line


def test_installed_copy_has_no_commit():
    stamp = {**provenance(), "commit": None, "dirty": None}
    assert "installed package, no commit" in provenance_line(stamp)
