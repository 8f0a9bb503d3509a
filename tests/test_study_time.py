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
from sumo_grid.launch import compose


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
    assert tab["tiny ratio"].tolist() == pytest.approx([1.0] * len(tab))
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


def test_a_stage_under_way_is_published_with_its_measured_rate(tiny_run, tmp_path):
    """A run stopped inside its generalist stage, with the grid stage's logs but not its
    timing: the page shows each stage's share of the work done (the rows its logs still
    hold), the rate, the time left, the stages not started and the finished ones' tables."""
    import shutil

    import pandas as pd

    from sumo_grid.analysis.study_time import grid_shape, in_progress

    run, _ = tiny_run
    copy = tmp_path / run.name
    (copy / "ippo").mkdir(parents=True)
    shutil.copy(run / "run.json", copy / "run.json")
    shutil.copy(run / "ippo" / "metrics.json", copy / "ippo" / "metrics.json")
    shutil.copytree(run / "rollout", copy / "rollout")  # a finished stage, with its table
    shutil.copytree(run / "grid" / "tb", copy / "grid" / "tb")  # every epoch, no timing
    logs = sorted((run / "generalist").rglob("updates.csv"))
    assert len(logs) >= 2  # the generalist and its controls
    done = seconds = 0.0
    for log in logs:
        rows = pd.read_csv(log).iloc[:1]  # stopped after one update each
        target = copy / log.relative_to(run)
        target.parent.mkdir(parents=True, exist_ok=True)
        rows.to_csv(target, index=False)
        done, seconds = done + rows["env_steps"].max(), seconds + rows["seconds"].sum()
    cfg = OmegaConf.create(json.loads((run / "run.json").read_text())["config"])
    work = stage_work(cfg, metrics(run, "ippo")["n_envs"])
    rows = {r["stage"]: r for r in in_progress(copy).to_dict("records")}
    assert set(rows) == {"generalist", "grid"}
    gen = rows["generalist"]
    assert gen["steps"] == len(logs) and gen["of"] == work["generalist"].amount
    assert gen["done"] == pytest.approx(done / work["generalist"].amount) and gen["done"] < 1
    assert gen["per s"] == pytest.approx(done / seconds)
    assert gen["left (min)"] == pytest.approx((work["generalist"].amount - done)
                                              / (done / seconds) / 60)
    epochs, fits, _ = grid_shape(cfg)
    # A fit's first epoch has no start stamp; early stopping can end a fit sooner.
    assert 0 < rows["grid"]["done"] <= (epochs * fits - fits) / (epochs * fits) + 1e-9
    out = tmp_path / "time.md"
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.analysis.study_time", str(copy),
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    assert "## Runs that have not finished" in text
    waiting = text.split("Not started in")[1].splitlines()[0]
    assert "record" in waiting and "generalist" not in waiting and "grid" not in waiting
    assert "finished stage rollout: `rollout/table.md`" in text
    assert (run / "rollout" / "table.md").read_text().strip() in text


def test_budget_study_loads_and_its_stage_work_is_what_its_settings_say():
    """``budget=study`` (the budget ladder's preset) composes, and the work study_time
    projects for it is the preset's settings over the default's: the generalist,
    fine-tuning and AIRL steps scale with their updates, GRID's work with the recorded
    episodes, the record stage's episodes are the levels' plus the expert ones, and every
    stage the preset leaves alone keeps its work."""
    base = ["scenario=4lane_paper", "simulator=sumo", "record.demonstrators=drivers"]
    default, study = compose([*base, "budget=default"]), compose([*base, "budget=study"])
    assert study.budget == "study"
    was, now = stage_work(default, 2), stage_work(study, 2)

    def ratio(key: str) -> float:
        return OmegaConf.select(study, key) / OmegaConf.select(default, key)

    assert now["generalist"].amount == \
        was["generalist"].amount * ratio("generalist.ppo.updates")
    assert now["finetune"].amount == was["finetune"].amount * ratio("finetune.ppo.updates")
    assert now["baselines"].amount == \
        was["baselines"].amount * ratio("baselines.airl.ppo.updates")
    assert now["grid"].amount == pytest.approx(was["grid"].amount * ratio("record.episodes"))
    levels = (was["record"].amount - default.record.expert_episodes) / default.record.episodes
    assert now["record"].amount == \
        levels * study.record.episodes + study.record.expert_episodes
    for stage in set(was) - {"generalist", "finetune", "baselines", "grid", "record"}:
        assert now[stage].amount == was[stage].amount, stage
    # The preset's AIRL is the budget ladder's absorbing-state control.
    assert study.baselines.airl.absorbing is True and default.baselines.airl.absorbing is False
