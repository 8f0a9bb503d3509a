"""The training loop's fast path through the environment pool, on the real SUMO: answers
in shared memory (``EnvPool.step_arrays``), pickled (the plain path, as a Ray actor sends
them) or from an environment the learner steps itself (``inline``) are the same numbers
as the environments' own dicts, and a collection gives bit-identical trajectories over
every transport."""

from __future__ import annotations

from multiprocessing import shared_memory

import numpy as np
import pytest
from gymnasium import spaces

from sumo_grid.conf.schema import IppoConfig
from sumo_grid.envs import common
from sumo_grid.envs.common import REWARD_COMPONENTS
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl.cohort import Cohort

# Short episodes with traffic, so that a few dozen steps cross an episode end.
SHORT = {"duration": 6}


def test_array_answers_equal_the_dict_answers():
    rng = np.random.default_rng(4)
    with EnvPool(EnvSpec("4lane", "sumo", SHORT), 1) as plain, \
            EnvPool(EnvSpec("4lane", "sumo", SHORT), 1) as fast:
        agents = plain.possible_agents
        obs, _ = plain.reset({0: 11})[0]
        out = fast.reset_arrays({0: 11})
        live = list(agents)
        for _ in range(20):
            for i, a in enumerate(agents):
                if a in live:
                    assert np.array_equal(out.obs[0, i], obs[a]), a
            acts = rng.integers(5, size=len(agents))
            res = plain.step({0: {a: int(acts[i]) for i, a in enumerate(agents) if a in live}})[0]
            out = fast.step_arrays(acts[None])
            for i, a in enumerate(agents):
                if a not in live:
                    continue
                info = res.infos[a]
                assert np.array_equal(out.obs[0, i], res.obs[a])
                assert out.rewards[0, i] == res.rewards[a]
                assert out.general[0, i] == info["general_reward"]
                assert out.components[0, i].tolist() == [info[f"rc_{k}"]
                                                         for k in REWARD_COMPONENTS]
                assert out.lane[0, i] == info["lane"]
                assert out.crashed[0, i] == info["crashed"]
                assert out.terminated[0, i] == res.terminated[a]
                assert out.truncated[0, i] == res.truncated[a]
            assert out.done[0] == res.done
            obs, live = res.obs, [a for a in live if not (res.terminated[a] or res.truncated[a])]
            if res.done:
                obs, _ = plain.reset({0: None})[0]
                out = fast.reset_arrays({0: None})
                live = list(agents)
        name = fast._shm.name
    with pytest.raises(FileNotFoundError):  # closing the pool freed its shared memory
        shared_memory.SharedMemory(name=name)


def collect(pool: EnvPool, update: int = 0):
    """One collection of a fresh 3-learner cohort (seed 0) in ``pool``: every learner's
    ``RolloutBatch``, the per-agent statistics and the env steps."""
    cfg = IppoConfig(updates=1, n_steps=24, n_envs=pool.n, batch_size=24, n_epochs=1)
    cohort = Cohort(cfg, LearnerMap.per_agent(pool.possible_agents),
                    common.observation_space(pool.scenario), spaces.Discrete(5), seed=0)
    traj, stats, steps = cohort.collect(pool, update)
    return ({name: t.batch() for name, t in traj.items()},
            {a: s.scalars(pool.scenario.lanes) for a, s in stats.items()}, steps)


def test_collection_is_bit_identical_over_every_transport():
    spec = EnvSpec("4lane", "sumo", SHORT)
    runs = {}
    for name, kw in {"shared memory": {}, "pickled": {"shared": False},
                     "inline": {"inline": True}}.items():
        with EnvPool(spec, 2, **kw) as pool:
            runs[name] = collect(pool)
    ref_batches, ref_stats, ref_steps = runs.pop("shared memory")
    assert ref_steps == 48
    # The episodes end within the rollout: resets and dead agents are on the path.
    assert any(b.terminated.any() or b.truncated.any() for b in ref_batches.values())
    for name, (batches, stats, steps) in runs.items():
        assert steps == ref_steps and stats == ref_stats, name
        assert batches.keys() == ref_batches.keys()
        for learner, ref in ref_batches.items():
            got = batches[learner]
            for field in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated",
                          "log_probs", "values", "lane", "general_reward", "env",
                          "episode_start"):
                assert np.array_equal(getattr(got, field), getattr(ref, field)), \
                    (name, learner, field)
            assert got.agent == ref.agent
            for k in REWARD_COMPONENTS:
                assert np.array_equal(got.components[k], ref.components[k]), (name, k)
