"""A report for any scenario (issue 24 §3): the whole tiny study of a scenario other than
4lane, by the user's command, then its report: every table has rows, headings name the
run's own number of controlled vehicles, and the paper's columns (which describe 4lane
with 3 vehicles) are left out.

What each scenario adds: ``merge`` an on-ramp whose lane ends, 4 agents, two of them on
the ramp (default suite, about two minutes on 2 loaded cores); ``dense`` a team of 6 on 3
lanes; ``exit`` a network with a choice of route and 4 agents; ``crowd12`` 12 vehicles
sharing learners by preference group (learners.json). The last three are ``expensive``:
the same code path (a team other than 3) as ``merge``'s, a longer run."""

from __future__ import annotations

import pandas as pd
import pytest
from conftest import run_pipeline

import sumo_grid

TABLES = ("table1_sumo", "lanes_sumo", "finetune_sumo", "transfer")


@pytest.mark.parametrize("name", [
    "merge",
    pytest.param("dense", marks=pytest.mark.expensive),
    pytest.param("exit", marks=pytest.mark.expensive),
    pytest.param("crowd12", marks=pytest.mark.expensive),
])
def test_report_of_a_tiny_run(name, tmp_path):
    out = tmp_path / "run"
    proc = run_pipeline(out, f"scenario={name}", "budget=tiny")
    assert proc.returncode == 0, proc.stderr[-3000:]
    vehicles = len(sumo_grid.load_scenario(name).agent_names)
    assert vehicles != 3  # else this would not test the team size
    report = out / "report"
    for table in TABLES:
        numbers = pd.read_csv(report / f"{table}.csv")
        assert len(numbers) > 0, table
        assert "(paper)" not in (report / f"{table}.md").read_text(), table
    table1 = pd.read_csv(report / "table1_sumo.csv")
    assert set(table1["vehicles"]) == {vehicles}
    assert {"GRID", "BC", "AIRL", "Right Specialist", "Wrong Specialist"} <= set(
        table1["method"])
    assert not any(c.startswith("paper_") for c in table1.columns)
    lanes = pd.read_csv(report / "lanes_sumo.csv")
    assert set(lanes["vehicles"]) == {vehicles, 1}  # the team, and the generalists alone
    text = (report / "report.md").read_text()
    assert "(no data)" not in text
    assert f"trained and evaluated there, {vehicles} vehicles" in text
    assert f"vehicle-episode ({vehicles} vehicles)" in text  # the transfer matrix's
