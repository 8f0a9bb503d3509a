"""The one episode runner on real SUMO: rows do not depend on the worker count (or on
running in-process), every row is a recording row, and lane_keeping reads the ego's lane
from its observation correctly."""

from __future__ import annotations

import numpy as np
import pandas as pd

import sumo_grid
from sumo_grid.data import columns
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.policies import LaneKeeping, RandomPolicy
from sumo_grid.rollout import LocalPool, builtin_team, run_episodes

SHORT = {"duration": 5}
SEEDS = [11, 12, 13]


def rows_of(pool_or_env, policies):
    out = [r for ep in run_episodes(pool_or_env, policies, SEEDS, deterministic=False,
                                    rng_salt=4) for r in ep]
    frame = pd.DataFrame(out)
    frame["obs"] = frame["obs"].map(lambda o: o.tobytes())
    return frame


def test_rows_independent_of_worker_count():
    agents = sumo_grid.load_scenario("4lane").agent_names
    team = dict.fromkeys(agents, RandomPolicy())
    frames = []
    for n in (1, 2):
        with EnvPool(EnvSpec("4lane", "sumo", SHORT), n) as pool:
            frames.append(rows_of(pool, team))
    env = sumo_grid.make_env("4lane", "sumo", **SHORT)
    try:
        frames.append(rows_of(LocalPool(env), team))
    finally:
        env.close()
    pd.testing.assert_frame_equal(frames[0], frames[1])
    pd.testing.assert_frame_equal(frames[0], frames[2])
    assert frames[0]["episode"].tolist() == sorted(frames[0]["episode"])  # seed order
    recording = set(columns()) - {"run_id", "simulator", "scenario", "checkpoint"}
    assert set(frames[0].columns) == recording
    # Random actions really vary; each (episode, agent) has its own stream.
    assert frames[0]["action"].nunique() == 5


def test_lane_keeping_reads_the_lane_from_the_observation():
    env = sumo_grid.make_env("4lane", "sumo", **SHORT)
    try:
        team = builtin_team("lane_keeping", env.scenario)
        rows = [r for ep in run_episodes(env, team, SEEDS[:2], deterministic=True)
                for r in ep]
    finally:
        env.close()
    frame = pd.DataFrame(rows)
    reader = LaneKeeping(None, env.scenario)
    for (_, _), g in frame.groupby(["episode", "agent"]):
        g = g.sort_values("t")
        obs = np.stack(g["obs"].to_numpy()).reshape(len(g), 5, 5)
        # The observation at t+1 shows the lane the row at t ended in.
        alive = ~g["crashed"].to_numpy()[:-1]
        assert (reader.lanes_of(obs[1:])[alive] == g["lane"].to_numpy()[:-1][alive]).all()
    # Agents head for their own lanes: by the end most are in them.
    last = frame.sort_values("t").groupby(["episode", "agent"]).tail(1)
    assert (last["lane"] == last["preferred_lane"]).mean() >= 0.5
