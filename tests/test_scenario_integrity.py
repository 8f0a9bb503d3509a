"""Issue 21, part B: what an adversarial pass found in scenarios and the two simulators.

Every case is a scenario (or network) the loader must answer at load with file, line and
remedy, or one that both simulators must run alike. The small networks are built from the
plain-XML sources in ``tests/corpus`` with the netconvert the SUMO wheel ships (about a
second each, once per module); everything else is the shipped ``4lane`` and ``exit``
scenarios edited in text. Both simulators are real.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import sumo_grid
from sumo_grid.scenario import ScenarioError, load_scenario
from sumo_grid.scenario.loader import SCENARIOS_DIR
from sumo_grid.scenario.model import LIMITS
from sumo_grid.scenario.network_build import build_sources

CORPUS = Path(__file__).with_name("corpus")

GOOD = (SCENARIOS_DIR / "4lane.xml").read_text()
ROUTES = (SCENARIOS_DIR / "4lane.rou.xml").read_text()
EXIT = (SCENARIOS_DIR / "exit.xml").read_text()
EXIT_ROUTES = (SCENARIOS_DIR / "exit.rou.xml").read_text()
SIMULATORS = ("sumo", "highway")


def line_of(text: str, fragment: str) -> int:
    """1-based line of the first occurrence of ``fragment`` in ``text``."""
    assert fragment in text, fragment
    return text[: text.index(fragment)].count("\n") + 1


def write(tmp_path: Path, text: str, routes: str | None = ROUTES,
          routes_name: str = "4lane.rou.xml") -> Path:
    """A scenario file (and its route file) in ``tmp_path``."""
    if routes is not None:
        (tmp_path / routes_name).write_text(routes)
    path = tmp_path / "case.xml"
    path.write_text(text)
    return path


def refused(path: Path, match: str) -> ScenarioError:
    with pytest.raises(ScenarioError, match=match) as err:
        load_scenario(path)
    assert err.value.file.endswith(path.name) or err.value.file.endswith(".xml")
    assert err.value.line is not None, str(err.value)
    assert "Fix:" in str(err.value)
    return err.value


# --- item 12: one integer rule for every lane attribute ------------------------------------

@pytest.mark.parametrize("text", [" 2 ", "+2", "2"])
@pytest.mark.parametrize("attr", ["preferred_lane", "start_lane"])
def test_lane_attributes_read_as_xsd_integers(tmp_path, attr, text):
    path = write(tmp_path, GOOD.replace('<agent preferred_lane="1"/>',
                                        f'<agent {attr}="{text}"/>'))
    agent = load_scenario(path).population.agents[2]
    assert getattr(agent, attr) == 2


def test_held_out_lane_reads_as_an_xsd_integer(tmp_path):
    path = write(tmp_path, GOOD.replace('held_out_lane="0"', 'held_out_lane=" +0 "'))
    assert load_scenario(path).held_out_lane == 0


@pytest.mark.parametrize("attr", ["preferred_lane", "start_lane"])
def test_a_lane_beyond_the_road_names_the_range(tmp_path, attr):
    text = GOOD.replace('<agent preferred_lane="1"/>', f'<agent {attr}=" 7 "/>')
    err = refused(write(tmp_path, text), f"{attr}=7 does not exist")
    assert err.line == line_of(text, f'{attr}=" 7 "')


# --- item 8: a flow that ends before it begins ---------------------------------------------

def test_flow_ending_before_it_begins_is_refused_with_its_line(tmp_path):
    routes = ROUTES.replace('id="lane2" route="main" type="background" begin="0" end="1e9"',
                            'id="lane2" route="main" type="background" begin="50" end="10"')
    err = refused(write(tmp_path, GOOD, routes), "ends at 10 before it begins at 50")
    assert err.file.endswith("4lane.rou.xml")
    assert err.line == line_of(routes, 'id="lane2"')


# --- item 5: the agents' vehicle ids are reserved ------------------------------------------

@pytest.mark.parametrize("ident", ["agent_1", "agent_0.3", "agent_x"])
def test_route_file_ids_in_the_agents_id_space_are_refused(tmp_path, ident):
    routes = ROUTES.replace('flow id="lane1"', f'flow id="{ident}"')
    err = refused(write(tmp_path, GOOD, routes), f"id '{ident}' starts with 'agent_'")
    assert err.file.endswith("4lane.rou.xml")
    assert err.line == line_of(routes, f'flow id="{ident}"')


# --- item 7: substeps per decision are bounded ---------------------------------------------

def test_substeps_per_decision_are_bounded_at_load(tmp_path):
    hi = LIMITS["timing.substeps"][1]
    text = GOOD.replace('step_length="0.1" decision_period="1.0" duration="40"',
                        'step_length="0.001" decision_period="60" duration="600"')
    err = refused(write(tmp_path, text), f"{60_000} substeps per decision.*at most {hi:g}")
    assert "step_length" in err.remedy


def test_substep_bound_holds_for_overrides(scenario):
    with pytest.raises(ValueError, match="substeps per decision"):
        scenario.with_overrides(step_length=0.001, decision_period=60.0)


# --- item 13: step() before reset() and after the episode -----------------------------------

@pytest.mark.parametrize("sim", SIMULATORS)
def test_step_before_reset_is_one_clear_error(scenario, sim):
    env = sumo_grid.make_env(scenario, sim, seed=0, density=0, duration=3)
    try:
        with pytest.raises(RuntimeError, match=r"step\(\) before reset\(\)"):
            env.step({})
    finally:
        env.close()


@pytest.mark.parametrize("sim", SIMULATORS)
def test_step_after_the_episode_returns_empty_dicts_and_keeps_the_clock(scenario, sim):
    """PettingZoo's convention: once ``agents`` is empty the episode is over; a further
    step has no agent to report on, returns five empty dicts and simulates nothing."""
    env = sumo_grid.make_env(scenario, sim, seed=0, duration=2)
    try:
        env.reset(seed=0)
        while env.agents:
            env.step({})
        traffic = env.background()  # the shipped traffic: it moves whenever time passes
        assert len(traffic)
        assert env.step({}) == ({}, {}, {}, {}, {})
        assert env.step({"agent_0": 1}) == ({}, {}, {}, {}, {})
        assert np.array_equal(env.background(), traffic)
        env.reset(seed=0)
        assert env.agents == env.possible_agents
    finally:
        env.close()


# --- item 9: the twin's route at the split --------------------------------------------------

@pytest.mark.parametrize("sim", SIMULATORS)
def test_route_is_the_branch_once_the_front_passes_the_split(sim):
    """SUMO puts a vehicle on its branch when its front passes the split; the twin must
    too, also when the centre ends a decision within half a length of it (the shipped exit,
    seed 1, step 20: agent_1 was reported on the approach one decision late)."""
    scenario = load_scenario("exit")
    split, half = scenario.network.split, scenario.population.vtype.length / 2
    env = sumo_grid.make_env(scenario, sim, seed=1)
    checked = 0
    try:
        env.reset(seed=1)
        for _ in range(26):
            if not env.agents:
                break
            _, _, _, _, infos = env.step({})
            for agent, info in infos.items():
                state = env.vehicle_state(agent)
                if state.status != "alive":
                    continue
                front = float(state.ego[0]) + half
                assert (env.route_names[info["route"]] != "") == (front >= split.x - 1e-6), (
                    agent, info["step"], front, info["route"])
                checked += 1
    finally:
        env.close()
    assert checked > 50


# --- items 4 and 10: lane numbering and routes on networks built with netconvert ------------

CASE = """<?xml version="1.0" encoding="UTF-8"?>
<scenario name="case" version="1">
  <network file="{net}.net.xml"/>
  <timing step_length="0.1" decision_period="1.0" duration="{duration}" warmup="0"/>
  <traffic density="0.5"/>
  <population route="{route}" initial_speed="25" spawn_min="{x}" spawn_max="{x}" spacing="30">
    {agents}
  </population>
