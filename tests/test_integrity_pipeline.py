"""A stage never kept on upstream output that is not the current configuration's: each
stage records the upstream fingerprints it ran against (``upstream.json``); a stage whose
upstream folder is missing, unfinished or another configuration's is refused, naming the
stages to run first; a kept stage whose recorded prints differ from its upstream's runs
again. Two small stages of our own on the real ``run_stages``."""

from __future__ import annotations

import json

import pytest
from omegaconf import OmegaConf

from sumo_grid import pipeline
from sumo_grid.pipeline import StaleUpstreamError, run_stages


@pytest.fixture
def two_stages(monkeypatch):
    """Stage ``make`` writes its config value; stage ``use`` copies what ``make`` wrote."""
    monkeypatch.setattr(pipeline, "STAGES", {})
    ran: list[str] = []

    @pipeline.stage("make", inputs=("x",))
    def make(ctx):
        ran.append("make")
        (ctx.dir / "value").write_text(str(ctx.cfg.x))
        return {"x": ctx.cfg.x}

    @pipeline.stage("use", inputs=("y",), after=("make",))
    def use(ctx):
        ran.append("use")
        return {"saw": (ctx.upstream("make") / "value").read_text()}

    return ran


def run(tmp_path, names, x=0, y=0, **kw):
    return run_stages(OmegaConf.create({"x": x, "y": y}), tmp_path, names, log=lambda _: None,
                      **kw)


def test_each_stage_records_the_upstream_prints_it_ran_against(tmp_path, two_stages):
    run(tmp_path, [])
    recorded = json.loads((tmp_path / "use" / "upstream.json").read_text())
    assert recorded == {"make": (tmp_path / "make" / "fingerprint").read_text().strip()}
    assert json.loads((tmp_path / "make" / "upstream.json").read_text()) == {}
    assert two_stages == ["make", "use"]
    run(tmp_path, [])
    assert two_stages == ["make", "use"]  # both up to date


def test_a_stage_on_another_configurations_upstream_is_refused(tmp_path, two_stages):
    run(tmp_path, [], x=0)
    run(tmp_path, ["make"], x=1)  # a later run with another x rewrote make alone
    with pytest.raises(StaleUpstreamError, match=r"stage use needs the output of make as "
                                                 r"this configuration makes it, but .*make "
                                                 r"holds the output of another configuration"
                                                 r"\. Fix: run it first "
                                                 r"\(stages=\[make,use\]\)"):
        run(tmp_path, ["use"], x=0)  # before: kept in silence, seeing make's x=1
    assert run(tmp_path, ["make", "use"], x=0)["use"] == {"saw": "0"}


def test_a_stage_whose_upstream_is_missing_or_unfinished_is_refused(tmp_path, two_stages):
    run(tmp_path, [])
    (tmp_path / "make" / "fingerprint").unlink()  # make was interrupted on a rerun
    with pytest.raises(StaleUpstreamError, match=r"make is unfinished"):
        run(tmp_path, ["use"])
    import shutil

    shutil.rmtree(tmp_path / "make")
    with pytest.raises(StaleUpstreamError, match=r"make is missing"):
        run(tmp_path, ["use"])


def test_a_kept_stage_whose_recorded_upstream_differs_runs_again(tmp_path, two_stages):
    run(tmp_path, [])
    # What a folder from before this check could hold: use ran against another make.
    (tmp_path / "use" / "upstream.json").write_text(json.dumps({"make": "0123456789abcdef"}))
    run(tmp_path, ["use"])
    assert two_stages == ["make", "use", "use"]
    run(tmp_path, ["use"])  # recorded again: kept from now on
    assert two_stages == ["make", "use", "use"]
    (tmp_path / "use" / "upstream.json").unlink()  # a folder from before the record
    run(tmp_path, ["use"])
    assert two_stages == ["make", "use", "use"]


def test_the_cli_refuses_in_one_line_naming_the_stages(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.run", "stages=[record]",
                           "budget=tiny", f"out={out}", "progress=false"],
                          capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[-1] == (
        f"error: stage record needs the output of ippo as this configuration makes it, but "
        f"{out / 'ippo'} is missing. Fix: run it first (stages=[ippo,record])")
    assert "Traceback" not in proc.stderr and not (out / "run.lock").exists()


def test_an_interrupted_stage_times_every_sitting(tmp_path, monkeypatch):
    """A stage interrupted (Ctrl-C, SIGTERM) and resumed reports in ``timing.json`` the
    time of all its sittings, not of the last only; until it finishes it has no
    ``timing.json`` (what marks a finished stage to the study's time tables)."""
    import time

    monkeypatch.setattr(pipeline, "STAGES", {})
    sittings = []

    @pipeline.stage("slow", inputs=("x",))
    def slow(ctx):
        sittings.append(1)
        time.sleep(0.3)
        if len(sittings) < 3:
            raise KeyboardInterrupt  # stopped twice, then it finishes
        return {}

    cfg = OmegaConf.create({"x": 0, "y": 0})
    for _ in range(2):
        with pytest.raises(KeyboardInterrupt):
            run_stages(cfg, tmp_path, [], log=lambda _: None)
        assert not (tmp_path / "slow" / "timing.json").exists()
    assert json.loads((tmp_path / "slow" / pipeline.PARTIAL_TIMING).read_text())["sittings"] == 2
    run_stages(cfg, tmp_path, [], log=lambda _: None)
    timing = json.loads((tmp_path / "slow" / "timing.json").read_text())
    assert timing["sittings"] == 3 and timing["wall_s"] >= 0.9
    assert not (tmp_path / "slow" / pipeline.PARTIAL_TIMING).exists()
    # Another configuration's interrupted sitting is not counted.
    (tmp_path / "slow" / "fingerprint").unlink()
    (tmp_path / "slow" / pipeline.PARTIAL_TIMING).write_text(
        json.dumps({"wall_s": 99.0, "cpu_s": 99.0, "sittings": 5, "print": "another"}))
    run_stages(cfg, tmp_path, [], log=lambda _: None)
    timing = json.loads((tmp_path / "slow" / "timing.json").read_text())
    assert timing["sittings"] == 1 and timing["wall_s"] < 99


def test_an_option_added_at_its_reproducing_value_keeps_the_fingerprints(two_stages,
                                                                          monkeypatch):
    """``pipeline.ADDED_OPTIONS``: a stage's fingerprint is the one it had before the
    option existed while the option holds the value that reproduces the old runs (so
    their bundles still match), and changes with any other value."""
    monkeypatch.setattr(pipeline, "ADDED_OPTIONS", {"x.new": False})
    before = pipeline.stage_prints(OmegaConf.create({"x": {"a": 1}, "y": 0}))
    same = pipeline.stage_prints(OmegaConf.create({"x": {"a": 1, "new": False}, "y": 0}))
    other = pipeline.stage_prints(OmegaConf.create({"x": {"a": 1, "new": True}, "y": 0}))
    assert same == before
    assert other["make"] != before["make"] and other["use"] != before["use"]
