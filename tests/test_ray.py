"""``executor=ray`` on a local Ray instance (2 CPUs): the same evaluation numbers and the
same training trajectory as the process pool, a seed sweep over Ray tasks equal to the one
over processes, and the RLlib example for one training iteration.

Skipped where Ray is not installed (``pip install "sumo_grid[ray]"``); run with
``make test-ray``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

ray = pytest.importorskip("ray")

from sumo_grid.conf.schema import IppoConfig  # noqa: E402
from sumo_grid.envs.pool import EnvPool, EnvSpec  # noqa: E402
from sumo_grid.executor import Executor  # noqa: E402
from sumo_grid.rl import training  # noqa: E402
from sumo_grid.rollout import both_simulators  # noqa: E402
from sumo_grid.rollout.catalogue import PolicyEntry  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
LOCAL, RAY = Executor("local"), Executor("ray")
SHORT = {"duration": 5}


@pytest.fixture(scope="module", autouse=True)
def local_ray():
    """One local Ray instance of 2 CPUs for the in-process tests of this module."""
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield
    ray.shutdown()


def is_ray_worker(pid: int) -> bool:
    """Ray names its worker processes ``ray::<class>`` in their command line."""
    return Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::")


def test_the_pool_on_ray_runs_one_simulation_per_actor_process():
    with EnvPool(EnvSpec("4lane", "sumo", SHORT, RAY), 2) as pool:
        assert len(set(pool.pids)) == 2 and all(is_ray_worker(p) for p in pool.pids)
        first = pool.reset({0: 5, 1: 5})
        assert (first[0][0]["agent_0"] == first[1][0]["agent_0"]).all()  # same seed
    with pytest.raises(RuntimeError, match=r"worker 0 failed:(.|\n)*duration"):
        EnvPool(EnvSpec("4lane", "sumo", {"duration": -1}, RAY), 1)


def test_evaluation_numbers_are_the_same_as_the_process_pool():
    entries = [PolicyEntry("random", "reference", "none"),
               PolicyEntry("idle", "reference", "none")]
    results = {}
    for executor in (LOCAL, RAY):
        plan = both_simulators.Plan("4lane", ["sumo"], {"sumo": [1_000_000, 1_000_001, 1_000_002]},
                              {"sumo": SHORT}, n_envs=2, executor=executor,
                              progress=False)
        results[executor.kind], _ = both_simulators.evaluate(entries, plan, log=lambda _: None)
    # policies x seeds x vehicles, a built-in's rows labelled with each mode
    assert len(results["ray"]) == 2 * 3 * 3 * len(plan.modes)
    assert results["ray"]["return"].std() > 0  # random: the seeds differ
    pd.testing.assert_frame_equal(results["local"], results["ray"])


def test_training_trajectory_is_the_same_as_the_process_pool(tmp_path, one_torch_thread):
    cfg = IppoConfig(updates=2, n_steps=16, n_envs=2, batch_size=16, n_epochs=2,
                     checkpoints=[0, 1])
    out = {}
    for executor in (LOCAL, RAY):
        with EnvPool(EnvSpec("4lane", "sumo", SHORT, executor), 2) as pool:
            out[executor.kind] = training.train(cfg, pool, tmp_path / executor.kind, seed=3,
                                                key="k", progress=False)
    # The same episodes (per-agent returns, lengths, crashes of the last update) ...
    assert out["ray"]["last_update"] == out["local"]["last_update"]
    assert out["ray"]["env_steps"] == out["local"]["env_steps"] == 2 * 16 * 2
    # ... and bit-identical weights after every update.
    for update in (1, 2):
        for agent in ("agent_0", "agent_1", "agent_2"):
            name = f"checkpoints/update_{update:06d}/{agent}/policy.safetensors"
            local, on_ray = (tmp_path / k / name for k in ("local", "ray"))
            assert local.read_bytes() == on_ray.read_bytes(), name


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args], capture_output=True,
                          text=True, timeout=900, check=False)


def test_a_seed_sweep_on_ray_tasks_equals_the_one_on_processes(tmp_path):
    metrics = {}
    for executor in ("local", "ray"):
        proc = run_cli("-m", "seed=0,1", f"executor={executor}", "stages=[rollout]",
                       "budget=tiny", "progress=false", f"out={tmp_path}/{executor}/s${{seed}}")
        assert proc.returncode == 0, proc.stdout + proc.stderr
        assert ("Ray tasks" if executor == "ray" else "processes") in proc.stdout
        for seed in (0, 1):
            run = tmp_path / executor / f"s{seed}"
            assert json.loads((run / "run.json").read_text())["config"]["seed"] == seed
            metrics[executor, seed] = (run / "rollout" / "metrics.json").read_text()
    assert metrics["local", 0] != metrics["local", 1]
    assert metrics["ray", 0] == metrics["local", 0] and metrics["ray", 1] == metrics["local", 1]


def test_the_rllib_example_trains_one_iteration(tmp_path):
    # --save relative to the working directory: RLlib alone fails on it after training.
    proc = subprocess.run(
        [sys.executable, "-m", "sumo_grid.examples.rllib_ppo", "--iterations", "1",
         "--duration", "5", "--batch", "100", "--epochs", "1", "--env-runners", "1",
         "--save", "ckpt"],
        capture_output=True, text=True, timeout=900, check=False, cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [json.loads(ln) for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert [r["iteration"] for r in lines] == [1]
    assert lines[0]["env_steps"] >= 100 and lines[0]["episodes"] >= 1
    assert set(lines[0]["agent_return_mean"]) == {"agent_0", "agent_1", "agent_2"}
    assert (tmp_path / "ckpt").is_dir()
