"""KL-control fine-tuning: the KL term by hand, beta = 0 is plain PPO, the task reward; the
generalist's GRID relabelling (one GRID call per update for every vehicle)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from omegaconf import OmegaConf
from safetensors.torch import load_file

from sumo_grid.conf.schema import IppoConfig
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.grid import GeneralReward, GridDataset, fit, load_preset
from sumo_grid.policies.folder import load_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl import training
from sumo_grid.rl.general_reward_hook import GeneralRewardRelabel
from sumo_grid.rl.kl_control import (
    GeneralPlusHeldOutLane,
    HeldOutLane,
    KLControl,
    kl_bonus,
)
from sumo_grid.rl.trajectory import Trajectories

OBS = spaces.Box(-1.0, 1.0, shape=(5, 5), dtype=np.float32)


class TablePrior:
    """A prior with fixed log-probabilities per action (a hand-checkable pi_prior)."""

    def __init__(self, logp: list[float]) -> None:
        self.logp = np.asarray(logp)

    def log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return self.logp[np.asarray(actions)]


def info(lane: int, crashed: bool = False, general: float = 0.5) -> dict:
    return {"lane": lane, "general_reward": general,
            "rc_high_speed": 0.5, "rc_collision": float(crashed),
            "rc_lane_preference": 0.0, "rc_route_preference": 0.0}


def test_kl_term_and_returns_match_a_hand_computation_on_two_steps():
    gamma, lam, beta = 0.9, 0.95, 0.5
    traj = Trajectories(gamma, lam)
    obs = np.zeros((5, 5), np.float32)
    # step 0: action 3, behaviour log pi -1.0, env reward 0.2, V 0.4, lane 0 (held out)
    # step 1: action 1, behaviour log pi -2.0, env reward 0.7, V 0.3, lane 2, terminated
    traj.add(0, "agent_0", obs, 3, 0.4, -1.0, 0.2, False, False, info=info(0))
    traj.add(0, "agent_0", obs, 1, 0.3, -2.0, 0.7, True, False, info=info(2))
    batch = traj.batch()
    prior = TablePrior([-3.0, -0.5, -3.0, -1.5, -3.0])
    hook = KLControl(HeldOutLane(0), prior, beta)
    rewards = hook("finetune", batch)
    # task: 1 in lane 0 then 0; KL: 0.5 * (-1.5 - -1.0) = -0.25, 0.5 * (-0.5 - -2.0) = 0.75
    np.testing.assert_allclose(rewards, [1.0 - 0.25, 0.0 + 0.75])
    buf = traj.to_buffer(OBS, spaces.Discrete(5), rewards=rewards)
    adv1 = 0.75 - 0.3                          # terminal: no bootstrap
    adv0 = 0.75 + gamma * 0.3 - 0.4 + gamma * lam * adv1
    np.testing.assert_allclose(buf.advantages[:, 0], [adv0, adv1], rtol=1e-6)
    np.testing.assert_allclose(buf.returns[:, 0], [adv0 + 0.4, adv1 + 0.3], rtol=1e-6)
    np.testing.assert_allclose(kl_bonus([-1.5], [-1.0], beta), [-0.25])


def test_task_reward_pays_only_the_held_out_lane():
    traj = Trajectories(0.9, 0.95)
    obs = np.zeros((5, 5), np.float32)
    cases = [(0, False), (1, False), (2, False), (3, False), (0, True)]
    for lane, crashed in cases:
        traj.add(0, "agent_0", obs, 1, 0.0, -1.6, 0.9, crashed, False,
                 info=info(lane, crashed, general=0.3))
    batch = traj.batch()
    # The crash step in lane 0 counts, as the held-out-lane occupancy counts it.
    np.testing.assert_array_equal(HeldOutLane(0)(batch), [1, 0, 0, 0, 1])
    np.testing.assert_array_equal(HeldOutLane(2)(batch), [0, 0, 1, 0, 0])
    # The env's own reward (0.9) is withdrawn entirely; the Right Specialist keeps the
    # general part and adds the lane coefficient in the held-out lane, as the lane
    # component would pay it (nothing on the crash step).
    np.testing.assert_allclose(GeneralPlusHeldOutLane(0, 0.1)(batch),
                               [0.4, 0.3, 0.3, 0.3, 0.3])
    assert KLControl(HeldOutLane(0), TablePrior([0.0] * 5), 0.0)("x", batch).tolist() == \
        [1, 0, 0, 0, 1]


def test_the_task_pays_the_steps_the_held_out_occupancy_counts():
    """One crash-step rule: the task reward's sum over an episode that ends in a crash in
    the held-out lane is the episode's held-out-lane steps as ``rollout.metrics`` counts
    them (``held_out_abs`` x the maximum steps)."""
    import sumo_grid
    from sumo_grid.rollout import metrics

    scenario = sumo_grid.load_scenario("4lane_paper").with_overrides(duration=10)
    held = scenario.held_out_lane
    lanes = [held, held + 1, held, held]  # the last step: a crash in the held-out lane
    traj = Trajectories(0.9, 0.95)
    rows = []
    for t, lane in enumerate(lanes):
        crashed = t == len(lanes) - 1
        traj.add(0, "agent_0", np.zeros((5, 5), np.float32), 1, 0.0, -1.6, 0.0, crashed,
                 False, info=info(lane, crashed))
        rows.append({"seed": 0, "episode": 0, "t": t, "agent": "agent_0", "p": 0,
                     "reward": 0.0, "general_reward": 0.0, "specific_reward": 0.0,
                     "rc_high_speed": 0.0, "rc_collision": float(crashed),
                     "rc_lane_preference": 0.0, "rc_route_preference": 0.0,
                     "rc_headway": 0.0, "lane": lane, "preferred_lane": 3, "speed": 20.0,
                     "crashed": crashed, "terminated": crashed, "truncated": False})
    paid = HeldOutLane(held)(traj.batch()).sum()
    episode = metrics.vehicle_episodes(rows, scenario).iloc[0]
    assert paid == 3.0
    assert paid == episode["held_out_abs"] * scenario.timing.max_steps
    with pytest.raises(ValueError, match="beta"):
        KLControl(HeldOutLane(0), None, -1.0)


# --- through the one training loop, on a real (empty-road) SUMO environment ------------

ROAD = {"agents": 2, "density": 0, "warmup": 0, "duration": 6}


def tiny_cfg(**kw):
    base = OmegaConf.structured(IppoConfig(updates=1, n_steps=12, batch_size=8, n_epochs=2,
                                           checkpoints=[], net_arch=[16, 16],
                                           learning_rate=1e-3))
    return OmegaConf.merge(base, kw)


@pytest.fixture(scope="module")
def road_pool():
    with EnvPool(EnvSpec("4lane", "sumo", ROAD), 1) as pool:
        yield pool


def final_weights(folder, name):
    return load_file(str(folder / "policies" / name / "policy.safetensors"))


def test_beta_zero_is_plain_ppo_and_beta_changes_the_update(road_pool, tmp_path):
    cfg = tiny_cfg()
    agents = list(road_pool.possible_agents)
    shared = LearnerMap.shared(agents, "ft")
    # A prior (one update of plain PPO) and a different starting point (its initial
    # weights), so that the KL term is not zero from the first step.
    training.train(tiny_cfg(checkpoints=[0]), road_pool, tmp_path / "prior", seed=3, key="p",
                   learners=shared, progress=False, log=lambda _: None)
    prior = load_policy(tmp_path / "prior" / "policies" / "ft")
    start = load_policy(tmp_path / "prior" / "checkpoints" / "update_000000" / "ft")
    runs = {"plain": None,
            "beta0": KLControl(lambda b: b.rewards, prior, 0.0),
            "beta1": KLControl(lambda b: b.rewards, prior, 1.0)}
    weights = {}
    for name, hook in runs.items():
        training.train(cfg, road_pool, tmp_path / name, seed=5, key=name, learners=shared,
                       relabel=hook, init={"ft": start}, progress=False, log=lambda _: None)
        weights[name] = final_weights(tmp_path / name, "ft")
    for k, v in weights["plain"].items():
        np.testing.assert_array_equal(v.numpy(), weights["beta0"][k].numpy(), err_msg=k)
    assert runs["beta1"].last["kl_term"] != 0.0
    assert any(not np.array_equal(v.numpy(), weights["beta1"][k].numpy())
               for k, v in weights["plain"].items())


class CountingReward:
    """A real GeneralReward that counts its calls and rows."""

    def __init__(self, reward: GeneralReward) -> None:
        self.reward, self.calls = reward, []

    def __call__(self, s, a):
        self.calls.append(len(s))
        return self.reward(s, a)


def test_generalist_relabel_calls_grid_once_per_update_for_all_vehicles(road_pool, tmp_path):
    rng = np.random.default_rng(0)
    n = 400
    data = GridDataset.from_arrays(rng.integers(3, size=n), rng.uniform(-1, 1, (n, 25)),
                                   rng.integers(5, size=n), rng.normal(size=n), 3, 5)
    preset = load_preset("driving", ["epochs=1", "general.hidden=16", "general.depth=2",
                                     "specific.hidden=4", "specific.depth=2",
                                     "embedding_net.hidden=8", "embedding_net.depth=1"])
    counting = CountingReward(GeneralReward(fit(data, preset)))
    hook = GeneralRewardRelabel(counting)
    cfg = tiny_cfg(updates=2)
    agents = list(road_pool.possible_agents)
    out = training.train(cfg, road_pool, tmp_path / "gen", seed=1, key="g",
                         learners=LearnerMap.shared(agents, "generalist"), relabel=hook,
                         progress=False, log=lambda _: None)
    # One GRID call per update, holding every transition of every vehicle of that update.
    assert len(counting.calls) == hook.calls == 2
    assert sum(counting.calls) == hook.rows
    assert all(c > cfg.n_steps for c in counting.calls)  # two vehicles' rows in one call
    assert out["env_steps"] == 2 * cfg.n_steps
