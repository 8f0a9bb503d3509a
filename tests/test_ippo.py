"""Independent PPO on the real SUMO: learning a trivial preference, determinism, resume,
per-learner buffers (truncation bootstraps, termination does not; dead agents add
nothing), the relabelling hook, and weights-only reloading."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces
from stable_baselines3.common.buffers import RolloutBuffer

from sumo_grid.conf.schema import IppoConfig
from sumo_grid.envs import common
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.policies.folder import load_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl import checkpoint as ckpt
from sumo_grid.rl import training
from sumo_grid.rl.cohort import Cohort
from sumo_grid.rl.learners import build_learner
from sumo_grid.rl.trajectory import Trajectories
from sumo_grid.rollout import run_episodes

# The three agents on an empty road, rewarded only for being in their preferred lanes
# (SUMO lanes 3, 2, 1), a crash costing 0.5.
LANE_ONLY = {"density": 0, "warmup": 0, "duration": 10, "reward_high_speed": 0.0,
             "reward_lane_preference": 1.0, "reward_headway": 0.0, "reward_collision": -0.5}


def tiny(**kw) -> IppoConfig:
    base = {"updates": 3, "n_steps": 32, "n_envs": 1, "batch_size": 32, "n_epochs": 2,
            "checkpoints": [0, 1]}
    return IppoConfig(**(base | kw))


@pytest.fixture(scope="module")
def lane_pool():
    with EnvPool(EnvSpec("4lane", "sumo", LANE_ONLY), 1) as pool:
        yield pool


def lane_shares(pool, folder, update, lanes=None) -> dict[str, float]:
    """Each agent's share of steps in ``lanes[agent]`` (default: its preferred lane)."""
    policies = training.checkpoint_policies(folder, update)
    rows = [r for ep in run_episodes(pool, policies, list(range(100, 108)),
                                     deterministic=False) for r in ep]
    want = lanes or {r["agent"]: r["preferred_lane"] for r in rows}
    return {a: float(np.mean([r["lane"] == want[a] for r in rows if r["agent"] == a]))
            for a in policies}


LANE_CFG = {"updates": 10, "n_steps": 200, "batch_size": 100, "n_epochs": 5,
            "learning_rate": 2e-3, "gamma": 0.9, "ent_coef": 0.0,
            "obs_scale": [1.0, 5.0, 4.0, 10.0, 10.0], "checkpoints": [0]}


def test_every_agent_learns_its_own_lane(lane_pool, tmp_path):
    cfg = tiny(**LANE_CFG)
    out = training.train(cfg, lane_pool, tmp_path, seed=0, key="k", progress=False)
    before, after = (lane_shares(lane_pool, tmp_path, u) for u in (0, cfg.updates))
    for agent in before:
        assert after[agent] > 0.7 and after[agent] > before[agent] + 0.3, (before, after)
    # The final policies are also saved as policy folders that act like the checkpoint.
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 5, 5)).astype(np.float32)
    for agent, policy in training.checkpoint_policies(tmp_path, cfg.updates).items():
        final = load_policy(out["policies"][agent])
        assert final.meta["trainer"] == "ippo" and final.meta["trained_in"] == "sumo"
        np.testing.assert_array_equal(final.act(obs), policy.act(obs))


def test_the_relabelling_hook_decides_what_is_learnt(lane_pool, tmp_path):
    """The environment pays lane 3; a hook that pays lane 0 instead is what is learnt, and
    its rewards are the learner's only rewards (the truncation bootstrap comes after)."""
    cfg = tiny(**LANE_CFG)
    seen = []

    def pay_lane_0(learner, batch):
        assert set(batch.agent) == {learner}  # IPPO: each learner sees its own agent
        seen.append(batch)
        np.testing.assert_array_equal(batch.rewards, batch.components["lane_preference"]
                                      - 0.5 * batch.terminated)  # LANE_ONLY's collision
        return (batch.lane == 0).astype(float)

    training.train(cfg, lane_pool, tmp_path, seed=0, key="k", relabel=pay_lane_0,
                   progress=False)
    assert len(seen) == 3 * cfg.updates
    b = seen[0]
    assert b.obs.shape == (len(b), 5, 5) and b.next_obs.shape == b.obs.shape
    assert b.truncated.any()
    after = lane_shares(lane_pool, tmp_path, cfg.updates,
                        dict.fromkeys(("agent_0", "agent_1", "agent_2"), 0))
    assert all(share > 0.7 for share in after.values()), after


