"""Where the shipped scenarios and networks live, in a checkout and in an installed wheel.

In the repository they are the top-level ``scenarios/`` and ``networks/`` folders, where users
look for them; the wheel ships the same folders as the data packages ``sumo_grid.scenarios``
and ``sumo_grid.networks`` (``setup.py`` maps them), found with ``importlib.resources``.
A source checkout is asked first: an editable install maps those packages to the checkout it
was installed from, which need not be the one running (a second clone or a git worktree).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[2]


def _folder(name: str) -> Path:
    checkout = SOURCE_ROOT / name
    if (SOURCE_ROOT / "pyproject.toml").is_file() and checkout.is_dir():
        return checkout
    # A wheel installs into a real folder (never a zip), so the Traversable is a Path.
    return Path(str(resources.files(f"sumo_grid.{name}")))


def scenarios_dir() -> Path:
    """The folder of the shipped scenarios (``NAME.xml`` and the files they name)."""
    return _folder("scenarios")


def networks_dir() -> Path:
    """The folder of the shipped networks (``NAME.net.xml`` and its plain-XML sources)."""
    return _folder("networks")


def shipped_scenarios() -> list[str]:
    """Names of the shipped scenarios (``scenarios/NAME.xml``; ``NAME.rou.xml`` are routes)."""
    return sorted(p.stem for p in scenarios_dir().glob("*.xml") if "." not in p.stem)


def shipped_networks() -> list[str]:
    """Names of the shipped networks (``networks/NAME.net.xml``)."""
    return sorted(p.name[: -len(".net.xml")] for p in networks_dir().glob("*.net.xml"))


__all__ = ["networks_dir", "scenarios_dir", "shipped_networks", "shipped_scenarios"]
