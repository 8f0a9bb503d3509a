"""``make study``'s commands by dry run (``make -n``; nothing is trained): the sweep over
the three seeds in both simulators, then the report over exactly the run folders the
sweep writes; the study's carries unpacked before the sweep and pruned after it."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_study_sweeps_three_seeds_in_both_simulators_and_reports_over_their_runs():
    from sumo_grid.run import compose, expand_sweeps

    # Under ``make test`` the parent make's variables (its ARGS) and its "Entering
    # directory" lines would reach this make: run it as a user would.
    drop = ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "ARGS", "STUDY_SEEDS", "STUDY_SIMS", "STUDY_OUT",
            "STUDY_SCENARIO", "STUDY_POPULATION", "STUDY_TAG")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    out = subprocess.run(["make", "--no-print-directory", "-n", "study", "STAMP=", "PY=python"],
                         cwd=ROOT, env=env, capture_output=True, text=True,
                         check=True).stdout.splitlines()
    sweep, prune, remove, report = out[-4:]
    # The benchmark: the paper's road and reward, recorded from the rule-based drivers.
    assert sweep.startswith("python -m sumo_grid.run -m seed=0,1,2 scenario=4lane_paper "
                            "simulator=sumo,highway record.demonstrators=drivers")
    # The carries of runs that finished go; the old report goes, the study's bundles
    # (runs/) and its carries of runs under way (carry/) stay.
    assert prune == ("python -m sumo_grid.study.carry prune "
                     "docs/results/study-4lane_paper-drivers/carry --bundles "
                     "docs/results/study-4lane_paper-drivers/runs")
    assert remove == ("test ! -d docs/results/study-4lane_paper-drivers || find "
                      "docs/results/study-4lane_paper-drivers -mindepth 1 -maxdepth 1 "
                      "! -name runs ! -name carry -exec rm -rf {} +")
    assert "bundles=docs/results/study-4lane_paper-drivers/runs" in sweep.split()
    assert report.startswith("python -m sumo_grid.report.crosssim ")
    words = report.split()
    out_at = words.index("--out")
    runs = words[3:out_at]
    assert words[out_at + 1] == "docs/results/study-4lane_paper-drivers"
    # The report names the one command that regenerates it.
    assert report.endswith('--command "make study STUDY_SEEDS=0,1,2 STUDY_SIMS=sumo,highway"')
    # The bundles the report reads are those of the runs the sweep writes.
    jobs = expand_sweeps(sweep.split()[4:])
    bundles = "docs/results/study-4lane_paper-drivers/runs"
    assert sorted(f"{bundles}/{Path(compose(job).out).name}" for job in jobs) == sorted(runs)
    assert len(runs) == 6 and {compose(job).simulator for job in jobs} == {"sumo", "highway"}


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_make_study_unpacks_the_studys_carries_before_its_runs(tmp_path):
    """A study whose carries are committed (``STUDY_OUT/carry/<run>/carry.json``) unpacks
    them into runs/ before the sweep, and only those (not the folder's README)."""
    out_dir = tmp_path / "study"
    for run in ("4lane_paper-sumo-drivers-seed1", "4lane_paper-highway-drivers-seed2"):
        (out_dir / "carry" / run).mkdir(parents=True)
        (out_dir / "carry" / run / "carry.json").write_text("{}")
    (out_dir / "carry" / "README.md").write_text("under way\n")
    drop = ("MAKEFLAGS", "MAKELEVEL", "MFLAGS", "ARGS")
    env = {k: v for k, v in os.environ.items() if k not in drop}
    lines = subprocess.run(["make", "--no-print-directory", "-n", "study", "STAMP=",
                            "PY=python", f"STUDY_OUT={out_dir}"], cwd=ROOT, env=env,
                           capture_output=True, text=True, check=True).stdout.splitlines()
    unpack = next(i for i, line in enumerate(lines) if "sumo_grid.study.carry unpack" in line)
    sweep = next(i for i, line in enumerate(lines) if "sumo_grid.run -m" in line)
    assert unpack < sweep
    words = lines[unpack].split()
    assert words[-2:] == ["--into", "runs/"]
    assert sorted(Path(w).name for w in words[4:-2]) == sorted(p.name for p in (
        out_dir / "carry").iterdir() if p.is_dir())