def weights(folder, update):
    path = folder / "checkpoints" / ckpt.checkpoint_name(update)
    return {f.name: load_policy(f).module.state_dict() for f in sorted(path.iterdir())}


def assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for name in a:
        for key in a[name]:
            assert torch.equal(a[name][key], b[name][key]), (name, key)


@pytest.fixture(scope="module")
def traffic_pool():
    with EnvPool(EnvSpec("4lane", "sumo", {"duration": 8}), 2) as pool:
        yield pool


@pytest.mark.parametrize("overlap", [False, True], ids=["lockstep", "overlap"])
def test_deterministic_and_resumes_to_the_same_result(traffic_pool, tmp_path, overlap):
    cfg = tiny(n_envs=2, updates=3, overlap=overlap)
    hook = CountingHook()
    training.train(cfg, traffic_pool, tmp_path / "a", seed=3, key="k", progress=False)
    # The identity hook (returns the environment's rewards) gives exactly the same run.
    out = training.train(cfg, traffic_pool, tmp_path / "b", seed=3, key="k", relabel=hook,
                         progress=False)
    assert_same_weights(weights(tmp_path / "a", 3), weights(tmp_path / "b", 3))
    assert hook.updates == [1, 2, 3] and out["learners"] == {a: a for a in hook.learners}
    assert ckpt.saved_updates(tmp_path / "a" / "checkpoints") == [0, 1, 3]
    # Kill after the second update, rerun: resumes there and ends identical.
    with pytest.raises(KeyboardInterrupt):
        training.train(cfg, traffic_pool, tmp_path / "c", seed=3, key="k",
                       relabel=CountingHook(dies_after=2), progress=False)
    assert ckpt.load_weights(tmp_path / "c" / "resume.pt")["updates_done"] == 2
    logs, resumed = [], CountingHook()
    out = training.train(cfg, traffic_pool, tmp_path / "c", seed=3, key="k",
                         relabel=resumed, progress=False, log=logs.append)
    assert out["updates"] == 3 and any("resuming after update 2" in m for m in logs)
    assert resumed.updates == [1, 2, 3]  # the hook's own state came back from resume.pt
    assert_same_weights(weights(tmp_path / "a", 3), weights(tmp_path / "c", 3))
    rows = (tmp_path / "c" / "updates.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[-1].startswith("3,")
    steps = [r.split(",")[:2] for r in (tmp_path / "a" / "updates.csv").read_text()
             .splitlines()]
    assert steps == [r.split(",")[:2] for r in rows]  # update, env_steps
    # A different key (other training inputs) does not resume.
    other = training.train(cfg, traffic_pool, tmp_path / "c", seed=4, key="other",
                           progress=False, log=logs.append)
    assert other["updates"] == 3 and other["env_steps"] == 3 * 2 * cfg.n_steps
    assert any(m.startswith(f"not resuming {tmp_path / 'c' / 'resume.pt'}: written for other "
                            "training inputs (key k, this run's other") for m in logs)


def test_overlap_learns_from_rollouts_of_the_previous_weights(traffic_pool, tmp_path):
    """Overlapped, the update from j to j + 1 updates learns from a rollout collected by
    the weights after j - 1 updates (the initial ones for the first), and the hook sees
    that rollout: its log-probabilities are those weights', not the learner's."""
    cfg = tiny(n_envs=2, updates=3, overlap=True, checkpoints=[0, 1, 2])
    seen: list = []

    def keep(learner, batch):
        seen.append((learner, batch))
        return batch.rewards

    training.train(cfg, traffic_pool, tmp_path, seed=5, key="k", relabel=keep,
                   progress=False)
    assert len(seen) == 3 * cfg.updates
    for j in range(cfg.updates):
        collected_by = training.checkpoint_policies(tmp_path, max(0, j - 1))
        current = training.checkpoint_policies(tmp_path, j)
        for learner, batch in seen[3 * j:3 * j + 3]:
            obs = torch.as_tensor(batch.obs)
            actions = torch.as_tensor(batch.actions)
            with torch.no_grad():
                _, logp, _ = collected_by[learner].module.evaluate_actions(obs, actions)
                _, now, _ = current[learner].module.evaluate_actions(obs, actions)
            np.testing.assert_allclose(batch.log_probs, logp.numpy(), atol=1e-5)
            if j >= 1:  # the learner has moved on since
                assert not np.allclose(batch.log_probs, now.numpy(), atol=1e-5)


def test_overlap_with_a_shared_learner_and_a_hook_that_uses_the_pool(traffic_pool, tmp_path):
    """A shared learner (the generalists', AIRL's, fine-tuning's map), overlapped, with a
    hook that steps the pool after every update as the fine-tuning curve does: the run
    is deterministic and the hook's use of the pool does not disturb the collection."""
    cfg = tiny(n_envs=2, updates=3, overlap=True, checkpoints=[])
    agents = list(traffic_pool.possible_agents)

    class PoolHook:
        def __init__(self):
            self.steps = []

        def __call__(self, learner, batch):
            assert learner == "all" and set(batch.agent) <= set(agents)
            return batch.rewards

        def after_update(self, update, batches, policies):
            traffic_pool.reset({0: 999})
            out = traffic_pool.step({0: dict.fromkeys(agents, 0)})
            self.steps.append(len(out[0].rewards))

    runs = []
    for name in ("a", "b"):
        hook = PoolHook()
        out = training.train(cfg, traffic_pool, tmp_path / name, seed=1, key="k",
                             learners=LearnerMap.shared(agents, "all"), relabel=hook,
                             progress=False)
        runs.append(load_policy(out["policies"]["all"]).module.state_dict())
        assert hook.steps == [len(agents)] * cfg.updates
    assert_same_weights({"all": runs[0]}, {"all": runs[1]})


class CountingHook:
    """The identity relabelling, with an ``after_update`` step and resumable state."""

    def __init__(self, dies_after: int | None = None) -> None:
        self.updates: list[int] = []
        self.learners: set[str] = set()
        self.dies_after = dies_after

    def __call__(self, learner, batch):
        self.learners.add(learner)
        return batch.rewards

    def after_update(self, update, batches, policies):
        assert set(batches) <= set(policies)
        if self.dies_after is not None and update > self.dies_after:
            raise KeyboardInterrupt("simulated kill")
        self.updates.append(update)
        return {"calls": float(len(self.updates))}

    def state_dict(self):
        return {"updates": list(self.updates)}

    def load_state_dict(self, state):
        self.updates = list(state["updates"])


def test_dead_agents_add_no_transitions(traffic_pool):
    cfg = tiny(n_envs=2, n_steps=60)
    pop = Cohort(cfg, LearnerMap.per_agent(traffic_pool.possible_agents),
                 common.observation_space(traffic_pool.scenario), spaces.Discrete(5), seed=0)
    traj, stats, steps = pop.collect(traffic_pool, update=0)
    assert steps == 2 * 60
    for agent in traffic_pool.possible_agents:
        s = stats[agent]
        running = len(traj[agent]) - sum(s.lengths)  # the unfinished last episodes
        assert 0 <= running <= 2 * 8
        assert len(traj[agent]) <= steps
    # The untrained policy crashes: crashed agents waited for their episode to end.
    assert any(sum(stats[a].crashes) > 0 for a in stats)
    assert any(len(traj[a]) < steps for a in traj)
    # Every crash ends its stream's episode, with no bootstrap on the terminal reward.
    for tr in traj.values():
        for stream in tr.streams.values():
            assert stream.starts[:1] in ([True], [])
            assert all(stream.starts[i + 1] == stream.dones[i] for i in range(len(stream) - 1))


def sb3_returns(rewards, values, dones, last_value, last_done, gamma, lam):
    """SB3's own computation on one environment, for comparison."""
    obs_space, act_space = spaces.Box(-1, 1, (2,)), spaces.Discrete(2)
    buf = RolloutBuffer(len(rewards), obs_space, act_space, gamma=gamma, gae_lambda=lam)
    starts = [True, *dones[:-1]]
    for r, v, s in zip(rewards, values, starts, strict=True):
        buf.add(np.zeros((1, 2)), np.zeros((1, 1)), np.array([r]), np.array([s]),
                torch.tensor([v]), torch.tensor([0.0]))
    buf.compute_returns_and_advantage(torch.tensor([last_value]), np.array([last_done]))
    return buf.returns[:, 0], buf.advantages[:, 0]


def test_truncation_bootstraps_termination_does_not():
    gamma, lam = 0.9, 0.8
    tr = Trajectories(gamma=gamma, gae_lambda=lam)
    obs = np.zeros((5, 5), dtype=np.float32)
    # Episode 1: two steps, truncated (time limit) with V(final obs) = 10.
    tr.add(0, "a", obs, 1, 0.5, 0.0, 1.0, terminated=False, truncated=False)
    tr.add(0, "a", obs, 1, 0.6, 0.0, 1.0, terminated=False, truncated=True, final_value=10.0)
    # Episode 2: one step, crashed: V(final obs) must not count.
    tr.add(0, "a", obs, 1, 0.7, 0.0, -0.5, terminated=True, truncated=False, final_value=99.0)
    # Episode 3: still running when the rollout ends, V(next obs) = 2.
    tr.add(0, "a", obs, 1, 0.8, 0.0, 1.0, terminated=False, truncated=False)
    tr.set_last_value(0, "a", 2.0)
    s = tr.stream(0, "a")
    assert s.rewards == [1.0, 1.0, -0.5, 1.0]  # the environment's, as the hook sees them
    learnt = tr.learning_rewards()
    assert learnt.tolist() == [1.0, 1.0 + gamma * 10.0, -0.5, 1.0]
    # A relabelled reward gets the same bootstrap, after relabelling.
    assert tr.learning_rewards(np.zeros(4)).tolist() == [0.0, gamma * 10.0, 0.0, 0.0]
    assert s.starts == [True, False, True, True] and s.dones == [False, True, True, False]
    returns, adv = tr.returns_and_advantages(s, learnt)
    # The crash step's return is its reward alone; the truncated step's is r + gamma*V.
    assert returns[2] == pytest.approx(-0.5)
    assert returns[1] == pytest.approx(1.0 + gamma * 10.0)
    ref_ret, ref_adv = sb3_returns(learnt, s.values, s.dones, 2.0, False, gamma, lam)
    np.testing.assert_allclose(returns, ref_ret, rtol=1e-6)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-6)


