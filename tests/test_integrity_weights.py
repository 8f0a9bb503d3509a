"""Weights checked where they are read: policy folders, GRID models, AIRL rewards and the
training resume state carry or get a digest, must be finite, and fail with one exception
type (``ArtifactError``) naming the file and the remedy. The damage is done to real files
written by the real savers (flipped bytes, truncation, NaN weights saved properly)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch
from gymnasium import spaces

from sumo_grid.conf.schema import IppoConfig
from sumo_grid.integrity import DIGEST_KEY, ArtifactError, ArtifactWarning, sha256_file
from sumo_grid.policies.folder import load_policy, save_policy
from sumo_grid.rl.airl import AirlDiscriminator, load_reward, save_reward
from sumo_grid.rl.checkpoint import load_weights, save_torch_atomic
from sumo_grid.rl.learners import build_learner

SPACE = spaces.Box(-1, 1, (5, 5), np.float32)


def sb3_policy(seed: int = 1):
    return build_learner(IppoConfig(net_arch=[16]), SPACE, spaces.Discrete(5), seed).policy


def saved(tmp_path, scenario, policy=None, name="p"):
    return save_policy(tmp_path / name, policy or sb3_policy(), scenario=scenario,
                       trained_in="sumo", trainer="test")


def flip_bytes(path, n: int = 64) -> None:
    """Invert ``n`` bytes at the end of the file (tensor data, past the header)."""
    data = bytearray(path.read_bytes())
    for i in range(len(data) - n, len(data)):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def test_policy_json_records_the_digest_of_its_weights(tmp_path, scenario):
    folder = saved(tmp_path, scenario)
    meta = json.loads((folder / "policy.json").read_text())
    assert meta[DIGEST_KEY] == sha256_file(folder / "policy.safetensors")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checked folder loads without a warning
        load_policy(folder)


def test_flipped_bytes_in_the_weights_are_refused(tmp_path, scenario):
    folder = saved(tmp_path, scenario)
    flip_bytes(folder / "policy.safetensors")
    with pytest.raises(ArtifactError, match=r"policy\.safetensors: its sha256 .* differs") as err:
        load_policy(folder)
    assert err.value.path == folder / "policy.safetensors"
    assert "Fix: delete" in str(err.value)
    import pickle  # the error crosses process boundaries intact (sweep workers, Ray)

    again = pickle.loads(pickle.dumps(err.value))
    assert type(again) is ArtifactError and str(again) == str(err.value)
    assert again.path == err.value.path


def test_nan_weights_are_refused(tmp_path, scenario):
    policy = sb3_policy()
    with torch.no_grad():
        policy.action_net.weight[0, 0] = float("nan")
        policy.value_net.bias[0] = float("inf")
    folder = saved(tmp_path, scenario, policy)  # a valid digest of invalid weights
    with pytest.raises(ArtifactError, match=r"not finite .*action_net\.weight") as err:
        load_policy(folder)
    assert "value_net.bias" in str(err.value)
    assert err.value.path == folder / "policy.safetensors"


def test_truncated_policy_json_names_the_file_and_line(tmp_path, scenario):
    folder = saved(tmp_path, scenario)
    text = (folder / "policy.json").read_text()
    (folder / "policy.json").write_text(text[: len(text) // 2])
    with pytest.raises(ArtifactError, match=r"policy\.json:\d+: not valid JSON"):
        load_policy(folder)


def test_an_old_folder_without_digest_loads_with_a_warning(tmp_path, scenario):
    folder = saved(tmp_path, scenario)
    fresh = load_policy(folder)
    meta = json.loads((folder / "policy.json").read_text())
    del meta[DIGEST_KEY]
    (folder / "policy.json").write_text(json.dumps(meta))
    with pytest.warns(ArtifactWarning, match=f"no {DIGEST_KEY}"):
        old = load_policy(folder)
    obs = np.random.default_rng(0).uniform(-1, 1, (4, 5, 5)).astype(np.float32)
    assert np.array_equal(old.probs(obs), fresh.probs(obs))
    # Unchecked is not unchecked for everything: a damaged header still names the file.
    (folder / "policy.safetensors").write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{garbage")
    with pytest.warns(ArtifactWarning), pytest.raises(
            ArtifactError, match=r"policy\.safetensors: not a readable safetensors"):
        load_policy(folder)


def test_the_remedy_names_the_stage_that_wrote_the_file(tmp_path, scenario):
    run = tmp_path / "run"
    run.mkdir()
    (run / "run.json").write_text("{}")
    folder = saved(run / "ippo" / "policies", scenario, name="agent_0")
    flip_bytes(folder / "policy.safetensors")
    with pytest.raises(ArtifactError) as err:
        load_policy(folder)
    assert str(err.value).endswith(f"Fix: delete the folder {run / 'ippo'} and rerun the "
                                   "same command: stage ippo runs again and rewrites it")


def grid_model(tmp_path):
    from sumo_grid.grid import GridDataset, fit, load_preset, save

    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (60, 3)).astype(np.float32)
    data = GridDataset.from_arrays(rng.integers(0, 2, 60), s, rng.integers(0, 2, 60),
                                   s[:, 0], n_agents=2, n_actions=2)
    cfg = load_preset("driving", ["general.hidden=8", "general.depth=1", "specific.hidden=4",
                                  "embedding_net.hidden=4", "epochs=1", "batch_size=32",
                                  "progress=false", "threads=1"])
    return save(fit(data, cfg), tmp_path / "grid")


def test_grid_models_are_checked_alike(tmp_path):
    from sumo_grid.grid import GridFileError, load

    folder = grid_model(tmp_path)
    meta = json.loads((folder / "grid.json").read_text())
    assert meta[DIGEST_KEY] == sha256_file(folder / "grid.safetensors")
    load(folder)
    flip_bytes(folder / "grid.safetensors")
    with pytest.raises(GridFileError, match=r"grid\.safetensors: not a GRID model \(its "
                                            r"sha256") as err:
        load(folder)
    assert isinstance(err.value, ArtifactError)
    import pickle

    assert str(pickle.loads(pickle.dumps(err.value))) == str(err.value)
    # NaN weights with a digest that matches them
    from safetensors.torch import load_file, save_file

    folder = grid_model(tmp_path / "nan")
    tensors = load_file(str(folder / "grid.safetensors"))
    name = next(iter(tensors))
    tensors[name] = torch.full_like(tensors[name], float("nan"))
    save_file(tensors, str(folder / "grid.safetensors"))
    meta = json.loads((folder / "grid.json").read_text())
    (folder / "grid.json").write_text(json.dumps(
        meta | {DIGEST_KEY: sha256_file(folder / "grid.safetensors")}))
    with pytest.raises(GridFileError, match=f"not finite .*{name}"):
        load(folder)
    del meta[DIGEST_KEY]
    (folder / "grid.json").write_text(json.dumps(meta))
    with pytest.warns(ArtifactWarning), pytest.raises(GridFileError, match="not finite"):
        load(folder)


def test_airl_rewards_are_checked_alike(tmp_path):
    disc = AirlDiscriminator((5, 5), 5, 0.95, [8])
    folder = save_reward(tmp_path / "reward", disc)
    load_reward(folder)
    flip_bytes(folder / "reward.safetensors")
    with pytest.raises(ArtifactError, match=r"reward\.safetensors: its sha256"):
        load_reward(folder)
    with torch.no_grad():
        next(disc.parameters()).fill_(float("nan"))
    folder = save_reward(tmp_path / "nan", disc)
    with pytest.raises(ArtifactError, match="not finite"):
        load_reward(folder)


def test_a_damaged_resume_state_names_the_file(tmp_path):
    path = tmp_path / "resume.pt"
    save_torch_atomic(path, {"updates_done": 3, "w": torch.zeros(4)})
    assert load_weights(path)["updates_done"] == 3
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ArtifactError, match=r"resume\.pt: not a readable training state.*"
                                            r"Fix: delete .*resume\.pt"):
        load_weights(path)