</scenario>
"""


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    """The corpus networks, built once into a folder the case scenarios sit in."""
    out = tmp_path_factory.mktemp("corpus")
    for name in ("drop", "add", "shift", "curve", "ramp2"):
        build_sources(CORPUS, name, out / f"{name}.net.xml")
    return out


def case(folder: Path, net: str, route: str, agents: str, x: float = 100.0,
         duration: int = 40, name: str = "case.xml") -> Path:
    path = folder / name
    path.write_text(CASE.format(net=net, route=route, agents=agents, x=x, duration=duration))
    return path


def lanes_driven(path: Path, sim: str, steps: int) -> list[tuple[int, str]]:
    """agent_0's (lane, route) after each IDLE decision on an empty road."""
    env = sumo_grid.make_env(load_scenario(path), sim, seed=0, density=0)
    out = []
    try:
        env.reset(seed=0)
        for _ in range(steps):
            if "agent_0" not in env.agents:
                break
            info = env.step({})[4]["agent_0"]
            out.append((info["lane"], env.route_names[info["route"]]))
    finally:
        env.close()
    return out


def test_a_lane_drop_on_the_right_is_the_ramps_lane_end(corpus):
    """The rightmost lane ending while the others go on in their numbers is an on-ramp's
    acceleration lane (``networks/merge``, issue 35): accepted, lanes numbered as the first
    edge's, and an agent that keeps the ending lane crashes at its end (before issue 35
    it was refused: the agent would have stood there for the rest of the episode)."""
    path = case(corpus, "drop", "wide narrow", '<agent start_lane="0"/>', x=400.0)
    sc = load_scenario(path)
    assert sc.network.lane_end.lanes == (0,) and sc.lanes == 3
    assert sc.network.scenario_lanes("narrow") == (1, 3)
    driven = lanes_driven(path, "sumo", 8)
    env = sumo_grid.make_env(sc, "sumo", seed=0, density=0)
    try:
        env.reset(seed=0)
        ends = [env.step({})[2].get("agent_0") for _ in range(6)]
    finally:
        env.close()
    assert {lane for lane, _ in driven} == {0} and True in ends  # into the lane's end


