"""Policy folders (safetensors + json, nothing unpickled), ``NeuralPolicy`` against SB3's
own forward pass, the SB3 .zip export, the learner mapping, and the stacked forward pass
of several learners against each learner's own ``predict``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from gymnasium import spaces

import sumo_grid
from sumo_grid.conf.schema import IppoConfig
from sumo_grid.policies.folder import load_policy, sample_inverse_cdf, save_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl.learners import build_learner
from sumo_grid.rl.sb3_adapter import export_sb3_zip
from sumo_grid.rl.stacked import StackedPolicies

SPACE = spaces.Box(-1, 1, (5, 5), np.float32)


def learner(seed: int, **kw):
    cfg = IppoConfig(**({"net_arch": [32, 16]} | kw))
    return build_learner(cfg, SPACE, spaces.Discrete(5), seed)


def observations(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 5, 5)).astype(np.float32)


@pytest.mark.parametrize("scale", [None, [1.0, 5.0, 4.0, 10.0, 10.0]])
def test_round_trip_acts_like_the_sb3_policy(tmp_path, scenario, scale):
    model = learner(3, obs_scale=scale).policy
    model.set_training_mode(False)
    folder = save_policy(tmp_path / "p", model, scenario=scenario, trained_in="sumo",
                         trainer="test", extra={"note": 1})
    assert sorted(f.name for f in folder.iterdir()) == ["policy.json", "policy.safetensors"]
    meta = json.loads((folder / "policy.json").read_text())
    assert meta["net_arch"] == [32, 16] and meta["obs_scale"] == scale
    assert meta["scenario"] == {"name": "4lane", "version": scenario.version}
    assert meta["trained_in"] == "sumo" and meta["extra"] == {"note": 1}
    policy = sumo_grid.load_policy(folder)
    obs = observations(64)
    x = torch.as_tensor(obs)
    with torch.no_grad():
        want_actions, _ = model.predict(obs, deterministic=True)
        dist = model.get_distribution(x)
        want_probs = dist.distribution.probs.numpy()
        want_logp = dist.log_prob(torch.as_tensor(want_actions)).numpy()
        want_values = model.predict_values(x).numpy().reshape(-1)
    acts = policy.act(obs)
    assert acts.dtype == np.int64 and acts.shape == (64,)
    np.testing.assert_array_equal(acts, want_actions)
    np.testing.assert_allclose(policy.probs(obs), want_probs, atol=1e-6)
    np.testing.assert_allclose(policy.log_prob(obs, acts), want_logp, atol=1e-5)
    np.testing.assert_allclose(policy.value(obs), want_values, atol=1e-6)
    # A trainable copy has the same weights and its own optimiser.
    copy = policy.sb3_policy(learning_rate=1e-3)
    assert copy.optimizer.param_groups[0]["lr"] == 1e-3
    for k, v in model.state_dict().items():
        assert torch.equal(copy.state_dict()[k], v)


def test_loading_a_policy_builds_no_optimiser(tmp_path, scenario):
    """A frozen policy loads without a torch optimiser, whose construction imports
    torch._dynamo (seconds of CPU per evaluation worker); a fresh interpreter, since this
    one has trained a learner already. Its trainable copy still gets one (the test above)."""
    folder = save_policy(tmp_path / "p", learner(1).policy, scenario=scenario,
                         trained_in="sumo", trainer="test")
    probe = ("import sys\n"
             "from sumo_grid.policies.folder import load_policy\n"
             f"p = load_policy({str(folder)!r})\n"
             "print(type(p.module.optimizer).__name__, 'torch._dynamo' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["_NoOptimizer", "False"]


def test_sampling_is_one_draw_per_row_inverse_cdf():
    probs = np.array([[0.1, 0.2, 0.3, 0.4, 0.0]] * 4)
    gens = [np.random.default_rng(i) for i in range(4)]
    u = [np.random.default_rng(i).random() for i in range(4)]
    want = [int(np.searchsorted(np.cumsum(probs[0]), x)) for x in u]
    assert sample_inverse_cdf(probs, gens).tolist() == want
    # One generator for the batch: the same as one draw per row in row order.
    rng, ref = np.random.default_rng(9), np.random.default_rng(9)
    got = sample_inverse_cdf(probs, rng)
    again = [int(np.searchsorted(np.cumsum(probs[0]), ref.random())) for _ in range(4)]
    assert got.tolist() == again
    assert rng.random() == ref.random()  # exactly four draws were taken
    with pytest.raises(ValueError, match="3 generators for 4"):
        sample_inverse_cdf(probs, gens[:3])


def test_sampled_actions_follow_the_probabilities(tmp_path, scenario):
    policy = load_policy(save_policy(tmp_path / "p", learner(1).policy, scenario=scenario,
                                     trained_in="sumo", trainer="test"))
    obs = np.repeat(observations(1), 4000, axis=0)
    acts = policy.act(obs, deterministic=False, rng=np.random.default_rng(0))
    freq = np.bincount(acts, minlength=5) / len(acts)
    np.testing.assert_allclose(freq, policy.probs(obs[:1])[0], atol=0.03)


def test_bad_policy_folders_fail_clearly(tmp_path, scenario):
    with pytest.raises(FileNotFoundError, match=r"policy\.json is missing"):
        load_policy(tmp_path)
    folder = save_policy(tmp_path / "p", learner(1).policy, scenario=scenario,
                         trained_in="sumo", trainer="test")
    meta = json.loads((folder / "policy.json").read_text())
    (folder / "policy.json").write_text(json.dumps(meta | {"net_arch": [8]}))
    with pytest.raises(ValueError, match="do not fit the architecture"):
        load_policy(folder)
    (folder / "policy.json").write_text("{not json")
    with pytest.raises(ValueError, match=r"policy\.json:1: not valid JSON"):
        load_policy(folder)


def test_sb3_zip_export_loads_in_plain_sb3(tmp_path, scenario):
    from stable_baselines3 import PPO

    model = learner(5, obs_scale=[1.0, 5.0, 4.0, 10.0, 10.0]).policy
    folder = save_policy(tmp_path / "p", model, scenario=scenario, trained_in="sumo",
                         trainer="test")
    zipped = export_sb3_zip(folder, tmp_path / "policy.zip")
    loaded = PPO.load(zipped, device="cpu")
    obs = observations(32)
    want, _ = model.predict(obs, deterministic=True)
    got, _ = loaded.predict(obs, deterministic=True)
    np.testing.assert_array_equal(got, want)


def test_learner_maps(scenario):
    agents = list(scenario.agent_names)
    assert LearnerMap.per_agent(agents).learners == agents
    shared = LearnerMap.shared(agents, "generalist")
    assert shared.learners == ["generalist"] and shared.agents_of("generalist") == agents
    groups = LearnerMap.by_preference(scenario)
    assert groups.learners == [f"lane_{a.preferred_lane}" for a in scenario.population.agents]
    assert LearnerMap.from_json(groups.to_json()) == groups
    assert LearnerMap.from_config("group", scenario) == groups
    with pytest.raises(ValueError, match="per_agent, shared, group"):
        LearnerMap.from_config("pooled", scenario)
    with pytest.raises(ValueError, match="have no learner"):
        LearnerMap.per_agent(agents[:1]).check_covers(agents)


def test_stacked_forward_matches_each_learners_predict():
    policies = [learner(s, obs_scale=sc).policy for s, sc in
                ((0, [1.0, 5.0, 4.0, 10.0, 10.0]), (1, [1.0, 2.0, 2.0, 2.0, 2.0]), (2, None))]
    with pytest.raises(ValueError, match="same architecture"):
        StackedPolicies(policies)
    policies[2] = learner(2, obs_scale=[1.0, 1.0, 1.0, 1.0, 1.0]).policy
    stack = StackedPolicies(policies)
    obs = observations(7)
    index = np.array([2, 0, 0, 1, 2, 2, 0])  # uneven groups, as when agents have crashed
    actions, values, logps = stack.step(obs, index, deterministic=True)
    for i, g in enumerate(index):
        p = policies[g]
        want, _ = p.predict(obs[i:i + 1], deterministic=True)
        x = torch.as_tensor(obs[i:i + 1])
        with torch.no_grad():
            v, lp, _ = p.evaluate_actions(x, torch.as_tensor(want))
        assert actions[i] == want[0]
        assert values[i] == pytest.approx(float(v), abs=1e-5)
        assert logps[i] == pytest.approx(float(lp), abs=1e-5)
    # Sampled: the stacked log-probs are those of the sampled actions under each learner.
    torch.manual_seed(0)
    actions, _, logps = stack.step(obs, index)
    for i, g in enumerate(index):
        with torch.no_grad():
            _, lp, _ = policies[g].evaluate_actions(torch.as_tensor(obs[i:i + 1]),
                                                    torch.as_tensor(actions[i:i + 1]))
        assert logps[i] == pytest.approx(float(lp), abs=1e-5)
    # The stack is a copy: it sees new weights only after refresh().
    with torch.no_grad():
        policies[0].action_net.bias.add_(5.0 * torch.eye(5)[4])
    assert not (stack.step(obs, index, deterministic=True)[0][index == 0] == 4).all()
    stack.refresh()
    assert (stack.step(obs, index, deterministic=True)[0][index == 0] == 4).all()
