"""The entry points users of PettingZoo, Gymnasium, SB3 and SuperSuit expect, on the real
simulators: parallel_env/env, Gymnasium ids, state(), the public reads, the recipes."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import api_test
from pettingzoo.test.state_test import state_test
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import sumo_grid
from sumo_grid.envs import GYM_IDS
from sumo_grid.scenario.shipped import shipped_scenarios


def test_aec_env_passes_pettingzoo_api_test():
    env = sumo_grid.env("4lane", seed=0, duration=6)
    try:
        api_test(env, num_cycles=10)
    finally:
        env.close()


def test_state_is_fixed_size_and_in_its_space():
    aec = sumo_grid.env("4lane", seed=0, duration=4)
    par = sumo_grid.parallel_env("4lane", seed=0, duration=4, backend="traci")
    try:
        state_test(aec, par, num_cycles=5)
        par.reset(seed=0)
        n, (v, f) = len(par.possible_agents), par.observation_space("agent_0").shape
        assert par.state().shape == par.state_space.shape == (n * v * f,)
        obs, *_ = par.step(dict.fromkeys(par.agents, 1))
        np.testing.assert_array_equal(par.state()[: v * f], obs["agent_0"].ravel())
        while par.agents:
            par.step(dict.fromkeys(par.agents, 1))
        assert not par.state().any()  # every agent is done
    finally:
        aec.close()
        par.close()


def test_a_gymnasium_id_per_shipped_scenario():
    assert [f"sumo_grid/{name}-v0" for name in shipped_scenarios()] == GYM_IDS
    assert all(i in gymnasium.registry for i in GYM_IDS)


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
def test_single_agent_view_passes_gymnasium_and_sb3_checks(simulator, monkeypatch):
    # Headless, as in CI: the checker's render_mode="human" env must still work.
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(var, raising=False)
    env = gymnasium.make("sumo_grid/4lane-v0", simulator=simulator, duration=4)
    try:
        assert env.unwrapped.env.possible_agents == ["agent_0"]
        check_env(env.unwrapped)  # plain: the render check included
        sb3_check_env(env.unwrapped)
    finally:
        env.close()


def test_human_mode_draws_the_shared_renderer_in_sumo_headless(monkeypatch):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(var, raising=False)
    env = sumo_grid.make_env("4lane", seed=0, duration=2, render_mode="human")
    try:
        env.reset(seed=0)
        assert env.render() is None
        assert env.renderer.window_size == (1000, env.renderer.row_height * 3)
        env.step(dict.fromkeys(env.agents, 1))
        assert env.render() is None
    finally:
        env.close()


def test_single_agent_episode_and_rendering():
    env = gymnasium.make("sumo_grid/4lane-v0", duration=3, render_mode="rgb_array")
    try:
        obs, info = env.reset(seed=1)
        assert obs in env.observation_space and info["lane"] >= 0
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.shape[2] == 3
        steps, done = 0, False
        while not done:
            obs, reward, term, trunc, info = env.step(1)
            steps, done = steps + 1, term or trunc
        assert steps <= 3 and isinstance(reward, float)
        with pytest.raises(RuntimeError, match="reset"):
            env.unwrapped.step(1)
    finally:
        env.close()


def test_ppo_mlp_policy_trains_on_a_gymnasium_id():
    env = gymnasium.make("sumo_grid/4lane-v0", duration=8)
    try:
        model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0)
        model.learn(32)
        action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
        assert model.num_timesteps == 32 and env.action_space.contains(int(action))
    finally:
        env.close()


def test_supersuit_parameter_sharing_recipe():
    """The README's recipe: one SB3 policy for every agent, agents that leave padded."""
    import supersuit as ss
    from stable_baselines3.common.utils import set_random_seed

    set_random_seed(0)  # not PPO(seed=...): supersuit's ConcatVecEnv has no seed()
    env = sumo_grid.parallel_env("4lane", seed=0, duration=6)
    env = ss.black_death_v3(env)  # a crashed or departed agent sees zeros, its reward is 0
    env = ss.pettingzoo_env_to_vec_env_v1(env)
    env = ss.concat_vec_envs_v1(env, 1, num_cpus=0, base_class="stable_baselines3")
    try:
        model = PPO("MlpPolicy", env, n_steps=8, batch_size=24, n_epochs=1)
        model.learn(48)  # 16 decisions x 3 agents: over two episodes of 6 decisions
        actions, _ = model.predict(env.reset(), deterministic=True)
        assert env.num_envs == 3 and actions.shape == (3,)
    finally:
        env.close()


def test_public_reads_of_the_vehicle(empty_road):
    env = empty_road(1, 1)  # two agents in the same lane, nothing else on the road
    env.reset(seed=0)
    front, back = sorted(env.agents, key=lambda a: -env.vehicle_state(a).ego[0])
    gap = (env.vehicle_state(front).ego[0] - env.vehicle_state(back).ego[0]
           - env.scenario.population.vtype.length)
    assert env.gap_m(back) == pytest.approx(gap) and env.gap_m(front) is None
    assert env.vehicle_state(back).lane == 1 and env.vehicle_state(back).status == "alive"


def test_gui_is_a_sumo_option():
    with pytest.raises(TypeError, match="gui= applies to simulator='sumo' only"):
        sumo_grid.make_env("4lane", "highway", gui=True)
