"""Results are stamped with the package version, the commit (from a clone), machine, date."""

from __future__ import annotations

import importlib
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


def test_dirty_means_the_code_changed_not_the_results(tmp_path, monkeypatch):
    """A report rebuilt in place rewrites its tracked page under docs/ before it stamps
    itself: that is not a change to the code that made it."""
    # The module, not the function of that name that the package exports.
    prov = importlib.import_module("sumo_grid.provenance")

    def git(*args: str) -> None:
        subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True)

    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "docs" / "results" / "page.md").write_text("old\n")
    git("init", "-q")
    git("add", ".")
    git("-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "start")
    monkeypatch.setattr(prov, "SOURCE_ROOT", tmp_path)
    assert prov.git_commit()[1] is False
    (tmp_path / "docs" / "results" / "page.md").write_text("rebuilt\n")
    assert prov.git_commit()[1] is False
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'y'\n")
    assert prov.git_commit()[1] is True
