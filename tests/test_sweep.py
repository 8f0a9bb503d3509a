"""``sumo-grid -m seed=0,1``: the runs fan out over processes, each equal to the same seed
run alone, each in its own run directory with its log; a failed run is one line and the
others finish; a bad job stops the sweep before any run starts."""

from __future__ import annotations

import subprocess
import sys

from sumo_grid.run import compose
from sumo_grid.sweep import LOG, runs_by_directory


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args, "budget=tiny",
                           "progress=false"], capture_output=True, text=True, timeout=900,
                          check=False)


def error_lines(proc: subprocess.CompletedProcess) -> list[str]:
    return [ln for ln in proc.stderr.splitlines() if ln.strip()]


def test_a_swept_seed_is_the_seed_run_alone(tmp_path, tiny_run):
    """Seed 0 of the sweep against the suite's whole tiny study, the same seed run alone."""
    alone, _ = tiny_run
    sweep = run_cli("-m", "seed=0,1", "stages=[rollout,ippo]", f"out={tmp_path}/s${{seed}}")
    assert sweep.returncode == 0, sweep.stdout + sweep.stderr
    assert "2 runs in 2 run directories" in sweep.stdout and "(processes)" in sweep.stdout
    swept = tmp_path / "s0"
    for name in ("rollout/metrics.json", "ippo/evaluation.csv",
                 *(f"ippo/policies/agent_{i}/policy.safetensors" for i in range(3))):
        assert (swept / name).read_bytes() == (alone / name).read_bytes(), name
    other = tmp_path / "s1" / "ippo" / "evaluation.csv"
    assert other.read_bytes() != (swept / "ippo" / "evaluation.csv").read_bytes()
    for seed in (0, 1):  # each run's output is in its own log, not on the terminal
        assert "[ippo] running" in (tmp_path / f"s{seed}" / LOG).read_text()
    assert "[ippo] running" not in sweep.stdout


def test_a_failed_run_is_one_line_and_the_others_finish(tmp_path):
    (tmp_path / "s1").mkdir()
    (tmp_path / "s1" / "rollout").write_text("a file where the stage's folder goes")
    proc = run_cli("-m", "seed=0,1", "stages=[rollout]", f"out={tmp_path}/s${{seed}}")
    assert proc.returncode == 2
    lines = error_lines(proc)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith("error: FileExistsError") and "seed=1" in lines[0]
    assert str(tmp_path / "s1" / LOG) in lines[0]
    assert "Traceback" in (tmp_path / "s1" / LOG).read_text()  # the whole story is there
    assert (tmp_path / "s0" / "rollout" / "metrics.json").is_file()


def test_a_bad_job_stops_the_sweep_before_any_run(tmp_path):
    proc = run_cli("-m", "scenario=4lane,nope", "stages=[rollout]",
                   f"out={tmp_path}/${{scenario}}")
    lines = error_lines(proc)
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "no scenario named 'nope'" in lines[0]
    assert not any(tmp_path.iterdir())  # not even the good job started


def test_runs_that_share_a_directory_run_in_turn():
    cfgs = [compose(["rollout.episodes=1", "out=x"]), compose(["rollout.episodes=2", "out=x"]),
            compose(["out=y"])]
    assert runs_by_directory(cfgs) == {"x": [0, 1], "y": [2]}
