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
    assert scenario.name == "4lane" and scenario.version == 3
    assert scenario.lanes == 4
    assert [a.preferred_lane for a in scenario.population.agents] == [3, 2, 1]
    assert scenario.held_out_lane == 0
    # The reward the demonstrators are trained on (docs/notes/one_reward.md).
    assert scenario.reward.lane_preference == 1.0
    assert scenario.reward.high_speed == 1.0 and scenario.reward.collision == -7.0
    assert scenario.reward.headway == -3.0 and scenario.reward.min_headway == 1.5
    assert (scenario.reward.speed_min, scenario.reward.speed_max) == (20, 30)
    assert scenario.timing.max_steps == 40 and scenario.timing.substeps == 10
    assert scenario.target_speeds == (20.0, 25.0, 30.0)
    assert scenario.network.straight and scenario.network.lane_width == 4.0
    assert scenario.feature_ranges()["y"] == (-16.0, 16.0)


def test_paper_reward_variant_shares_the_road(scenario):
    paper = sumo_grid.load_scenario("4lane_paper")
    assert (paper.name, paper.version) == ("4lane_paper", 1)
    r = paper.reward
    assert (r.lane_preference, r.high_speed, r.collision, r.headway) == (0.1, 1.0, -0.5, 0.0)
    assert paper.network.net_file == scenario.network.net_file
    assert paper.traffic == scenario.traffic and paper.population == scenario.population
    assert (paper.timing, paper.observation) == (scenario.timing, scenario.observation)


def test_load_by_path_equals_by_name(scenario):
    assert sumo_grid.load_scenario(SCENARIOS_DIR / "4lane.xml") == scenario