def test_buffer_fills_an_sb3_learner():
    cfg = tiny()
    space = spaces.Box(-1, 1, (5, 5), np.float32)
    model = build_learner(cfg, space, spaces.Discrete(5), seed=0)
    tr = Trajectories(gamma=cfg.gamma, gae_lambda=cfg.gae_lambda)
    rng = np.random.default_rng(0)
    for i in range(40):
        tr.add(i % 2, "a", rng.uniform(-1, 1, (5, 5)).astype(np.float32), i % 5, 0.1, -1.6,
               1.0, terminated=i == 17, truncated=i == 31, final_value=0.5)
    buffer = tr.to_buffer(space, spaces.Discrete(5))
    assert buffer.buffer_size == 40
    before = {k: v.clone() for k, v in model.policy.state_dict().items()}
    losses = model.train_on(buffer, progress_remaining=1.0)
    assert "losses/policy_gradient_loss" in losses
    assert any(not torch.equal(before[k], v) for k, v in model.policy.state_dict().items())


def test_checkpoints_reload_weights_only(tmp_path, scenario):
    cfg = tiny()
    space = spaces.Box(-1, 1, (5, 5), np.float32)
    model = build_learner(cfg, space, spaces.Discrete(5), seed=1)
    ckpt.save_checkpoint(tmp_path / "checkpoints", 7, {"shared": model.policy},
                         scenario=scenario, trained_in="sumo", trainer="test")
    (tmp_path / "learners.json").write_text(LearnerMap.shared(["a", "b"]).to_json())
    assert not list((tmp_path / "checkpoints").glob(".*"))  # no temporary left behind
    loaded = training.checkpoint_policies(tmp_path, 7)
    assert loaded["a"] is loaded["b"]  # agents sharing a learner share its policy
    for k, v in model.policy.state_dict().items():
        assert torch.equal(loaded["a"].module.state_dict()[k], v)
    with pytest.raises(FileNotFoundError, match="saved: \\[7\\]"):
        training.checkpoint_policies(tmp_path, 8)


