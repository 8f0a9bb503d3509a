"""The executor without Ray: ``import sumo_grid`` never imports Ray, and asking for
``executor=ray`` where Ray is not installed is one line that names the remedy.

Ray's absence is simulated with ``sys.modules["ray"] = None`` (``import ray`` then fails
as it does where Ray is not installed), so these tests hold in an environment that has
the ``ray`` extra as well. Only the import check needs a fresh interpreter; the refusals
call ``main`` (the console script's function) in this process."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.executor import Executor, ExecutorError


def python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, check=False)


def test_importing_sumo_grid_does_not_import_ray():
    proc = python("import sys, sumo_grid, sumo_grid.run, sumo_grid.sweep, "
                  "sumo_grid.envs.pool, sumo_grid.rollout.both_simulators, sumo_grid.stages; "
                  "print(sorted(m for m in sys.modules if m == 'ray' or "
                  "m.startswith('ray.')))")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("args", [
    ["executor=ray", "stages=[rollout]"],
    ["-m", "seed=0,1", "executor=ray", "stages=[rollout]"],  # a sweep: before any run
])
def test_executor_ray_without_ray_is_one_line_naming_the_remedy(tmp_path, args, capsys,
                                                                monkeypatch):
    from sumo_grid.run import main

    monkeypatch.setitem(sys.modules, "ray", None)
    out = tmp_path / "run"
    assert main([*args, "budget=tiny", f"out={out}"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("error: executor=ray needs Ray")
    assert 'pip install "sumo_grid[ray]"' in lines[0]
    assert not out.exists()  # refused before any work


def test_an_unknown_executor_is_one_line(tmp_path, capsys):
    from sumo_grid.run import main

    assert main(["executor=dask", f"out={tmp_path / 'run'}"]) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0] == "error: executor=dask: use one of local, ray"


def test_a_pool_on_ray_without_ray_is_refused_before_any_worker(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ExecutorError, match=r'pip install "sumo_grid\[ray\]"'):
        EnvPool(EnvSpec("4lane", "sumo", {"duration": 2}, Executor("ray")), 2)
    with pytest.raises(ExecutorError, match="use one of local, ray"):
        Executor("threads")
