"""The study-time page (``sumo_grid.analysis.study_time``) on the session's tiny run: each
stage's work computed from the configuration is the work the stage itself reports, the
page has a row per timed stage, and a projection to the run's own budget is the run."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from omegaconf import OmegaConf

from sumo_grid.analysis.study_time import measured, stage_work, table


def metrics(run, stage):
    return json.loads((run / stage / "metrics.json").read_text())


def test_stage_work_is_what_the_stages_report(tiny_run):
    run, _ = tiny_run
    cfg = OmegaConf.create(json.loads((run / "run.json").read_text())["config"])
    n_envs = metrics(run, "ippo")["n_envs"]
    work = stage_work(cfg, n_envs)
    assert work["ippo"].amount == metrics(run, "ippo")["training"]["env_steps"]
    gen = metrics(run, "generalist")
    steps = gen["training"]["env_steps"] + sum(c["training"]["env_steps"]
                                               for c in gen["controls"].values())
    assert work["generalist"].amount == steps
    assert work["baselines"].amount == metrics(run, "baselines")["airl"]["training"][
        "env_steps"]
    tune = metrics(run, "finetune")
    assert work["finetune"].amount == tune["env_steps_each"] * len(tune["policies"])
    rec = metrics(run, "record")
    assert work["record"].amount == (len(rec["checkpoints"]) * rec["episodes_per_checkpoint"]
                                     + rec["expert"]["episodes"])


def test_the_page_has_every_timed_stage_and_projects_its_own_budget_to_itself(tiny_run,
                                                                             tmp_path):
    run, _ = tiny_run
    frame = measured(run)
    assert set(frame["stage"]) == {"rollout", "ippo", "record", "grid", "generalist",
                                   "baselines", "finetune", "evaluate"}
    tab = table(frame, "tiny")
    assert tab["ratio"].tolist() == pytest.approx([1.0] * len(tab))
    assert tab["tiny CPU (min)"].tolist() == pytest.approx(tab["CPU (min)"].tolist())
    out = tmp_path / "time.md"
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.analysis.study_time", str(run),
                           "--budget", "paper", "--out", str(out)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    assert "paper CPU (min)" in text and "| sumo" in text
    bad = subprocess.run([sys.executable, "-m", "sumo_grid.analysis.study_time",
                          str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and bad.stderr.startswith("error: no run.json")
