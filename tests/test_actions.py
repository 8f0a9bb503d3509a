"""Actions: only integers in 0..4 are taken, and a refused step changes nothing (real SUMO
and the real twin, on an empty road)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import place

import sumo_grid
from sumo_grid.envs.common import Action


@pytest.fixture(params=["sumo", "highway"])
def env(request, scenario):
    env = sumo_grid.make_env(place(scenario, 1, 2), request.param, seed=0, density=0,
                             warmup=0, duration=20)
    env.reset(seed=0)
    yield env
    env.close()


@pytest.mark.parametrize("bad", [2.5, "3", True, np.float64(3.0), np.bool_(True), None,
                                 [3], np.array([3])])
def test_non_integer_actions_are_refused(env, bad):
    with pytest.raises(TypeError, match="is not an integer"):
        env.step({"agent_0": bad})


@pytest.mark.parametrize("bad", [-1, 5, np.int64(7)])
def test_out_of_range_actions_are_refused(env, bad):
    with pytest.raises(ValueError, match=r"not in 0\.\.4"):
        env.step({"agent_0": bad})


def test_unknown_agent_is_refused(env):
    with pytest.raises(ValueError, match="unknown agents"):
        env.step({"agent_9": 1})


@pytest.mark.parametrize("good", [3, np.int64(3), np.int32(3), np.array(3), Action.FASTER])
def test_integer_actions_are_taken(env, good):
    _, _, _, _, infos = env.step({"agent_0": good, "agent_1": 1})
    assert infos["agent_0"]["speed"] > 27  # FASTER from 25 towards 30 m/s


def test_a_refused_step_changes_no_agent(env):
    before = {a: (s.lane, s.speed, float(s.ego[0])) for a, s in env._states.items()}
    with pytest.raises(TypeError):
        env.step({"agent_0": int(Action.FASTER), "agent_1": 2.5})
    with pytest.raises(ValueError):
        env.step({"agent_0": int(Action.LANE_LEFT), "agent_1": 9})
    assert {a: (s.lane, s.speed, float(s.ego[0])) for a, s in env._states.items()} == before
    # agent_0's earlier FASTER left no trace: this FASTER is the first and takes effect.
    _, _, _, _, infos = env.step({"agent_0": int(Action.FASTER), "agent_1": 1})
    assert infos["agent_0"]["speed"] > 27 and infos["agent_0"]["lane"] == 1
    assert infos["agent_1"]["speed"] == pytest.approx(25.0, abs=1e-6)
