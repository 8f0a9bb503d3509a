"""Behavioural Cloning: the actor of an SB3 ``MlpPolicy`` fitted to expert meta-actions.

The BC baseline of the GRID paper (hidden layers [256, 256], cross-entropy, lr 1e-3,
batch 2048, up to 500 epochs). The network is an SB3 ``ActorCriticPolicy`` rather than a
bare MLP so that AIRL can warm-start its generator from it, KL-control can use it as a
prior, and it is saved and exported like every other policy of the study. Only the actor
(features, policy branch, action head) is trained; the value branch keeps its initial
weights and is left to whichever learner starts from this policy.

Early stopping: a seeded share of the demonstration EPISODES (rows of one episode are
strongly correlated, so a row split would leak) is held out; training stops after
``patience`` epochs without a lower held-out loss and the best epoch's weights are kept.
``imitation``'s BC would do this, but it cannot be installed beside gymnasium 1.x and
PettingZoo 1.27 (it pins gymnasium ~=0.29 and SB3 ~=2.2), so it is written here.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from tqdm import tqdm


@dataclass
class BCResult:
    """A fitted BC policy and how the fit went."""

    policy: ActorCriticPolicy
    """The SB3 policy with the best held-out epoch's weights, in eval mode."""
    best_epoch: int
    """Epoch (from 1) whose weights were kept; 0 = the initial weights."""
    epochs_run: int
    train_accuracy: float
    """Share of training rows whose most likely action is the expert's."""
    val_accuracy: float
    """The same on the held-out episodes (NaN when nothing is held out)."""
    history: list[dict[str, float]] = field(default_factory=list)
    """Per epoch: train_loss, val_loss, val_accuracy."""

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures of the fit (no weights)."""
        return {"best_epoch": self.best_epoch, "epochs_run": self.epochs_run,
                "train_accuracy": self.train_accuracy, "val_accuracy": self.val_accuracy,
                "final": self.history[-1] if self.history else {}}


def build_policy(obs_space: spaces.Box, n_actions: int, net_arch: list[int],
                 policy_kwargs: dict[str, Any] | None = None, seed: int = 0
                 ) -> ActorCriticPolicy:
    """An SB3 ``ActorCriticPolicy`` with hidden layers ``net_arch`` (its weights seeded)."""
    torch.manual_seed(seed)
    kwargs = dict(policy_kwargs or {}) | {"net_arch": list(net_arch)}
    return ActorCriticPolicy(obs_space, spaces.Discrete(n_actions), lambda _: 0.0, **kwargs)


def episode_split(groups: np.ndarray, val_fraction: float, seed: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Row indices (train, held out), splitting whole groups (episodes), seeded.

    With ``val_fraction`` 0, or fewer than two groups, nothing is held out.
    """
    groups = np.asarray(groups)
    unique = np.unique(groups)
    n_val = round(len(unique) * val_fraction)
    if val_fraction <= 0 or len(unique) < 2:
        return np.arange(len(groups)), np.zeros(0, dtype=np.int64)
    n_val = min(max(n_val, 1), len(unique) - 1)
    held = np.random.default_rng(seed).permutation(unique)[:n_val]
    mask = np.isin(groups, held)
    return np.flatnonzero(~mask), np.flatnonzero(mask)


