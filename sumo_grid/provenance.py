"""Where a result came from: package version, git commit (from a clone), machine and date.

Every file of results that sumo_grid writes (``run.json``, ``docs/results/*``) carries
``provenance()``, so a table can be traced to the code and the machine that produced it.
An installed package has no git history: ``commit`` is then ``None`` and the version says it.
"""

from __future__ import annotations

import datetime as dt
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

from sumo_grid.version import __version__

# The libraries whose versions change results; read from their metadata, nothing imported.
LIBRARIES = ("eclipse-sumo", "highway-env", "gymnasium", "pettingzoo", "stable-baselines3",
             "torch", "numpy")
SOURCE_ROOT = Path(__file__).resolve().parents[1]
RESULTS_ROOT = "docs"
"""The checkout's folder of script output and notes: changes there do not make it dirty."""


def _git(*args: str) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(SOURCE_ROOT), *args], capture_output=True,
                              text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def git_commit() -> tuple[str | None, bool | None]:
    """``(commit, dirty)`` of the clone this package runs from, or ``(None, None)``.

    ``dirty``: a tracked file outside ``docs/`` differs from the commit.

    Only a source checkout counts (its ``pyproject.toml`` beside the package): an installed
    copy inside some other repository's virtualenv must not report that repository's commit.
    """
    if not (SOURCE_ROOT / "pyproject.toml").is_file() or not (SOURCE_ROOT / ".git").exists():
        return None, None
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return None, None
    # Dirty means the code differs from the commit: results and notes under docs/ are what
    # the scripts write (a report rebuilt in place rewrites its own tracked page first).
    status = _git("status", "--porcelain", "--untracked-files=no", "--", ".",
                  f":(exclude){RESULTS_ROOT}")
    return commit, (bool(status) if status is not None else None)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def provenance() -> dict[str, Any]:
    """Version, commit, machine, libraries and UTC date, as a JSON-ready dict."""
    commit, dirty = git_commit()
    return {
        "package": "sumo_grid",
        "version": __version__,
        "commit": commit,
        "dirty": dirty,
        "date": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": {
            "platform": platform.platform(),
            "cpu": _cpu_model(),
            "cpus": os.cpu_count(),
        },
        "python": platform.python_version(),
        "libraries": {name: _version(name) for name in LIBRARIES},
    }


def provenance_line(stamp: dict[str, Any] | None = None) -> str:
    """One line for the head of a results file (markdown), from ``stamp`` or a fresh one."""
    p = stamp or provenance()
    if p["commit"]:
        code = f"commit {p['commit'][:10]}{' (uncommitted changes)' if p['dirty'] else ''}"
    else:
        code = "installed package, no commit"
    m = p["machine"]
    return (f"sumo_grid {p['version']}, {code}; {m['cpu']}, {m['cpus']} CPUs, {m['platform']}; "
            f"Python {p['python']}; {p['date']}")


__all__ = ["git_commit", "provenance", "provenance_line"]
