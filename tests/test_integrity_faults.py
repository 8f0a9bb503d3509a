"""Fault injection on the tiny pipeline: the real CLI on copies of the session's tiny run
(``tiny_run``, tests/conftest.py), damaged the way an adversarial pass damaged them (a
truncated policy.json, flipped bytes in weights, NaN weights, a corrupt shard, a second run
into the same folder, kill -9 during a stage). Each shows the stated behaviour (non-zero
exit, one ``error:`` line naming the file and the remedy, or the refusal, or the stale lock
taken over) and, once the remedy is followed, results identical to the uninterrupted run.

Cost in the default suite: about ten CLI runs that mostly skip finished stages, the reruns
of evaluate, record and grid; ``expensive`` adds the remedy of the policy that does not load
(finetune and evaluate again) and kills every stage in turn.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time

import pytest
import torch
from conftest import run_pipeline

import sumo_grid
from sumo_grid.pipeline import finished_print
from sumo_grid.policies.folder import load_policy, save_policy
from sumo_grid.study.layout import RunLayout

ARGS = ("scenario=4lane", "simulator=sumo", "budget=tiny")  # the tiny_run's command
STAGE_ORDER = ("rollout", "ippo", "record", "grid", "generalist", "baselines", "finetune",
               "evaluate")
TIMING = re.compile(r"seconds|wall|cpu|_s$|per_s|time|finished|started")


def _strip_timing(value):
    if isinstance(value, dict):
        return {k: _strip_timing(v) for k, v in value.items() if not TIMING.search(k)}
    if isinstance(value, list):
        return [_strip_timing(v) for v in value]
    return value


def results(folder) -> dict[str, str]:
    """What must be identical between two runs of a stage: weights, Parquet, the CSV tables
    (less ``updates.csv``, which holds timings) and ``metrics.json`` less its timings and
    with the run folder's path (it names its policy folders) made relative."""
    out, run = {}, str(folder.parent)
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        if path.suffix in (".safetensors", ".parquet") or (
                path.suffix == ".csv" and path.name != "updates.csv"):
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
        elif path.name == "metrics.json":
            metrics = _strip_timing(json.loads(path.read_text().replace(run, "RUN")))
            out[rel] = json.dumps(metrics, sort_keys=True)
    return out


@pytest.fixture
def run_copy(tiny_run, tmp_path):
    """A copy of the tiny run to damage, and the original to compare with."""
    original = tiny_run[0]
    copy = tmp_path / "run"
    shutil.copytree(original, copy)
    return copy, original


def cli(out):
    return run_pipeline(out, *ARGS, timeout=900)


def one_error(proc) -> str:
    """The failed run's one ``error:`` line (and no traceback)."""
    assert proc.returncode == 2, proc.stderr[-3000:]
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    return lines[0]


def flip_bytes(path, n: int = 64) -> None:
    data = bytearray(path.read_bytes())
    for i in range(len(data) - n, len(data)):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


# The remedy reruns finetune and evaluate (most of the 90 s on 2 loaded cores): kept to
# ``expensive``; the default suite sees a remedy restore identical results in the corrupt
# shard's test (record, grid) and the kill during evaluate's.
@pytest.mark.parametrize("remedy", [False, pytest.param(True, marks=pytest.mark.expensive)],
                         ids=["error", "remedy"])
def test_a_policy_that_does_not_load_fails_evaluate_and_the_remedy_restores_it(run_copy,
                                                                                remedy):
    run, original = run_copy
    shutil.rmtree(run / "evaluate")
    meta = run / "finetune" / "grid" / "policy" / "policy.json"
    meta.write_text(meta.read_text()[:300])  # truncated
    line = one_error(cli(run))
    assert line.startswith(f"error: {meta}:") and "not valid JSON" in line
    assert line.endswith(f"Fix: delete the folder {run / 'finetune'} and rerun the same "
                         "command: stage finetune runs again and rewrites it")
    assert finished_print(RunLayout(run), "evaluate") is None  # not fingerprinted as done
    if not remedy:
        return
    shutil.rmtree(run / "finetune")  # the remedy
    proc = cli(run)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for stage in ("finetune", "evaluate"):
        assert results(run / stage) == results(original / stage) != {}, stage


