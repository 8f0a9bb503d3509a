"""``launcher=ray`` on a two-node Ray cluster on this host (``ray.cluster_utils.Cluster``,
as Ray's own tests make one): each run a task, its log streamed to the driver, a failed run
named while the others finish, the bundle gathered equal to the process launcher's, and a
rerun that submits only the runs without a bundle.

Skipped where Ray is not installed; run with ``make test-ray``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from ray.cluster_utils import Cluster  # noqa: E402

from sumo_grid.integrity import ArtifactError  # noqa: E402
from sumo_grid.study import bundle as bundles  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
VARYING = ("run.json",)
"""Bundle files that differ between any two runs of one configuration (start time,
provenance); ``timing.json`` files are the others."""


@pytest.fixture(scope="module")
def two_nodes():
    """A Ray head and a second node of 2 CPUs each, on this host."""
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 2})
    cluster.add_node(num_cpus=2)
    cluster.wait_for_nodes()
    yield cluster
    cluster.shutdown()


def sweep(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args], capture_output=True,
                          text=True, timeout=1800, check=False, cwd=ROOT)


TIMES = frozenset({"time_per_update", "seconds", "env_steps_per_s", "wall_s", "cpu_s",
                   "finished", "started"})
"""Keys of the stages' JSON files that hold times, which differ between any two runs."""


def _figures(data: bytes, run: str) -> object:
    """A bundle JSON file's values, times left out and the run folder's path read as RUN."""
    def strip(node: object) -> object:
        if isinstance(node, dict):
            return {k: strip(v) for k, v in node.items() if k not in TIMES}
        if isinstance(node, list):
            return [strip(v) for v in node]
        return node.replace(run, "RUN") if isinstance(node, str) else node

    return strip(json.loads(data))


def same_bundle(a: Path, b: Path) -> None:
    """Two bundles of one configuration hold the same bytes in every data file (results,
    weights, recordings, curves) and the same figures in every JSON file, the times, the
    run folder's path and provenance aside."""
    ma, mb = bundles.open_bundle(a), bundles.open_bundle(b)
    assert ma["stages"] == mb["stages"]
    fixed = {k for k in ma["files"] if k not in VARYING and not k.endswith("timing.json")}
    assert fixed == {k for k in mb["files"] if k not in VARYING
                     and not k.endswith("timing.json")}
    ca, cb = (json.loads((x / "run.json").read_text())["config"] for x in (a, b))
    for rel in sorted(fixed):
        da, db = (a / rel).read_bytes(), (b / rel).read_bytes()
        if rel.endswith(".json"):
            assert _figures(da, str(ca["out"])) == _figures(db, str(cb["out"])), rel
        else:
            assert da == db, rel
    for key in ("out", "launcher", "ray_address", "progress"):
        ca.pop(key), cb.pop(key)
    assert ca == cb


def test_whole_runs_on_a_two_node_cluster(two_nodes, tiny_run, tmp_path):
    # Seed 1's run folder is broken (its run.json a folder): that run fails, seed 0 finishes.
    (tmp_path / "s1" / "run.json").mkdir(parents=True)
    args = ["-m", "seed=0,1", "scenario=4lane", "simulator=sumo", "budget=tiny",
            "launcher=ray", f"ray_address={two_nodes.address}", "progress=false",
            f"out={tmp_path}/s${{seed}}"]
    proc = sweep(*args)
    assert proc.returncode == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Ray tasks, whole runs" in proc.stdout
    # Each run's log streamed to the driver, its lines led by the run's name.
    assert "[s0] [evaluate] running" in proc.stdout
    assert "[s0] [bundle]" in proc.stdout
    errors = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and "seed=1" in errors[0] and "s1" in errors[0]
    assert "done seed=0" in proc.stdout
    # The bundle gathered on the driver equals the process launcher's (the tiny run's).
    same_bundle(tmp_path / "s0" / "bundle", tiny_run[0] / "bundle")
    # A rerun submits only the run without a bundle.
    again = sweep(*args)
    assert again.returncode == 2
    assert "bundled seed=0" in again.stdout and "not submitted" in again.stdout
    assert "[s0]" not in again.stdout and "[s1]" in again.stdout


def test_the_gathered_bundle_is_written_whole_where_the_driver_is(tiny_run, tmp_path):
    files = bundles.pack(tiny_run[0] / "bundle")
    into = bundles.unpack(files, tmp_path / "driver" / "bundle")
    assert bundles.open_bundle(into) == bundles.open_bundle(tiny_run[0] / "bundle")
    damaged = dict(files, **{"evaluate/metrics.json": b"{}"})
    with pytest.raises(ArtifactError, match=r"metrics\.json"):
        bundles.unpack(damaged, tmp_path / "elsewhere" / "bundle")
    assert not (tmp_path / "elsewhere" / "bundle").exists()
