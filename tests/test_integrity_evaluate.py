"""The evaluate stage never drops a policy in silence: a method whose folder does not
exist (not trained in this run) is skipped and named; a folder that exists but does not
load is an ``ArtifactError`` from the catalogue or the evaluation, which fails the stage.
Real policy folders from the real saver, damaged on disk."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from sumo_grid.conf.schema import IppoConfig
from sumo_grid.integrity import ArtifactError
from sumo_grid.policies.folder import save_policy
from sumo_grid.rl.learners import build_learner
from sumo_grid.rollout import both_simulators
from sumo_grid.rollout.catalogue import discover

AGENTS = ["agent_0", "agent_1", "agent_2"]


@pytest.fixture
def run_dir(tmp_path, scenario):
    """A run folder with the generalist and BC saved, nothing else trained."""
    policy = build_learner(IppoConfig(net_arch=[8]), spaces.Box(-1, 1, (5, 5), np.float32),
                           spaces.Discrete(5), 0).policy
    for rel in ("generalist/policy", "baselines/bc/policy"):
        save_policy(tmp_path / rel, policy, scenario=scenario, trained_in="sumo",
                    trainer="test")
    return tmp_path


def test_what_was_not_trained_is_skipped_and_named(run_dir):
    entries, skipped = discover(run_dir, AGENTS, "sumo", ["random"])
    assert [e.name for e in entries] == ["random", "generalist", "bc"]
    assert any(line.startswith("airl: no policy folder") for line in skipped)
    assert any(line.startswith("ippo experts: no policy folder") for line in skipped)
    assert any(line.startswith("finetune: no policy folder") for line in skipped)


def test_a_folder_that_exists_but_is_not_whole_is_an_error(run_dir):
    (run_dir / "baselines" / "bc" / "policy" / "policy.safetensors").unlink()
    with pytest.raises(ArtifactError, match=r"bc/policy: a policy folder without "
                                            r"policy\.safetensors"):
        discover(run_dir, AGENTS, "sumo", [])


def test_a_truncated_policy_json_is_an_error_not_a_default(run_dir):
    meta = run_dir / "generalist" / "policy" / "policy.json"
    meta.write_text(meta.read_text()[:120])
    with pytest.raises(ArtifactError, match=r"generalist/policy/policy\.json:\d+: not valid"):
        discover(run_dir, AGENTS, "sumo", [])


def test_weights_that_do_not_load_fail_the_evaluation(run_dir):
    entries, _ = discover(run_dir, AGENTS, "sumo", [])
    weights = run_dir / "baselines" / "bc" / "policy" / "policy.safetensors"
    data = bytearray(weights.read_bytes())
    data[-1] ^= 0xFF
    weights.write_bytes(bytes(data))
    plan = both_simulators.Plan(scenario="4lane", simulators=["sumo"], seeds={"sumo": [0]},
                          progress=False)
    with pytest.raises(ArtifactError, match=r"bc/policy/policy\.safetensors: its sha256"):
        both_simulators.evaluate(entries, plan, log=lambda _: None)