def test_groups_expand_to_named_agents(tmp_path):
    text = GOOD.replace(
        '<agent preferred_lane="3"/>\n    <agent preferred_lane="2"/>\n'
        '    <agent preferred_lane="1"/>',
        '<group count="4" preferred_lane="2"/>\n    <agent preferred_lane="3"/>')
    (tmp_path / "4lane.rou.xml").write_text(ROUTES)
    path = tmp_path / "groups.xml"
    path.write_text(text)
    s = sumo_grid.load_scenario(path)
    assert s.agent_names == tuple(f"agent_{i}" for i in range(5))
    assert [a.preferred_lane for a in s.population.agents] == [2, 2, 2, 2, 3]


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
    "coefficient_not_a_number": (edit('collision="-7.0"', 'collision="big"'), {}, "collision",
                                 True),
    "coefficient_nan": (edit('collision="-7.0"', 'collision="NaN"'), {}, "finite", True),
    "headway_not_a_number": (edit('headway="-3.0"', 'headway="close"'), {}, "headway", True),
    "headway_infinite": (edit('headway="-3.0"', 'headway="-INF"'), {}, "finite", True),
    "min_headway_zero": (edit('min_headway="1.5"', 'min_headway="0"'), {}, "min_headway",
                         True),
    "min_headway_huge": (edit('min_headway="1.5"', 'min_headway="1e9"'), {},
                         "outside [0.01, 100]", True),
    "headway_without_its_features": (edit('features="presence x y vx vy"',
                                          'features="presence x y vy"'), {},
                                     "features lack vx", True),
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
    # Values without an upper bound would hang a reset or exhaust memory.
    "warmup_huge": (edit('warmup="0"', 'warmup="1e12"'), {}, "outside [0, 3600]", True),
    "group_count_huge": (edit('<agent preferred_lane="1"/>',
                              '<group count="100000000" preferred_lane="1"/>'), {},
                         "outside [1, 1000]", True),
    "vehicles_huge": (edit('vehicles="64"', 'vehicles="100000000"'), {}, "outside", True),
    "vehicles_beyond_road": (edit('vehicles="64"', 'vehicles="5000"'), {}, "do not fit",
                             True),
    "density_huge": (edit('routes="4lane.rou.xml" vehicles="64"', 'density="1e6"'), {},
                     "outside [0, 100]", True),
    "perception_huge": (edit('perception="200"', 'perception="1e9"'), {}, "outside", True),
    "observed_vehicles_huge": (edit('vehicles="5"', 'vehicles="100000"'), {}, "outside", True),
    "decel_huge": (edit('decel="5"', 'decel="1000"'), {}, "outside [0.1, 20]", True),
    "step_below_sumo_minimum": (edit('step_length="0.1"', 'step_length="0.0001"'), {},
                                "outside [0.001, 1]", True),
    "too_many_target_speeds": (edit('target_speeds="20 25 30"', 'target_speeds="' + " ".join(
        str(v) for v in range(11)) + '"'), {}, "has 11 speeds", True),
    # Values SUMO would refuse only at reset.
    "initial_speed_above_max_speed": (edit('initial_speed="25"', 'initial_speed="35"').replace(
        'max_speed="40"', 'max_speed="32"'), {}, "above the agents' max_speed 32", True),
    "initial_speed_above_limit": (edit('initial_speed="25"', 'initial_speed="35"'), {},
                                  "speed limit 30", True),
    "target_speed_above_max_speed": (edit('target_speeds="20 25 30"',
                                          'target_speeds="20 25 50"'), {}, "max_speed 40",
                                     True),
    "route_file_undefined_route": (GOOD, {"4lane.rou.xml": ROUTES.replace(
        'id="lane2" route="main"', 'id="lane2" route="nope"')}, "uses route 'nope'", True),
    "route_file_undefined_type": (GOOD, {"4lane.rou.xml": ROUTES.replace(
        'id="lane1" route="main" type="background"', 'id="lane1" route="main" type="truck"')},
                                  "has type 'truck'", True),
    "route_file_depart_lane_beyond_road": (GOOD, {"4lane.rou.xml": ROUTES.replace(
        'departLane="3"', 'departLane="7"')}, "departLane='7'", True),
    "route_file_type_clash": (GOOD, {"4lane.rou.xml": ROUTES.replace(
        '<vType id="background"', '<vType id="sumo_grid_agent"').replace(
        'type="background"', 'type="sumo_grid_agent"')}, "reserves", True),
    "route_file_route_repeats_edge": (GOOD, {"4lane.rou.xml": ROUTES.replace(
        'edges="highway"', 'edges="highway highway"')}, "repeats an edge", True),
    "route_file_without_flow": (GOOD, {"4lane.rou.xml": re.sub(
        r"\s*<flow [^>]*/>", "", ROUTES)}, "has no <flow>", True),
    "density_route_missing_edge": (edit('routes="4lane.rou.xml" vehicles="64"',
                                        'density="5" route="nowhere"'), {},
                                   "traffic route edge 'nowhere'", True),
    "normalize_with_all_coefficients_zero": (edit(
        'high_speed="1.0" collision="-7.0" lane_preference="1.0"',
        'high_speed="0" collision="0" lane_preference="0"').replace(
        'headway="-3.0"', 'headway="0"').replace(
        'normalize="false"', 'normalize="true"'), {}, "an empty range", True),
    # Accepted today but meaningless.
    "empty_target_speeds": (edit('target_speeds="20 25 30"', 'target_speeds=""'), {},
                            "has 0 speeds", True),
    "held_out_lane_is_preferred": (edit('held_out_lane="0"', 'held_out_lane="1"'), {},
                                   "preferred lane of agent_2", True),
    "population_route_repeats_edge": (edit('<population ', '<population route="highway '
                                           'highway" '), {}, "repeats edge", True),
    "impossible_capacity": (edit('<agent preferred_lane="1"/>',
                                 '<group count="30" preferred_lane="1"/>'), {},
                            "m of spawn range", True),
    "range_given_twice": (edit('<range feature="x" min="-200" max="200"/>',
                               '<range feature="x" min="-200" max="200"/>\n    '
                               '<range feature="x" min="-100" max="100"/>'), {},
                          "a second range for x", True),
    "feature_twice": (edit('features="presence x y vx vy"', 'features="presence x x"'), {},
                      "names a feature twice", True),
    "spawn_range_reversed": (edit('spawn_min="200"', 'spawn_min="700"'), {}, "spawn range",
                             True),
    "traffic_speeds_reversed": (edit('<traffic ', '<traffic speed_min="25" speed_max="21" '),
                                {}, "speed_min is above speed_max", True),
    "reward_speed_range_reversed": (edit('speed_min="20" speed_max="30"',
                                         'speed_min="30" speed_max="20"'), {},
                                    "reward speed_min must be below", True),
    "duration_below_period": (edit('duration="40"', 'duration="0.5"'), {},
                              "shorter than one decision period", True),
    "routes_without_vehicles": (edit(' vehicles="64"', ''), {}, "routes= needs vehicles=",
                                True),
    "start_lane_crowded": (edit('<agent preferred_lane="1"/>',
                                '<group count="7" start_lane="1"/>'), {},
                           "7 agents start in lane 1", True),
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
    assert len(BROKEN) >= 40