def test_lanes_renumbered_along_the_route_are_refused(corpus):
    path = case(corpus, "shift", "wide narrow", '<agent start_lane="1"/>')
    refused(path, "lane 0 of edge 'wide' goes on as lane 1 of 'narrow'")


def test_lane_added_on_the_left_keeps_the_numbering(corpus):
    """2 lanes widening to 3 on the left: an agent that keeps lane 1 is lane 1 throughout,
    on the junction's internal lane as well."""
    path = case(corpus, "add", "wide narrow", '<agent start_lane="1" preferred_lane="1"/>',
                x=400.0)
    driven = lanes_driven(path, "sumo", 8)
    assert len(driven) == 8 and {lane for lane, _ in driven} == {1}


def test_curved_exit_keeps_the_mainline_numbering(corpus):
    """A ramp that bends away (with junction lanes): the mainline's SUMO lane 1 is trunk
    lane 2, so an agent that keeps lane 2 through the split stays lane 2."""
    path = case(corpus, "curve", "approach", '<agent start_lane="2" preferred_lane="2" '
                'preferred_route="mainline"/>', x=950.0)
    driven = lanes_driven(path, "sumo", 6)
    assert [lane for lane, _ in driven] == [2] * 6
    assert driven[-1][1] == "mainline"


def test_curved_exit_on_the_ramp_keeps_lane_0(corpus):
    path = case(corpus, "curve", "approach", '<agent start_lane="0" preferred_route="ramp"/>',
                x=950.0)
    driven = lanes_driven(path, "sumo", 6)
    assert [lane for lane, _ in driven] == [0] * 6 and driven[-1][1] == "ramp"


def test_two_edge_ramp_is_a_choice_of_route(corpus):
    """The ramp goes on as a second edge: preferred_route="ramp" is accepted, and an agent
    that takes it drives on onto the second edge (route still "ramp") and arrives."""
    path = case(corpus, "ramp2", "approach", '<agent start_lane="0" preferred_route="ramp"/>',
                x=950.0, duration=60)
    scenario = load_scenario(path)
    assert scenario.population.agents[0].preferred_route == ("ramp",)
    env = sumo_grid.make_env(scenario, "sumo", seed=0, density=0)
    try:
        env.reset(seed=0)
        routes, moved = [], []
        while "agent_0" in env.agents:
            _, _, _, truncs, infos = env.step({})
            routes.append(env.route_names[infos["agent_0"]["route"]])
            moved.append(infos["agent_0"]["speed"])
        assert infos["agent_0"]["left"] and truncs["agent_0"]
        assert routes[-1] == "ramp" and len(routes) < 50  # 1.05 km at 25 m/s
    finally:
        env.close()


