"""Smoke test of analysis/parity_report.py: a tiny budget, both real simulators."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_parity_report_writes_table_and_figure(tmp_path):
    out = tmp_path / "parity"
    done = subprocess.run(
        [sys.executable, str(ROOT / "analysis" / "parity_report.py"), "--scenario", "4lane",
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
