"""``python -m sumo_grid.run``: a real subprocess run with a tiny budget, caching, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sumo_grid.run import compose, expand_sweeps


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


def test_rollout_stage_smoke(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("scenario=4lane", "budget=tiny", f"out={out}", "stages=[rollout]",
                   "progress=false")
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "rollout" / "metrics.json").read_text())
    assert set(metrics["policies"]) == {"idle", "random"}
    idle = metrics["policies"]["idle"]["per_agent"]["agent_0"]
    assert idle["length"]["mean"] == 5 and len(idle["lane_occupancy_sumo"]) == 4
    assert metrics["policies"]["idle"]["all"]["vehicle_episodes"] == 3
    assert (out / "rollout" / "table.md").read_text().startswith("| policy")
    assert json.loads((out / "run.json").read_text())["config"]["seed"] == 0
    again = run_cli("scenario=4lane", "budget=tiny", f"out={out}", "stages=[rollout]",
                    "progress=false")
    assert again.returncode == 0 and "up to date" in again.stdout
    changed = run_cli("scenario=4lane", "budget=tiny", f"out={out}", "stages=[rollout]",
                      "progress=false", "rollout.episodes=2")
    assert changed.returncode == 0 and "running" in changed.stdout


@pytest.mark.parametrize(("args", "fragment"), [
    (["scenaro=4lane"], "unknown key 'scenaro'"),
    (["seed=abc"], "could not be converted"),
    (["scenario=nope"], "no scenario named 'nope'"),
    (["stages=[train]"], "unknown stage(s) train"),
    (["budget=huge"], "budget/huge"),
    (["simulator=carla"], "simulator=carla"),
    (["ippo.train_reward.speed=1"], "+ippo.train_reward.speed=1"),
])
def test_bad_command_line_is_one_line(tmp_path, args, fragment):
    proc = run_cli(*args, f"out={tmp_path}")
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and fragment in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_compose_typed_and_budgets():
    cfg = compose(["scenario=4lane", "budget=paper", "seed=3"])
    assert cfg.seed == 3 and cfg.rollout.episodes == 50 and cfg.out.endswith("seed3")
    assert compose([]).rollout.episodes == 3


def test_sweeps_expand():
    assert expand_sweeps(["seed=0,1", "budget=tiny"]) == [["seed=0", "budget=tiny"],
                                                         ["seed=1", "budget=tiny"]]


def test_pipeline_order_is_explicit():
    import sumo_grid.stages  # noqa: F401
    from sumo_grid.pipeline import STAGES, order_stages

    assert list(STAGES) == ["rollout", "ippo", "record"]
    with pytest.raises(ValueError, match="needs"):
        order_stages(("record", "ippo", "rollout"))
    with pytest.raises(ValueError, match="every stage"):
        order_stages(("rollout", "ippo"))
    assert list(STAGES) == ["rollout", "ippo", "record"]  # a refused order changes nothing