def test_xsd_boolean_whitespace_is_read_as_xsd_reads_it(tmp_path):
    path = tmp_path / "s.xml"
    (tmp_path / "4lane.rou.xml").write_text(ROUTES)
    path.write_text(edit('normalize="false"', 'normalize=" true "'))
    assert sumo_grid.load_scenario(path).reward.normalize is True


def test_defaults_come_from_the_dataclasses(tmp_path):
    from sumo_grid.scenario.model import ObservationConfig, RewardConfig, Timing

    text = re.sub(r"\s*<reward[^>]*/>", "", GOOD)
    text = re.sub(r"\s*<observation.*?</observation>", "", text, flags=re.DOTALL)
    text = re.sub(r"\s*<actions[^>]*/>", "", text).replace(' warmup="0"', "")
    (tmp_path / "4lane.rou.xml").write_text(ROUTES)
    path = tmp_path / "s.xml"
    path.write_text(text)
    s = sumo_grid.load_scenario(path)
    assert s.reward == RewardConfig() and s.observation == ObservationConfig()
    assert s.timing.warmup == Timing.warmup and s.target_speeds == (20.0, 25.0, 30.0)


def test_limits_allow_a_large_population_on_a_long_road(tmp_path):
    text = edit('<agent preferred_lane="3"/>\n    <agent preferred_lane="2"/>\n'
                '    <agent preferred_lane="1"/>', '<group count="150" preferred_lane="2"/>')
    text = text.replace('spawn_min="200" spawn_max="600" spacing="30"',
                        'spawn_min="0" spawn_max="2500" spacing="5"')
    (tmp_path / "4lane.rou.xml").write_text(ROUTES)
    path = tmp_path / "s.xml"
    path.write_text(text)
    assert len(sumo_grid.load_scenario(path).agent_names) == 150


def test_entity_is_never_expanded(tmp_path):
    path = materialise(tmp_path, "external_entity")
    with pytest.raises(ScenarioError) as info:
        sumo_grid.load_scenario(path)
    assert "root:" not in str(info.value)  # nothing of /etc/passwd leaked into the message


@pytest.mark.parametrize("name", ["entity_bomb", "lane_out_of_range", "missing_network_file",
                                  "route_file_depart_lane_beyond_road"])
def test_cli_prints_one_line_and_fails(tmp_path, capsys, name):
    """The entity bomb as a command (a subprocess with a timeout, should the parser expand
    it); the others through ``main``, the console script's function, in this process."""
    from sumo_grid.run import main

    path = materialise(tmp_path, name)
    args = [f"scenario={path}", f"out={tmp_path / 'run'}"]
    if name == "entity_bomb":
        proc = subprocess.run([sys.executable, "-m", "sumo_grid.run", *args],
                              capture_output=True, text=True, timeout=120, check=False)
    else:
        proc = subprocess.CompletedProcess(args, main(args), *capsys.readouterr())
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    with pytest.raises(ScenarioError) as info:  # the file at fault: scenario or route file
        sumo_grid.load_scenario(path)
    assert lines[0].startswith("error:") and Path(info.value.file).name in lines[0]
    assert f":{info.value.line}:" in lines[0]
    assert "Traceback" not in proc.stderr + proc.stdout


@pytest.mark.parametrize(("key", "value"), [("warmup", 1e12), ("duration", 1e9),
                                            ("step_length", 1e-5), ("perception", 1e9),
                                            ("density", 1e8)])
def test_overrides_are_bounded_too(scenario, key, value):
    with pytest.raises(ValueError, match=r"outside|must lie in"):
        scenario.with_overrides(**{key: value})
