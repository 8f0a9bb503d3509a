"""Behavioural Cloning recovers a deterministic toy expert."""

import numpy as np
import torch
from gymnasium import spaces

from sumo_grid.rl.bc import build_policy, episode_split, train_bc


def toy_expert(obs: np.ndarray) -> np.ndarray:
    """A deterministic policy of the ego row: which of five bins its y coordinate is in."""
    return np.digitize(obs[:, 0, 2], [-0.6, -0.2, 0.2, 0.6])


def test_bc_reaches_95_percent_on_a_deterministic_policy(one_torch_thread):
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(3000, 5, 5)).astype(np.float32)
    actions = toy_expert(obs)
    groups = np.arange(len(obs)) // 40  # "episodes" of 40 rows
    space = spaces.Box(-1.0, 1.0, shape=(5, 5), dtype=np.float32)
    policy = build_policy(space, 5, [256, 256], seed=0)
    result = train_bc(obs, actions, policy, groups=groups, epochs=40, batch_size=256,
                      learning_rate=1e-3, patience=10, seed=0)
    fresh = rng.uniform(-1, 1, size=(2000, 5, 5)).astype(np.float32)
    with torch.no_grad():
        predicted, _, _ = result.policy(torch.as_tensor(fresh), deterministic=True)
    accuracy = float((predicted.numpy() == toy_expert(fresh)).mean())
    assert accuracy >= 0.95, (accuracy, result.summary())
    assert result.val_accuracy >= 0.95
    assert 1 <= result.best_epoch <= result.epochs_run


def test_episode_split_keeps_episodes_whole():
    groups = np.repeat(np.arange(10), 7)
    train, val = episode_split(groups, 0.2, seed=3)
    assert len(np.intersect1d(groups[train], groups[val])) == 0
    assert len(np.unique(groups[val])) == 2
    assert sorted(np.concatenate([train, val]).tolist()) == list(range(70))
