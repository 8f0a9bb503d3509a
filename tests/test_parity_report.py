"""Smoke test of ``python -m sumo_grid.analysis.parity_report``: a tiny budget, both real
simulators."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_parity_report_writes_table_and_figure(tmp_path):
    out = tmp_path / "parity"
    done = subprocess.run(
        [sys.executable, "-m", "sumo_grid.analysis.parity_report", "--scenario", "4lane",
         "--episodes", "1", "--duration", "3", "--policies", "idle", "lane_keeping",
         "--out", str(out)],
        capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    table = (out / "parity.md").read_text()
    for needle in ("| idle | sumo |", "| idle | highway |", "| lane_keeping | highway |",
                   "lane 3", "agent_2 return", "why"):
        assert needle in table
    assert (out / "parity.png").stat().st_size > 10_000
    assert "| idle | sumo |" in done.stdout


def test_report_has_the_parity_verdict_and_a_before_after_table(tmp_path):
    out = tmp_path / "parity"
    args = [sys.executable, "-m", "sumo_grid.analysis.parity_report", "--scenario", "4lane",
            "--episodes", "1", "--duration", "2", "--policies", "idle", "--lane-change-seeds", "1",
            "--out", str(out)]
    first = subprocess.run(args, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "Background parity: " in (out / "parity.md").read_text()
    assert "Background lane changes per vehicle-minute" in (out / "parity.md").read_text()
    before = tmp_path / "before.json"
    before.write_text((out / "parity.json").read_text())
    again = subprocess.run([*args, "--before", str(before)], capture_output=True, text=True,
                           timeout=240, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    text = (out / "parity.md").read_text()
    assert "crash gap before -> after" in text and "Policies within both margins:" in text


@pytest.mark.expensive
def test_background_parity_within_margins_over_50_seeds():
    """Issue 11's targets: per built-in policy, crash rates at most 0.1 apart and general
    returns at most 10% apart between SUMO and the twin, over 50 seeds (long: the twin)."""
    from sumo_grid.analysis import parity_report as pr

    runs = pr.collect("4lane", 50, 0, pr.POLICIES)
    found = pr.margins(pr.summarise(runs, 4), pr.POLICIES)
    assert all(m["crash_ok"] and m["general_ok"] for m in found.values()), found
