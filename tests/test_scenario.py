"""Scenario loading: the shipped scenario types correctly, and broken files are answered.

The corpus below covers schema errors, semantic errors, paths that are missing or escape
the scenario's folder, malformed SUMO files and XML attacks. Each must raise ScenarioError
naming the file and, where the problem has one, the line.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

import sumo_grid
from sumo_grid.scenario import ScenarioError
from sumo_grid.scenario.loader import NETWORKS_DIR, SCENARIOS_DIR

GOOD = (SCENARIOS_DIR / "4lane.xml").read_text()
ROUTES = (SCENARIOS_DIR / "4lane.rou.xml").read_text()
NET = (NETWORKS_DIR / "4lane.net.xml").read_text()


def test_shipped_scenario_types(scenario):
    assert scenario.name == "4lane" and scenario.version == 2
    assert scenario.lanes == 4
    assert [a.preferred_lane for a in scenario.population.agents] == [3, 2, 1]
    assert scenario.held_out_lane == 0
    assert scenario.reward.lane_preference == 0.1
    assert scenario.reward.high_speed == 1.0 and scenario.reward.collision == -0.5
    assert (scenario.reward.speed_min, scenario.reward.speed_max) == (20, 30)
    assert scenario.timing.max_steps == 40 and scenario.timing.substeps == 10
    assert scenario.target_speeds == (20.0, 25.0, 30.0)
    assert scenario.network.straight and scenario.network.lane_width == 4.0
    assert scenario.feature_ranges()["y"] == (-16.0, 16.0)


def test_load_by_path_equals_by_name(scenario):
    assert sumo_grid.load_scenario(SCENARIOS_DIR / "4lane.xml") == scenario


def test_groups_expand_to_named_agents(tmp_path):
    text = GOOD.replace(
        '<agent preferred_lane="3"/>\n    <agent preferred_lane="2"/>\n'
        '    <agent preferred_lane="1"/>',
        '<group count="4" preferred_lane="2"/>\n    <agent preferred_lane="0"/>')
    (tmp_path / "4lane.rou.xml").write_text(ROUTES)
    path = tmp_path / "groups.xml"
    path.write_text(text)
    s = sumo_grid.load_scenario(path)
    assert s.agent_names == tuple(f"agent_{i}" for i in range(5))
    assert [a.preferred_lane for a in s.population.agents] == [2, 2, 2, 2, 0]


def test_overrides(scenario):
    s = scenario.with_overrides(duration=10, agents=2, density=0, reward_collision=-1.0)
    assert s.timing.max_steps == 10 and len(s.agent_names) == 2
    assert s.traffic.routes_file is None and s.reward.collision == -1.0
    with pytest.raises(TypeError, match="unknown scenario override 'durration'"):
        scenario.with_overrides(durration=10)


BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
]>
<scenario name="&lol3;" version="1"/>
"""
EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE scenario [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>
<scenario name="x" version="1"><description>&xxe;</description></scenario>
"""


def edit(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new)


# name -> (scenario text, extra files {name: text}, expected message fragment, has line)
BROKEN: dict[str, tuple[str, dict[str, str], str, bool]] = {
    "malformed_xml": (GOOD.replace("</population>", ""), {}, "malformed XML", True),
    "entity_bomb": (BILLION_LAUGHS, {}, "DOCTYPE and ENTITY", True),
    "external_entity": (EXTERNAL, {}, "DOCTYPE and ENTITY", True),
    "unknown_element": (edit("<actions ", "<wheels/>\n  <actions "), {}, "wheels", True),
    "missing_duration": (edit(' duration="40"', ""), {}, "duration", True),
    "duration_not_a_number": (edit('duration="40"', 'duration="long"'), {}, "duration", True),
    "negative_duration": (edit('duration="40"', 'duration="-4"'), {}, "duration", True),
    "zero_group_count": (edit('<agent preferred_lane="1"/>', '<group count="0"/>'), {},
                         "count", True),
    "lane_out_of_range": (edit('<agent preferred_lane="1"/>', '<agent preferred_lane="4"/>'),
                          {}, "preferred_lane=4 does not exist", True),
    "held_out_lane_out_of_range": (edit('held_out_lane="0"', 'held_out_lane="9"'), {},
                                   "held_out_lane=9", True),
    "coefficient_not_a_number": (edit('collision="-0.5"', 'collision="big"'), {}, "collision",
                                 True),
    "coefficient_nan": (edit('collision="-0.5"', 'collision="NaN"'), {}, "finite", True),
    "unknown_network_name": (edit('<network name="4lane"/>', '<network name="6lane"/>'), {},
                             "no shipped network named '6lane'", True),
    "missing_network_file": (edit('<network name="4lane"/>', '<network file="gone.net.xml"/>'),
                             {}, "file not found", True),
    "escaping_network_path": (edit('<network name="4lane"/>',
                                   '<network file="../outside.net.xml"/>'), {},
                              "outside the scenario's folder", True),
    "escaping_routes_path": (edit('routes="4lane.rou.xml"', 'routes="/etc/hosts"'), {},
                             "outside the scenario's folder", True),
    "missing_routes_file": (GOOD, {"4lane.rou.xml": None}, "file not found", True),
    "route_with_unknown_edge": (GOOD, {"4lane.rou.xml": ROUTES.replace(
        'edges="highway"', 'edges="highway ramp"')}, "edge 'ramp' is not in", True),
    "malformed_network": (edit('<network name="4lane"/>', '<network file="bad.net.xml"/>'),
                          {"bad.net.xml": NET.replace('numLanes', 'lanes').replace(
                              'index="0"', 'index="zero"')}, "net_file.xsd", True),
    "routes_and_density": (edit('routes="4lane.rou.xml"', 'routes="4lane.rou.xml" density="5"'),
                           {}, "exactly one of routes= or density=", True),
    "spawn_beyond_road": (edit('spawn_max="600"', 'spawn_max="9000"'), {}, "spawn range", True),
    "period_not_multiple": (edit('decision_period="1.0"', 'decision_period="0.25"'), {},
                            "whole number of steps", False),
    "unknown_route_edge": (edit('<population ', '<population route="nowhere" '), {},
                           "route edge 'nowhere'", True),
    "speeds_not_increasing": (edit('target_speeds="20 25 30"', 'target_speeds="30 25 20"'), {},
                              "strictly increasing", True),
    "wrong_root": ('<?xml version="1.0"?>\n<routes/>\n', {}, "routes", True),
}


def materialise(tmp_path: Path, name: str) -> Path:
    text, extra, _, _ = BROKEN[name]
    folder = tmp_path / "scenarios"
    folder.mkdir()
    (folder / "4lane.rou.xml").write_text(ROUTES)
    for fname, content in extra.items():
        if content is None:
            (folder / fname).unlink()
        else:
            (folder / fname).write_text(content)
    (tmp_path / "outside.net.xml").write_text(NET)
    path = folder / f"{name}.xml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_broken_scenario_names_file_and_line(tmp_path, name):
    path = materialise(tmp_path, name)
    with pytest.raises(ScenarioError) as info:
        sumo_grid.load_scenario(path)
    err, (_, _, fragment, has_line) = info.value, BROKEN[name]
    message = str(err)
    assert fragment in message
    assert Path(err.file).name in message
    assert "Fix:" in message
    if has_line:
        assert err.line is not None and re.search(rf":{err.line}:", message)
    assert isinstance(err, ValueError)


def test_corpus_is_large_enough():
    assert len(BROKEN) >= 15


def test_entity_is_never_expanded(tmp_path):
    path = materialise(tmp_path, "external_entity")
    with pytest.raises(ScenarioError) as info:
        sumo_grid.load_scenario(path)
    assert "root:" not in str(info.value)  # nothing of /etc/passwd leaked into the message


@pytest.mark.parametrize("name", ["entity_bomb", "lane_out_of_range", "missing_network_file"])
def test_cli_prints_one_line_and_fails(tmp_path, name):
    path = materialise(tmp_path, name)
    proc = subprocess.run(
        [sys.executable, "-m", "sumo_grid.run", f"scenario={path}", f"out={tmp_path / 'run'}"],
        capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error:") and path.name in lines[0]
    assert "Traceback" not in proc.stderr + proc.stdout
