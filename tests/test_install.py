"""A non-editable install works outside the checkout: shipped scenarios, CLI, provenance,
and every command the README shows (each run from a folder outside the checkout).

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
NOT_SHIPPED = shutil.ignore_patterns(".git", ".venv*", "build", "dist", "*.egg-info", "outputs",
                                     "__pycache__", ".pytest_cache", ".ruff_cache", "runs",
                                     "multirun", ".cache")

INSIDE = """
import json, sys
from pathlib import Path
import sumo_grid
from sumo_grid.scenario.shipped import shipped_scenarios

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
from gymnasium.utils.env_checker import check_env
single = gymnasium.make("sumo_grid/4lane-v0", duration=2, render_mode="rgb_array")
single.reset(seed=0)
frame = single.render()
single.close()
checked = gymnasium.make("sumo_grid/4lane-v0", duration=3)
check_env(checked.unwrapped)  # plain, headless: its "human" env included
checked.close()
from sumo_grid.examples import rllib_ppo, torchrl_ppo
examples = [rllib_ppo.parse_args(["--iterations", "1", "--save", "ckpt"]).save.is_absolute(),
            torchrl_ppo.parse_args(["--iterations", "1", "--frames", "10"]).frames]
print(json.dumps({
    "file": str(where), "agents": sorted(rewards), "shipped": shipped_scenarios(),
    "hint": hint, "version": sumo_grid.__version__, "frame": list(frame.shape),
    "examples": examples,
}))
"""

HEADLESS = ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")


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
    # Without PYTHONPATH: a checkout on it, with its egg-info, reads as already installed.
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"),
                    "install", "-q", "--no-deps", "--no-index", str(wheel)],
                   check=True, capture_output=True, text=True, env=clean)
    return venv / "bin"


def run_outside(cmd: list[str], cwd: Path) -> subprocess.CompletedProcess:
    # Not the checkout (no PYTHONPATH), and no display, as in CI.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", *HEADLESS)}
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=300, check=False)


def test_installed_package_runs_from_anywhere(installed, tmp_path):
    proc = run_outside([str(installed / "python"), "-c", INSIDE, str(tmp_path)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert Path(got["file"]).is_relative_to(installed.parent), got["file"]
    assert got["agents"] == ["agent_0", "agent_1", "agent_2"]
    assert "4lane" in got["shipped"] and "use one of: " + ", ".join(got["shipped"]) in got["hint"]
    assert got["frame"][2] == 3  # the Gymnasium id is registered and renders
    assert got["examples"] == [True, 10]  # both examples import and parse without extras


def test_authoring_commands_from_an_install(installed, tmp_path):
    from sumo_grid.scenario.shipped import networks_dir, scenarios_dir

    good = tmp_path / "mine.xml"
    good.write_text((scenarios_dir() / "exit.xml").read_text())
    (tmp_path / "exit.rou.xml").write_text((scenarios_dir() / "exit.rou.xml").read_text())
    bad = tmp_path / "bad.xml"
    bad.write_text(good.read_text().replace("<timing ", "<timming "))
    sumo_grid = str(installed / "sumo-grid")
    ok = run_outside([sumo_grid, "validate", str(good), "4lane"], tmp_path)
    assert ok.returncode == 0 and ok.stdout.count(": ok (") == 2, ok.stderr
    refused = run_outside([sumo_grid, "validate", str(bad)], tmp_path)
    assert refused.returncode == 2 and "did you mean 'timing'" in refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1 and "Traceback" not in refused.stderr
    listed = run_outside([sumo_grid, "list"], tmp_path)
    assert listed.returncode == 0 and " exit " in listed.stdout and "crowd30" in listed.stdout
    built = run_outside([sumo_grid, "build-networks", "4lane", "--out", str(tmp_path)], tmp_path)
    assert built.returncode == 0, built.stderr  # the plain XML ships and rebuilds the network
    assert (tmp_path / "4lane.net.xml").read_text() == (
        networks_dir() / "4lane.net.xml").read_text()


@pytest.mark.parametrize(("module", "extra", "needs"), [
    ("rllib_ppo", "ray", "ray"), ("torchrl_ppo", "torchrl", "torchrl")])
def test_examples_run_as_modules_of_the_install(installed, tmp_path, module, extra, needs):
    python = str(installed / "python")
    helped = run_outside([python, "-m", f"sumo_grid.examples.{module}", "--help"], tmp_path)
    assert helped.returncode == 0 and "--iterations" in helped.stdout, helped.stderr
    have = run_outside([python, "-c", f"import {needs}"], tmp_path).returncode == 0
    if have:
        pytest.skip(f"the {extra} extra is installed: tests/test_{extra}.py trains with it")
    # Without the extra: one line that says how to get it, no traceback.
    proc = run_outside([python, "-m", f"sumo_grid.examples.{module}", "--iterations", "1"],
                       tmp_path)
    assert proc.returncode == 2 and f'pip install "sumo_grid[{extra}]"' in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("command", [
    ["-m", "sumo_grid.analysis.parity_report"], ["-m", "sumo_grid.analysis.grid_basis"],
    ["-m", "sumo_grid.analysis.expert_bounds"], ["-m", "sumo_grid.rollout.video"],
    ["-m", "sumo_grid.analysis.study_time"],
    ["-m", "sumo_grid.analysis.demonstrator_populations"],
    ["-m", "sumo_grid.analysis.grid_data_scale"], ["-m", "sumo_grid.study.carry"]])
def test_the_readmes_other_commands_answer_help_from_an_install(installed, tmp_path, command):
    proc = run_outside([str(installed / "python"), *command, "--help"], tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip(), proc.stderr


def test_crosssim_report_of_a_tiny_run_from_an_install(installed, tiny_run, tmp_path):
    run, _ = tiny_run  # the session's tiny study (conftest), read only
    out = tmp_path / "report"
    proc = run_outside([str(installed / "sumo-grid-crosssim"), str(run), "--out", str(out)],
                       tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "report.md").is_file() and proc.stdout.startswith("report: ")


def test_console_script_runs_a_tiny_rollout(installed, tmp_path):
    out = tmp_path / "run"
    proc = run_outside([str(installed / "sumo-grid"), "scenario=4lane", "budget=tiny",
                        f"out={out}", "stages=[rollout]", "progress=false"], tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (out / "rollout" / "metrics.json").is_file()
    stamp = json.loads((out / "run.json").read_text())["provenance"]
    assert stamp["commit"] is None and stamp["version"]  # installed: no clone to name
