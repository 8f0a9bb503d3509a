"""The reward range (``grid.reward_range``, issue 18 §3) and the oracle's reward (§2): the
range map of a hand-computed R_g, paper and survival, clip included; the oracle
relabelling against the env's general reward on a real SUMO rollout; a bad range refused
at config load."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

import sumo_grid
from sumo_grid.envs import common
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.grid.rescaling import REWARD_RANGES, Rescaling
from sumo_grid.grid.true_general import TrueGeneralReward
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl.cohort import Cohort
from sumo_grid.rl.general_reward_hook import TrueGeneralRelabel
from sumo_grid.rl.ppo_settings import ppo_settings
from sumo_grid.run import compose, main

# R_g on the training rows: 0, 1, ..., 10. With percentiles [0, 100]: lo 0, hi 10.
TRAINING = np.arange(11, dtype=np.float64)
PROBE = np.array([-5.0, 0.0, 2.5, 5.0, 7.5, 10.0, 15.0])


def mapped(rescaling: Rescaling, values: np.ndarray) -> np.ndarray:
    return rescaling.apply(torch.as_tensor(values, dtype=torch.float32)).numpy()


def test_paper_range_maps_percentiles_onto_minus_one_and_one():
    r = Rescaling.fit(TRAINING, (0.0, 100.0))
    assert r.reward_range == "paper" and r.bounds == (-1.0, 1.0)
    # y = 2 R / 10 - 1, clipped to [-1, 1].
    assert np.allclose(mapped(r, PROBE), [-1.0, -1.0, -0.5, 0.0, 0.5, 1.0, 1.0])
    # 10th/90th percentiles: lo 1, hi 9, y = (R - 5) / 4; 0 and 10 are clipped.
    inner = Rescaling.fit(TRAINING, (10.0, 90.0))
    assert (inner.lo, inner.hi) == (1.0, 9.0)
    assert np.allclose(mapped(inner, [0.0, 3.0, 5.0, 10.0]), [-1.0, -0.5, 0.0, 1.0])


def test_survival_range_maps_percentiles_onto_zero_and_one():
    r = Rescaling.fit(TRAINING, (0.0, 100.0), "survival")
    assert r.bounds == (0.0, 1.0)
    # y = R / 10, clipped to [0, 1]: nothing below 0.
    assert np.allclose(mapped(r, PROBE), [0.0, 0.0, 0.25, 0.5, 0.75, 1.0, 1.0])
    inner = Rescaling.fit(TRAINING, (10.0, 90.0), "survival")
    assert np.allclose(mapped(inner, [0.0, 3.0, 5.0, 10.0]), [0.0, 0.25, 0.5, 1.0])


def test_with_range_moves_the_same_map_and_round_trips():
    paper = Rescaling.fit(TRAINING, (10.0, 90.0))
    survival = paper.with_range("survival")
    assert survival == Rescaling.fit(TRAINING, (10.0, 90.0), "survival")
    assert survival.with_range("paper") == paper
    # survival = (paper + 1) / 2 wherever neither is clipped.
    assert np.allclose(mapped(survival, PROBE), (mapped(paper, PROBE) + 1) / 2)
    assert Rescaling.from_dict(survival.to_dict()) == survival
    # A map saved before ranges existed reads as paper's.
    old = {k: v for k, v in paper.to_dict().items() if k != "reward_range"}
    assert Rescaling.from_dict(old) == paper
    # The paper map keeps its former numbers exactly.
    lo, hi = 1.0, 9.0
    assert paper.scale == float(np.float32(2.0 / (hi - lo)))
    assert paper.offset == float(np.float32(-(hi + lo) / (hi - lo)))
    with pytest.raises(ValueError, match="reward_range 'lenient'"):
        paper.with_range("lenient")


def test_bad_reward_range_is_refused_at_config_load(capsys):
    assert compose([]).grid.reward_range == "paper"
    assert set(REWARD_RANGES) == {"paper", "survival"}
    assert main(["grid.reward_range=lenient", "out=never-written"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "grid.reward_range=lenient" in err[0]
    assert "paper" in err[0] and "survival" in err[0] and "Traceback" not in err[0]
    assert main(["generalist.controls=[oracle,teacher]", "out=never-written"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "teacher" in err[0] and "ceiling" in err[0]


def test_oracle_relabelling_is_the_envs_general_reward_row_by_row():
    """A real SUMO rollout through the training loop's collector, random-initial PPO."""
    scenario = sumo_grid.load_scenario("4lane")
    cfg = ppo_settings(compose(["budget=tiny"]).ippo, None, n_steps=24, learners="shared")
    spec = EnvSpec("4lane", "sumo", {"duration": 6})
    with EnvPool(spec, 1) as pool:
        agents = list(pool.possible_agents)
        cohort = Cohort(cfg, LearnerMap.shared(agents, "g"), common.observation_space(scenario),
                        spaces.Discrete(len(common.Action)), seed=3)
        traj, _, _ = cohort.collect(pool, 0)
    batch = traj["g"].batch()
    assert len(batch) >= 3 * 6  # several episodes' worth of decisions
    coefficients = TrueGeneralReward.of_scenario(scenario)
    assert set(coefficients) == set(common.GENERAL_COMPONENTS)
    raw = TrueGeneralReward.fit(coefficients, batch.components).raw(batch.components)
    # Before the range map: exactly the environment's general reward, row by row.
    np.testing.assert_array_equal(raw, batch.general_reward)
    assert np.ptp(raw) > 0  # the rows differ, so the equality says something
    # After it: clip(scale * raw + offset) on the range, as documented.
    for name, (bottom, top) in REWARD_RANGES.items():
        rescaling = Rescaling(scale=0.8, offset=-0.3, lo=0.0, hi=1.0,
                              percentiles=(1.0, 99.0), reward_range=name)
        hook = TrueGeneralRelabel(TrueGeneralReward(coefficients, rescaling))
        out = hook("g", batch)
        np.testing.assert_allclose(out, np.clip(0.8 * batch.general_reward - 0.3, bottom, top),
                                   rtol=0, atol=1e-12)
        assert hook.calls == 1 and hook.rows == len(batch)
