"""Adversarial Inverse Reinforcement Learning (Fu et al. 2018): the discriminator and its reward.

The discriminator is D(s, a, s') = exp(f) / (exp(f) + pi(a|s)) with
f(s, a, s') = g(s, a) + gamma h(s') - h(s): g is the learnt reward, h a shaping potential.
So log D - log(1 - D) = f - log pi(a|s), which is both the discriminator's logit (trained
with binary cross-entropy, expert = 1, generator = 0) and the reward the generator PPO
learns from. A transition that ends its episode has no h(s') (the potential of the
absorbing state is 0); the recordings hold no observation after an episode's last step,
so this applies to expert and generator transitions alike, terminated or truncated, and
the two are treated the same.

``absorbing=True`` handles terminations as Discriminator-Actor-Critic does (Kostrikov et
al. 2019, "Discriminator-Actor-Critic: Addressing Sample Inefficiency and Reward Bias in
Adversarial Imitation Learning"): a terminated transition (a crash; not a time limit)
leads to an absorbing state s_A, one more input of g and h (an indicator column, the
observation zeroed), which the discriminator learns like any state: every terminated
transition adds an (s_A, s_A) sample to its side's batches, with logit
r_A = g(s_A) + (gamma - 1) h(s_A) (no policy term: s_A has one action). The generator's
reward on a terminated step then carries the value of staying in s_A forever,
gamma r_A / (1 - gamma), where otherwise PPO's return after it is 0. Without it, a
negative reward per step makes ending an episode early pay (the termination bias), and a
generator learns to crash.

Written here because the ``imitation`` library cannot be installed beside gymnasium 1.x
and PettingZoo 1.27 (it pins gymnasium ~=0.29 and SB3 ~=2.2).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from torch import nn

from sumo_grid.atomic import atomic_dir
from sumo_grid.integrity import (
    DIGEST_KEY,
    ArtifactError,
    load_tensors,
    save_tensors,
    sha256_file,
)

REWARD_FORMAT = "sumo_grid.airl_reward"
REWARD_VERSION = 1


@dataclass
class Transitions:
    """(s, a, s', episode end) rows; ``next_obs`` is ignored where ``done``."""

    obs: np.ndarray
    """(rows, *obs_shape) float32."""
    actions: np.ndarray
    """(rows,) int64."""
    next_obs: np.ndarray
    """(rows, *obs_shape) float32."""
    done: np.ndarray
    """(rows,) bool: the transition ends its episode (terminated or truncated)."""
    terminated: np.ndarray | None = None
    """(rows,) bool: it ended the episode by termination (a crash), not a time limit;
    None: none did. Only a discriminator with ``absorbing`` reads it."""

    def __len__(self) -> int:
        return len(self.actions)

    def ended(self) -> np.ndarray:
        """``terminated``, all False where it is None."""
        return np.zeros(len(self), bool) if self.terminated is None else self.terminated

    def take(self, rows: np.ndarray) -> Transitions:
        """The transitions at ``rows``."""
        return Transitions(self.obs[rows], self.actions[rows], self.next_obs[rows],
                           self.done[rows],
                           None if self.terminated is None else self.terminated[rows])


def transitions_from_rows(frame: pd.DataFrame, obs_shape: tuple[int, ...]) -> Transitions:
    """Transitions of recorded rows (``sumo_grid.data.read_recordings``): s' of a row is the
    observation of the same agent's next row in the same episode."""
    keys = [k for k in ("simulator", "checkpoint", "episode") if k in frame.columns]
    frame = frame.sort_values([*keys, "agent", "t"], kind="stable").reset_index(drop=True)
    obs = np.stack([np.asarray(o, dtype=np.float32) for o in frame["obs"]]).reshape(
        (len(frame), *obs_shape))
    same = np.ones(len(frame), dtype=bool)
    for k in [*keys, "agent"]:
        col = frame[k].to_numpy()
        same[:-1] &= col[1:] == col[:-1]
    same[-1] = False
    terminated = frame["terminated"].to_numpy(bool)
    done = terminated | frame["truncated"].to_numpy(bool) | ~same
    next_obs = np.zeros_like(obs)
    next_obs[:-1][~done[:-1]] = obs[1:][~done[:-1]]
    return Transitions(obs, frame["action"].to_numpy(np.int64), next_obs, done, terminated)


def _mlp(inputs: int, hidden: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(inputs, width), nn.ReLU()]
        inputs = width
    return nn.Sequential(*layers, nn.Linear(inputs, 1))


class AirlDiscriminator(nn.Module):
    """g(s, a) (the learnt reward) and h(s) (the shaping potential), with AIRL's logit.

    ``obs_scale``: per feature column factors applied to the raw observation before both
    networks, as the policies do (``ippo.obs_scale``); None leaves it unscaled.
    """

    def __init__(self, obs_shape: tuple[int, ...], n_actions: int, gamma: float,
                 hidden: list[int], obs_scale: list[float] | None = None,
                 absorbing: bool = False) -> None:
        super().__init__()
        self.obs_shape, self.n_actions, self.gamma = tuple(obs_shape), int(n_actions), gamma
        self.hidden = [int(h) for h in hidden]
        self.absorbing = bool(absorbing)
        dim = int(np.prod(obs_shape)) + int(self.absorbing)  # + the absorbing indicator
        scale = np.ones(obs_shape[-1]) if obs_scale is None else np.asarray(obs_scale)
        self.register_buffer("scale", torch.as_tensor(scale, dtype=torch.float32))
        self.g = _mlp(dim + self.n_actions, self.hidden)
        self.h = _mlp(dim, self.hidden)

    def _flat(self, obs: torch.Tensor) -> torch.Tensor:
        flat = torch.flatten(obs * self.scale, start_dim=1)
        if self.absorbing:  # an ordinary state: indicator 0
            flat = torch.cat([flat, torch.zeros(len(flat), 1)], dim=1)
        return flat

    def absorbing_state(self) -> torch.Tensor:
        """s_A as the networks see it: the observation zeroed, the indicator 1, (1, dim)."""
        dim = int(np.prod(self.obs_shape))
        return torch.cat([torch.zeros(1, dim), torch.ones(1, 1)], dim=1)

    def reward_g(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """g(s, a), (rows,)."""
        one_hot = nn.functional.one_hot(actions.long(), self.n_actions).float()
        return self.g(torch.cat([self._flat(obs), one_hot], dim=1)).squeeze(1)

    def absorbing_logit(self) -> torch.Tensor:
        """r_A = g(s_A) + (gamma - 1) h(s_A): the logit (and reward) of staying in the
        absorbing state, a scalar (``absorbing`` only)."""
        s_a = self.absorbing_state()
        g = self.g(torch.cat([s_a, torch.zeros(1, self.n_actions)], dim=1))
        return (g + (self.gamma - 1.0) * self.h(s_a)).squeeze()

    def f(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """f(s, a, s') = g(s, a) + gamma h(s') - h(s); no h(s') where the episode ends
        (with ``absorbing``, a terminated transition's s' is s_A, and h(s_A) counts)."""
        keep = 1.0 - t["done"].float()
        next_h = keep * self.h(self._flat(t["next_obs"])).squeeze(1)
        if self.absorbing:
            next_h = next_h + t["terminated"].float() * self.h(self.absorbing_state())[0, 0]
        return (self.reward_g(t["obs"], t["actions"]) + self.gamma * next_h
                - self.h(self._flat(t["obs"])).squeeze(1))

    def logit(self, t: dict[str, torch.Tensor], log_pi: torch.Tensor) -> torch.Tensor:
        """log D - log(1 - D) = f - log pi(a|s)."""
        return self.f(t) - log_pi

    @torch.no_grad()
    def generator_reward(self, t: Transitions, log_pi: np.ndarray) -> np.ndarray:
        """The reward a generator acting with ``log_pi`` (its log pi(a|s) of each row)
        learns from: log D - log(1 - D) = f - log pi, float64 (rows,); with an absorbing
        state, a terminated step also earns the value of staying in it,
        gamma r_A / (1 - gamma)."""
        self.eval()
        out = self.logit(_tensors(t), torch.as_tensor(log_pi, dtype=torch.float32))
        if self.absorbing:
            stay = self.gamma * self.absorbing_logit() / (1.0 - self.gamma)
            out = out + torch.tensor(t.ended(), dtype=torch.float32) * stay
        return out.numpy().astype(np.float64)

    @torch.no_grad()
    def ending_reward(self) -> float:
        """The reward per step after an episode ends: r_A with an absorbing state, else 0
        (PPO's return stops). A generator gains by living on only where its steps earn
        more than this."""
        return float(self.absorbing_logit()) if self.absorbing else 0.0

    def config(self) -> dict[str, Any]:
        """What rebuilds the networks (for the saved reward's JSON)."""
        return {"obs_shape": list(self.obs_shape), "n_actions": self.n_actions,
                "gamma": self.gamma, "hidden": self.hidden,
                "obs_scale": [float(x) for x in self.scale.tolist()],
                **({"absorbing": True} if self.absorbing else {})}


def _tensors(t: Transitions, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    return {"obs": torch.as_tensor(t.obs, dtype=torch.float32, device=device),
            "actions": torch.as_tensor(t.actions, dtype=torch.int64, device=device),
            "next_obs": torch.as_tensor(t.next_obs, dtype=torch.float32, device=device),
            "done": torch.as_tensor(t.done, dtype=torch.bool, device=device),
            # a copy: a recording's column is a read-only array, which torch warns of
            "terminated": torch.tensor(t.ended(), dtype=torch.bool, device=device)}


LogPi = np.ndarray | Callable[[np.ndarray], np.ndarray]
"""log pi(a|s) of one side's transitions for ``Airl.update``: every row's, or a function
of row indices that returns those rows' (so that a large expert set is evaluated on the
rows its minibatches draw, not whole at every update)."""


class Airl:
    """The discriminator with its optimiser: ``update`` trains it, ``reward`` relabels.

    ``log_pi`` arguments are the CURRENT generator's log pi(a|s) of the given transitions
    (the expert's too): AIRL's D is defined through the policy being trained.
    """

    def __init__(self, disc: AirlDiscriminator, learning_rate: float = 3e-4,
                 batch_size: int = 256, seed: int = 0) -> None:
        self.disc, self.batch_size = disc, int(batch_size)
        self.optimiser = torch.optim.Adam(disc.parameters(), lr=learning_rate)
        self.rng = np.random.default_rng(seed)

    def update(self, expert: Transitions, expert_log_pi: LogPi,
               generator: Transitions, generator_log_pi: LogPi,
               steps: int) -> dict[str, float]:
        """``steps`` minibatch steps of binary cross-entropy, half expert, half generator
        rows per minibatch; returns the last step's loss and accuracies. The minibatches
        are the same whether a side's log pi comes as an array or as a function."""
        bce = nn.BCEWithLogitsLoss()
        half = max(1, self.batch_size // 2)
        stats: dict[str, float] = {}
        self.disc.train()
        for _ in range(int(steps)):
            le = self._side(expert, expert_log_pi, half)
            lg = self._side(generator, generator_log_pi, half)
            loss = bce(le, torch.ones_like(le)) + bce(lg, torch.zeros_like(lg))
            self.optimiser.zero_grad()
            loss.backward()
            self.optimiser.step()
            stats = {"airl/disc_loss": float(loss.detach()),
                     "airl/expert_accuracy": float((le > 0).float().mean()),
                     "airl/generator_accuracy": float((lg < 0).float().mean())}
        self.disc.eval()
        return stats

    def _side(self, t: Transitions, log_pi: LogPi, rows: int) -> torch.Tensor:
        """The logits of ``rows`` samples of one side's transitions, drawn uniformly; with
        an absorbing state, from the transitions and one (s_A, s_A) sample per
        terminated one (Discriminator-Actor-Critic's buffer)."""
        extra = int(t.ended().sum()) if self.disc.absorbing else 0
        i = self.rng.integers(len(t) + extra, size=rows)
        real = i[i < len(t)]
        lp = log_pi(real) if callable(log_pi) else log_pi[real]
        logits = self.disc.logit(_tensors(t.take(real)),
                                 torch.as_tensor(lp, dtype=torch.float32))
        if extra:
            logits = torch.cat([logits, self.disc.absorbing_logit().expand(rows - len(real))])
        return logits

    def reward(self, t: Transitions, log_pi: np.ndarray) -> np.ndarray:
        """The generator's reward (``AirlDiscriminator.generator_reward``)."""
        return self.disc.generator_reward(t, log_pi)

    @torch.no_grad()
    def learnt_reward(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """g(s, a): the reward AIRL recovers, without shaping or policy term."""
        self.disc.eval()
        return self.disc.reward_g(torch.as_tensor(obs, dtype=torch.float32),
                                  torch.as_tensor(actions)).numpy().astype(np.float64)


def save_reward(folder: str | Path, disc: AirlDiscriminator, extra: dict | None = None
                ) -> Path:
    """Write g (and h) as ``reward.safetensors`` plus ``reward.json``, atomically."""
    folder = Path(folder)
    with atomic_dir(folder) as tmp:
        tensors = {k: v.detach().cpu().contiguous() for k, v in disc.state_dict().items()}
        save_tensors(tensors, tmp / "reward.safetensors", metadata={"format": REWARD_FORMAT})
        meta = {"format": REWARD_FORMAT, "version": REWARD_VERSION, **disc.config(),
                "extra": extra or {}, DIGEST_KEY: sha256_file(tmp / "reward.safetensors")}
        (tmp / "reward.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return folder


def load_reward(folder: str | Path) -> AirlDiscriminator:
    """Rebuild a discriminator written by ``save_reward`` (nothing unpickled; the weights'
    digest and finiteness checked, failures an ``ArtifactError`` naming the file)."""
    folder = Path(folder)
    meta_path = folder / "reward.json"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{folder}: no reward.json; expected a folder written by "
                                "sumo_grid.rl.airl.save_reward")
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as err:
        raise ArtifactError(meta_path, f"not valid JSON ({err.msg})", line=err.lineno) from None
    if not isinstance(meta, dict) or meta.get("format") != REWARD_FORMAT \
            or meta.get("version") != REWARD_VERSION:
        raise ArtifactError(meta_path, f"not an AIRL reward of version {REWARD_VERSION}")
    weights = folder / "reward.safetensors"
    tensors = load_tensors(weights, meta.get(DIGEST_KEY), meta_path)
    try:
        disc = AirlDiscriminator(tuple(meta["obs_shape"]), meta["n_actions"], meta["gamma"],
                                 meta["hidden"], meta["obs_scale"],
                                 bool(meta.get("absorbing", False)))
        disc.load_state_dict(tensors, strict=True)
    except (KeyError, RuntimeError, TypeError, ValueError) as err:
        raise ArtifactError(weights, "the weights do not fit reward.json: "
                                     f"{' '.join(str(err).split())}") from None
    return disc.eval()
