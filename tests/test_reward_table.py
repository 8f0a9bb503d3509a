"""The reward components as data (issue 30): one row per component in
``scenario.model.REWARD_TABLE``, read by the coefficient limits, the crash step, the
recording schema, the span of every normalisation and the XSD check. The shipped table
must agree with ``RewardConfig``, the XSD and the env's values; a toy component added to
a table reaches each of them (and the XSD check names the attribute it lacks)."""

from __future__ import annotations

import dataclasses

import pytest

from sumo_grid.data.schema import arrow_schema
from sumo_grid.envs import common
from sumo_grid.scenario.loader import SCHEMA_PATH
from sumo_grid.scenario.model import (
    GENERAL_COMPONENTS,
    LIMITS,
    REWARD_COMPONENTS,
    REWARD_SETTINGS,
    REWARD_TABLE,
    SPECIFIC_COMPONENTS,
    RewardComponent,
    RewardConfig,
    crash_values,
    reward_limits,
    reward_span,
    xsd_reward_problem,
)

TOY = RewardComponent("comfort", "general", "1 without a hard brake this step",
                      crash_value=0.5, coefficient_limits=(-10.0, 10.0))


def test_the_shipped_table_agrees_with_the_config_the_xsd_and_the_env(scenario):
    fields = [f.name for f in dataclasses.fields(RewardConfig)]
    assert fields == [*REWARD_COMPONENTS, *REWARD_SETTINGS]
    assert set(GENERAL_COMPONENTS) | set(SPECIFIC_COMPONENTS) == set(REWARD_COMPONENTS)
    assert xsd_reward_problem(SCHEMA_PATH) is None
    agent = scenario.population.agents[0]
    for crashed in (False, True):
        comps = common.reward_components(25.0, 1, False, crashed, agent, scenario.reward, 0.2)
        assert list(comps) == list(REWARD_COMPONENTS)
        for c in REWARD_TABLE:
            lo, hi = (c.crash_value, c.crash_value) if crashed else c.bounds
            assert lo <= comps[c.name] <= hi, (c.name, crashed)
    assert common.crash_components() == crash_values()
    assert all(LIMITS[f"reward.{c.name}"] == c.coefficient_limits for c in REWARD_TABLE)
    assert [n for n in arrow_schema().names if n.startswith("rc_")] == [
        f"rc_{k}" for k in REWARD_COMPONENTS]


def test_the_span_is_the_crash_step_and_every_component_at_its_ends():
    r = RewardConfig(high_speed=1.0, collision=-0.5, lane_preference=0.1,
                     route_preference=0.2, headway=-0.3)
    assert reward_span(r) == pytest.approx((-0.5, 1.3))  # lo: the crash, hi: all at best
    assert reward_span(r, GENERAL_COMPONENTS) == pytest.approx((-0.5, 1.0))
    assert reward_span(r, SPECIFIC_COMPONENTS) == pytest.approx((0.0, 0.3))


def test_a_toy_component_reaches_every_reader_of_the_table():
    table = (*REWARD_TABLE, TOY)
    assert crash_values(table)["comfort"] == 0.5
    assert reward_limits(table)["reward.comfort"] == (-10.0, 10.0)
    assert "rc_comfort" in arrow_schema(components=tuple(c.name for c in table)).names
    coef = {**dataclasses.asdict(RewardConfig()), "comfort": 2.0}
    names = tuple(c.name for c in table)
    lo, hi = reward_span(coef, names, table)
    _, base_hi = reward_span(RewardConfig())
    # A step at best gains its 2.0; the crash step now pays -0.5 + 0.5 x 2.0 = 0.5, so
    # the lowest step is an ordinary one with every component at 0.
    assert hi == pytest.approx(base_hi + 2.0)
    assert lo == pytest.approx(0.0)
    # The recipe's other file: the XSD check names the attribute to add.
    assert xsd_reward_problem(SCHEMA_PATH, table) == "scenario.xsd's <reward> lacks comfort"