def test_a_ramp_whose_lane_ends_before_its_second_edge_is_refused(tmp_path):
    """A 2-lane first ramp edge narrowing to 1 lane: netconvert drops its right lane, where
    an agent on the ramp would stand for the rest of the episode."""
    for suffix in (".nod.xml", ".con.xml", ".netccfg"):
        (tmp_path / f"narrow{suffix}").write_text((CORPUS / f"ramp2{suffix}").read_text())
    (tmp_path / "narrow.edg.xml").write_text((CORPUS / "ramp2.edg.xml").read_text().replace(
        '<edge id="ramp" from="split" to="rampmid" numLanes="1"',
        '<edge id="ramp" from="split" to="rampmid" numLanes="2"'))
    net = build_sources(tmp_path, "narrow", tmp_path / "narrow.net.xml")
    path = case(tmp_path, "narrow", "approach", '<agent preferred_route="ramp"/>')
    with pytest.raises(ScenarioError, match="lane 0 of edge 'ramp' has no connection onto "
                       "'rampend'") as err:
        load_scenario(path)
    assert err.value.file == str(net)
    assert err.value.line == line_of(net.read_text(), '<edge id="ramp" ')


@pytest.mark.parametrize(("net", "route", "feature"), [
    ("add", "wide narrow", "a changing number of lanes"),
    ("curve", "approach", "not a straight west-to-east line"),
    ("ramp2", "approach", "edges beyond the trunk and its branches"),
])
def test_twin_refuses_what_it_cannot_draw_with_the_network_line(corpus, net, route, feature):
    path = case(corpus, net, route, '<agent start_lane="0"/>', x=400.0)
    scenario = load_scenario(path)
    with pytest.raises(ScenarioError, match=feature) as err:
        sumo_grid.make_env(scenario, "highway")
    assert err.value.line == line_of(path.read_text(), "<network")


# --- item 6: what placement needs is checked at load ----------------------------------------

CROWD = {'spawn_min="200" spawn_max="600" spacing="30"': 'spawn_min="0" spawn_max="2500" '
         'spacing="{spacing}"', '<agent preferred_lane="3"/>': '<group count="{count}"/>',
         'vehicles="64"': 'vehicles="20"'}


def crowd(spacing: float, count: int) -> str:
    text = GOOD
    for old, new in CROWD.items():
        text = text.replace(old, new.format(spacing=spacing, count=count))
    return text


def test_spacing_below_the_backgrounds_min_gap_is_refused(tmp_path):
    """SUMO does not insert a vehicle closer than its follower's minGap (4lane.rou.xml's
    background: 5 m), whatever the insertion checks; the twin would place it. Refused at
    load, for both."""
    text = crowd(3.5, 398)
    err = refused(write(tmp_path, text), "spacing 3.5 m is below minGap 5 m")
    assert err.line == line_of(text, "<population")


def test_spacing_below_the_generated_backgrounds_min_gap_is_refused_on_override(tmp_path):
    scenario = load_scenario(write(tmp_path, crowd(5.0, 10)))
    scenario.with_overrides(density=5)  # its generated type keeps minGap 5 m too
    routes = ROUTES.replace('minGap="5.0"', 'minGap="2.0"')
    scenario = load_scenario(write(tmp_path, crowd(2.0, 10), routes))
    with pytest.raises(ValueError, match="spacing 2 m is below minGap 5 m"):
        scenario.with_overrides(density=5)


@pytest.mark.parametrize("sim", SIMULATORS)
def test_a_crowd_the_loader_accepts_is_placed_by_both(tmp_path, sim):
    """400 agents at spacing 5 among the shipped background: SUMO refused some of them
    before (followers' minGap); both simulators now place all on every seed tried."""
    scenario = load_scenario(write(tmp_path, crowd(5.0, 398)))
    env = sumo_grid.make_env(scenario, sim, seed=0)
    try:
        for seed in range(3):
            env.reset(seed=seed)
            assert len(env.agents) == 400
    finally:
        env.close()


def test_a_vehicle_wider_than_its_lane_is_refused(tmp_path):
    text = GOOD.replace('<vtype length="5" width="2"', '<vtype length="5" width="4.5"')
    err = refused(write(tmp_path, text), "width 4.5 m is wider than the 4 m lanes")
    assert err.line == line_of(text, "<vtype")


@pytest.mark.parametrize("sim", SIMULATORS)
def test_a_vehicle_as_wide_as_its_lane_runs_in_both(tmp_path, sim):
    text = GOOD.replace('<vtype length="5" width="2"', '<vtype length="5" width="4"')
    env = sumo_grid.make_env(load_scenario(write(tmp_path, text)), sim, seed=0, duration=2)
    try:
        env.reset(seed=0)
        env.step({})
    finally:
        env.close()
