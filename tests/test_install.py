"""A non-editable install works outside the checkout: shipped scenarios, CLI, provenance.

The wheel is built from a copy of the tree (nothing is written into the checkout) and
installed without its dependencies into a fresh venv that sees this interpreter's
site-packages through a ``.pth`` line: the effect of ``--system-site-packages`` for a venv
made from a venv, with no download. Paths listed in a ``.pth`` are not scanned for further
``.pth`` files, so the editable install of the checkout stays out of the test venv.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOT_SHIPPED = shutil.ignore_patterns(".git", ".venv", "build", "dist", "*.egg-info", "outputs",
                                     "__pycache__", ".pytest_cache", ".ruff_cache", "runs",
                                     "multirun", ".cache")

INSIDE = """
import json, sys
from pathlib import Path
import sumo_grid
from sumo_grid.scenario.shipped import networks_dir, shipped_scenarios
from sumo_grid.scenario.network_build import build_network

where = Path(sumo_grid.__file__).resolve()
env = sumo_grid.make_env("4lane", seed=0, duration=2, warmup=5)
obs, infos = env.reset(seed=0)
obs, rewards, term, trunc, infos = env.step({a: 1 for a in env.agents})
env.close()
try:
    sumo_grid.make_env("no_such_scenario")
    hint = None
except sumo_grid.ScenarioError as err:
    hint = str(err)
import gymnasium
single = gymnasium.make("sumo_grid/4lane-v0", duration=2, render_mode="rgb_array")
single.reset(seed=0)
frame = single.render()
single.close()
net = networks_dir()
rebuilt = build_network(net / "4lane.nod.xml", net / "4lane.edg.xml",
                        Path(sys.argv[1]) / "4lane.net.xml")
print(json.dumps({
    "file": str(where), "agents": sorted(rewards), "shipped": shipped_scenarios(),
    "hint": hint, "rebuilt_same": rebuilt.read_text() == (net / "4lane.net.xml").read_text(),
    "version": sumo_grid.__version__, "frame": list(frame.shape),
}))
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """A fresh venv with the wheel built from a copy of this tree; returns its bin/."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=NOT_SHIPPED)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                    "--no-build-isolation", "-w", str(tmp / "dist"), str(src)],
                   check=True, capture_output=True, text=True)
    (wheel,) = (tmp / "dist").glob("sumo_grid-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    purelib = Path(sysconfig.get_path("purelib", vars={"base": str(venv)}))
    (purelib / "outer.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"),
                    "install", "-q", "--no-deps", "--no-index", str(wheel)],
                   check=True, capture_output=True, text=True)
    return venv / "bin"


def run_outside(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # not the checkout
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300, check=False)


def test_installed_package_runs_from_anywhere(installed, tmp_path):
    proc = run_outside([str(installed / "python"), "-c", INSIDE, str(tmp_path)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(got["file"]).is_relative_to(installed.parent), got["file"]
    assert got["agents"] == ["agent_0", "agent_1", "agent_2"]
    assert "4lane" in got["shipped"] and "use one of: " + ", ".join(got["shipped"]) in got["hint"]
    assert got["rebuilt_same"]  # the authored plain XML ships and rebuilds the network
    assert got["frame"][2] == 3  # the Gymnasium id is registered and renders


def test_console_script_runs_a_tiny_rollout(installed, tmp_path):
    out = tmp_path / "run"
    proc = run_outside([str(installed / "sumo-grid"), "scenario=4lane", "budget=tiny",
                        f"out={out}", "stages=[rollout]", "progress=false"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "rollout" / "metrics.json").is_file()
    stamp = json.loads((out / "run.json").read_text())["provenance"]
    assert stamp["commit"] is None and stamp["version"]  # installed: no clone to name