def _log_likelihood(policy: ActorCriticPolicy, obs: torch.Tensor, actions: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-row log pi(a|s) and whether the most likely action is the expert's."""
    dist = policy.get_distribution(obs)
    logp = dist.log_prob(actions)
    hit = dist.distribution.probs.argmax(dim=1) == actions
    return logp, hit


@torch.no_grad()
def _score(policy: ActorCriticPolicy, obs: torch.Tensor, actions: torch.Tensor,
           chunk: int = 8192) -> tuple[float, float]:
    """(mean cross-entropy, accuracy) over all rows, in chunks."""
    if len(obs) == 0:
        return float("nan"), float("nan")
    loss = hits = 0.0
    for i in range(0, len(obs), chunk):
        logp, hit = _log_likelihood(policy, obs[i:i + chunk], actions[i:i + chunk])
        loss -= float(logp.sum())
        hits += float(hit.sum())
    return loss / len(obs), hits / len(obs)


def train_bc(obs: np.ndarray, actions: np.ndarray, policy: ActorCriticPolicy, *,
             groups: np.ndarray | None = None, learning_rate: float = 1e-3,
             batch_size: int = 2048, epochs: int = 500, val_fraction: float = 0.2,
             patience: int = 20, seed: int = 0, progress: bool = False,
             log: Callable[[int, dict[str, float]], None] | None = None) -> BCResult:
    """Fit ``policy``'s actor to (obs, actions) by cross-entropy; keep the best epoch.

    ``obs``: (rows, *obs_shape) raw observations, ``actions``: (rows,) meta-actions,
    ``groups``: (rows,) episode keys for the held-out split (None: every row its own
    group). ``log(epoch, scalars)`` is called after every epoch (e.g. TensorBoard).
    """
    obs = np.asarray(obs, dtype=np.float32)
    actions = np.asarray(actions, dtype=np.int64).reshape(-1)
    if len(obs) != len(actions) or len(obs) == 0:
        raise ValueError(f"BC needs one action per observation and some rows: got "
                         f"{len(obs)} observations, {len(actions)} actions")
    if epochs < 1 or batch_size < 1 or patience < 1:
        raise ValueError("BC needs epochs, batch_size and patience >= 1")
    groups = np.arange(len(obs)) if groups is None else np.asarray(groups)
    train_rows, val_rows = episode_split(groups, val_fraction, seed)
    device = policy.device
    o_tr = torch.as_tensor(obs[train_rows], device=device)
    a_tr = torch.as_tensor(actions[train_rows], device=device)
    o_va = torch.as_tensor(obs[val_rows], device=device)
    a_va = torch.as_tensor(actions[val_rows], device=device)
    # Only the actor's parameters: the value branch is not part of the BC objective.
    actor = [p for name, p in policy.named_parameters()
             if not name.startswith(("value_net", "mlp_extractor.value_net"))]
    optimiser = torch.optim.Adam(actor, lr=learning_rate)
    gen = torch.Generator().manual_seed(seed)
    policy.set_training_mode(True)
    judge = len(val_rows) > 0
    best_loss, _ = _score(policy, o_va if judge else o_tr, a_va if judge else a_tr)
    best_state, best_epoch, stale = copy.deepcopy(policy.state_dict()), 0, 0
    history: list[dict[str, float]] = []
    bar = tqdm(range(1, epochs + 1), desc="bc", unit="epoch", disable=not progress)
    epoch = 0
    for epoch in bar:
        total = 0.0
        for idx in torch.randperm(len(o_tr), generator=gen).split(batch_size):
            logp, _ = _log_likelihood(policy, o_tr[idx], a_tr[idx])
            loss = -logp.mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += float(loss.detach()) * len(idx)
        val_loss, val_acc = _score(policy, o_va, a_va)
        row = {"train_loss": total / len(o_tr), "val_loss": val_loss,
               "val_accuracy": val_acc}
        history.append(row)
        if log is not None:
            log(epoch, row)
        current = val_loss if judge else row["train_loss"]
        if current < best_loss - 1e-6:
            best_loss, best_epoch, stale = current, epoch, 0
            best_state = copy.deepcopy(policy.state_dict())
        else:
            stale += 1
            if stale >= patience:
                break
        bar.set_postfix(loss=f"{row['train_loss']:.3f}", val=f"{val_loss:.3f}")
    bar.close()
    policy.load_state_dict(best_state)
    policy.set_training_mode(False)
    _, train_acc = _score(policy, o_tr, a_tr)
    _, val_acc = _score(policy, o_va, a_va)
    return BCResult(policy=policy, best_epoch=best_epoch, epochs_run=epoch,
                    train_accuracy=train_acc, val_accuracy=val_acc, history=history)