def test_nan_and_flipped_weights_fail_the_stage_that_reads_them(run_copy):
    run, original = run_copy
    shutil.rmtree(run / "evaluate")
    folder = run / "generalist" / "policy"
    module = load_policy(folder).sb3_policy()
    with torch.no_grad():
        module.action_net.weight.fill_(float("nan"))
    save_policy(folder, module, scenario=sumo_grid.load_scenario("4lane"),
                trained_in="sumo", trainer="generalist")  # NaN with a matching digest
    line = one_error(cli(run))
    assert line.startswith(f"error: {folder / 'policy.safetensors'}: weights are not "
                           "finite (NaN or inf in action_net.weight)")
    assert f"Fix: delete the folder {run / 'generalist'} and rerun" in line
    shutil.rmtree(folder)
    shutil.copytree(original / "generalist" / "policy", folder)
    weights = run / "ippo" / "policies" / "agent_1" / "policy.safetensors"
    flip_bytes(weights)
    line = one_error(cli(run))
    assert line.startswith(f"error: {weights}: its sha256 ")
    assert f"Fix: delete the folder {run / 'ippo'} and rerun" in line
    assert finished_print(RunLayout(run), "evaluate") is None


def test_a_corrupt_shard_fails_grid_and_the_remedy_restores_it(run_copy):
    run, original = run_copy
    shard = sorted((run / "record" / "shards").glob("*.parquet"))[1]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    shutil.rmtree(run / "grid")
    line = one_error(cli(run))
    assert line.startswith(f"error: {shard}: its sha256 differs")
    assert f"Fix: delete the folder {run / 'record'} and rerun" in line
    shutil.rmtree(run / "record")
    proc = cli(run)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for stage in ("record", "grid"):
        assert results(run / stage) == results(original / stage) != {}, stage


def start(run):
    """The CLI in its own process group, unbuffered, so its progress can be followed."""
    return subprocess.Popen([sys.executable, "-m", "sumo_grid.run", *ARGS, f"out={run}",
                             "progress=false"], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True,
                            env=os.environ | {"PYTHONUNBUFFERED": "1"})


def wait_for(proc, text: str) -> None:
    for line in proc.stdout:
        if text in line:
            return
    raise AssertionError(f"the run ended (rc {proc.wait()}) before printing {text!r}")


def kill_group(proc) -> None:
    """kill -9 the run and its environment workers."""
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    proc.stdout.close()


def test_a_second_run_is_refused_and_a_kill_during_evaluate_resumes(run_copy):
    run, original = run_copy
    shutil.rmtree(run / "evaluate")
    first = start(run)
    try:
        wait_for(first, "[evaluate] running")
        os.killpg(first.pid, signal.SIGSTOP)  # holds the lock as long as this test needs
        line = one_error(cli(run))
        assert re.fullmatch(rf"error: {re.escape(str(run))} is being written by process "
                            rf"{first.pid} on \S+ since \S+ \(config [0-9a-f]{{16}}\); a run "
                            r"folder takes one run at a time\. Fix: .*", line), line
        os.killpg(first.pid, signal.SIGCONT)
        time.sleep(2)  # into the stage's episodes
        assert first.poll() is None, "evaluate ended before the kill"
    finally:
        kill_group(first)
    assert first.returncode == -signal.SIGKILL
    assert finished_print(RunLayout(run), "evaluate") is None
    proc = cli(run)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"took over the lock of process {first.pid}" in proc.stderr
    assert results(run / "evaluate") == results(original / "evaluate") != {}
    assert not (run / "run.lock").exists()


@pytest.mark.expensive
@pytest.mark.parametrize("stage", STAGE_ORDER)
def test_kill_during_each_stage_resumes_to_identical_results(run_copy, stage):
    run, original = run_copy
    wall = json.loads((original / stage / "timing.json").read_text())["wall_s"]
    shutil.rmtree(run / stage)
    first = start(run)
    try:
        wait_for(first, f"[{stage}] running")
        time.sleep(0.4 * wall)
        assert first.poll() is None, f"{stage} ended before the kill"
    finally:
        kill_group(first)
    proc = cli(run)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "took over the lock" in proc.stderr
    assert results(run / stage) == results(original / stage) != {}