def test_obs_scale_is_inside_the_policy(tmp_path, scenario):
    """``obs_scale`` multiplies each feature column inside the policy: None leaves the
    default flattening, and a reloaded scaled policy acts exactly like the saved one."""
    space = spaces.Box(-1, 1, (5, 5), np.float32)
    obs = torch.as_tensor(np.random.default_rng(0).uniform(-1, 1, (16, 5, 5)),
                          dtype=torch.float32)
    plain, unscaled = (build_learner(tiny(**kw), space, spaces.Discrete(5), seed=2).model
                       for kw in ({}, {"obs_scale": None}))
    assert unscaled.policy.state_dict().keys() == plain.policy.state_dict().keys()
    assert torch.equal(unscaled.policy.extract_features(obs, unscaled.policy.features_extractor),
                       torch.flatten(obs, 1))
    cfg = tiny(obs_scale=[1, 5, 4, 10, 10])
    model = build_learner(cfg, space, spaces.Discrete(5), seed=2).model
    scale = torch.tensor([1.0, 5.0, 4.0, 10.0, 10.0])
    assert torch.equal(model.policy.extract_features(obs, model.policy.features_extractor),
                       torch.flatten(obs * scale, 1))
    assert not any("scale" in n for n, _ in model.policy.named_parameters())
    ckpt.save_checkpoint(tmp_path / "checkpoints", 1, {"agent_0": model.policy},
                         scenario=scenario, trained_in="sumo", trainer="test")
    loaded = load_policy(tmp_path / "checkpoints" / ckpt.checkpoint_name(1) / "agent_0")
    model.policy.set_training_mode(False)
    with torch.no_grad():
        want, _, _ = model.policy(obs, deterministic=True)
    assert np.array_equal(loaded.act(obs.numpy()), want.numpy())
    with pytest.raises(ValueError, match="feature columns"):
        build_learner(tiny(obs_scale=[1, 2]), space, spaces.Discrete(5), seed=2)


def test_highway_twin_smoke(tmp_path):
    """The same training and recording path in the highway-env twin (tiny: it is slow)."""
    cfg = tiny(updates=1, n_steps=6, batch_size=8, n_epochs=1, checkpoints=[0])
    with EnvPool(EnvSpec("4lane", "highway", {"duration": 3}), 1) as pool:
        out = training.train(cfg, pool, tmp_path, seed=0, key="k", progress=False)
        assert out["updates"] == 1 and out["env_steps"] == 6
        policies = training.checkpoint_policies(tmp_path, 1)
        assert all(p.meta["trained_in"] == "highway" for p in policies.values())
        rows = [r for ep in run_episodes(pool, policies, [7], deterministic=False)
                for r in ep]
    assert rows and {r["agent"] for r in rows} == set(policies)
    assert all(r["obs"].shape == (25,) for r in rows)
