"""Learned policies on disk: one folder format for every policy of the study.

A policy folder holds two files and nothing that is unpickled on load:

    policy.safetensors   the SB3 ``ActorCriticPolicy``'s state_dict (safetensors)
    policy.json          what rebuilds the network around those weights: format and
                         version, ``net_arch``, ``activation``, ``obs_scale``, the
                         observation space (shape, low, high), the number of actions,
                         the scenario (name, version), ``trained_in`` (sumo|highway),
                         ``trainer`` (ippo, generalist, bc, airl, finetune, ...),
                         ``extra`` (the trainer's own notes) and ``weights_sha256``
                         (the sha256 of policy.safetensors, checked at load)

``load_policy(folder)`` refuses a folder whose weights changed since they were saved
(their sha256 differs from ``policy.json``'s), whose weights are not finite, or whose files
do not parse, with ``sumo_grid.integrity.ArtifactError`` naming the file and the remedy;
a folder saved before digests existed loads with an ``ArtifactWarning``. It returns a
``NeuralPolicy``, which follows the Policy protocol of ``sumo_grid.rollout``
(``act(obs, *, deterministic, rng)``) and adds ``log_prob``,
``probs``, ``value``, ``meta`` and ``sb3_policy`` (a trainable copy, for warm starts and
KL priors). ``sumo_grid.rl.sb3_adapter.export_sb3_zip`` writes the same policy as a ``.zip`` that
SB3's ``PPO.load`` reads, for users of plain SB3 (loading a ``.zip`` unpickles part of it,
which is why the study itself never reads one).

Sampling (``deterministic=False``) takes exactly one ``rng.random()`` draw per row and
inverts the cumulative action probabilities, as the built-in random policy does, so that
every policy consumes an episode's generator alike.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor

from sumo_grid.atomic import atomic_dir, write_json_atomic
from sumo_grid.integrity import (
    DIGEST_KEY,
    ArtifactError,
    load_tensors,
    save_tensors,
    sha256_file,
)

FORMAT = "sumo_grid.policy"
VERSION = 1
WEIGHTS, META = "policy.safetensors", "policy.json"
_ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}


class ScaledFlatten(BaseFeaturesExtractor):
    """Flattens the observation after multiplying each feature column (the last axis) by
    a fixed factor: the policy sees rescaled inputs, the environment's observation stays
    as it is. The factors are a buffer, not parameters: nothing trains them."""

    def __init__(self, observation_space: spaces.Box, scale: list[float]) -> None:
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        factors = torch.as_tensor(np.asarray(scale, dtype=np.float32))
        if factors.shape != observation_space.shape[-1:]:
            raise ValueError(f"obs_scale has {factors.numel()} factors; the observation has "
                             f"{observation_space.shape[-1]} feature columns")
        self.register_buffer("scale", factors)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.flatten(observations * self.scale, start_dim=1)


def policy_kwargs(net_arch: Sequence[int], obs_scale: Sequence[float] | None = None,
                  activation: str = "tanh") -> dict[str, Any]:
    """SB3 ``MlpPolicy`` keyword arguments: hidden layers (shared by the policy and value
    networks, as SB3's default), activation, and the scaling extractor when ``obs_scale``
    is set."""
    if activation not in _ACTIVATIONS:
        raise ValueError(f"unknown activation {activation!r}; known: {', '.join(_ACTIVATIONS)}")
    kwargs: dict[str, Any] = {"net_arch": [int(h) for h in net_arch],
                              "activation_fn": _ACTIVATIONS[activation]}
    if obs_scale is not None:
        kwargs |= {"features_extractor_class": ScaledFlatten,
                   "features_extractor_kwargs": {"scale": [float(x) for x in obs_scale]}}
    return kwargs


def architecture(policy: ActorCriticPolicy) -> dict[str, Any]:
    """``net_arch``, ``activation`` and ``obs_scale`` of an SB3 MlpPolicy built by
    ``policy_kwargs`` (other layouts are refused: the folder could not rebuild them)."""
    arch = policy.net_arch
    if not (isinstance(arch, list) and all(isinstance(h, int) for h in arch)):
        raise ValueError(f"only a shared list net_arch is supported, got {arch!r}")
    names = {cls: name for name, cls in _ACTIVATIONS.items()}
    if policy.activation_fn not in names:
        raise ValueError(f"unsupported activation {policy.activation_fn!r}")
    extractor = policy.features_extractor
    if isinstance(extractor, ScaledFlatten):
        scale: list[float] | None = [float(x) for x in extractor.scale.tolist()]
    elif isinstance(extractor, FlattenExtractor):
        scale = None
    else:
        raise ValueError(f"unsupported features extractor {type(extractor).__name__}")
    return {"net_arch": list(arch), "activation": names[policy.activation_fn],
            "obs_scale": scale}


class _NoOptimizer:
    """The optimiser of a frozen policy: it holds nothing and never steps. A
    ``NeuralPolicy`` is never trained, and torch's own optimisers import ``torch._dynamo``
    when they are built (about 2 CPU-seconds per process, measured on torch 2.13), which
    every evaluation worker would otherwise pay to load a policy."""

    def __init__(self, params: Any, **_: Any) -> None:
        pass


def build_sb3_policy(meta: dict[str, Any], learning_rate: float = 3e-4, *,
                     trainable: bool = True) -> ActorCriticPolicy:
    """A fresh SB3 policy with the architecture and spaces that ``meta`` describes; with
    ``trainable=False`` it gets no optimiser (for inference only)."""
    ob = meta["observation"]
    obs_space = spaces.Box(np.asarray(ob["low"], dtype=np.float32),
                           np.asarray(ob["high"], dtype=np.float32),
                           shape=tuple(ob["shape"]), dtype=np.float32)
    kwargs = policy_kwargs(meta["net_arch"], meta.get("obs_scale"),
                           meta.get("activation", "tanh"))
    if not trainable:
        kwargs["optimizer_class"] = _NoOptimizer
    policy = ActorCriticPolicy(obs_space, spaces.Discrete(int(meta["actions"])),
                               lambda _: float(learning_rate), **kwargs)
    return policy.to("cpu")


def save_policy(folder: str | Path, sb3_policy: ActorCriticPolicy, *, scenario: Any,
                trained_in: str, trainer: str, extra: dict[str, Any] | None = None) -> Path:
    """Write ``sb3_policy`` as a policy folder (atomically: a reader sees the whole folder
    or none); returns the folder. ``scenario`` is the ``Scenario`` it was trained on."""
    space = sb3_policy.observation_space
    meta = {"format": FORMAT, "version": VERSION, **architecture(sb3_policy),
            "observation": {"shape": list(space.shape), "low": space.low.tolist(),
                            "high": space.high.tolist()},
            "actions": int(sb3_policy.action_space.n),
            "scenario": {"name": scenario.name, "version": int(scenario.version)},
            "trained_in": str(trained_in), "trainer": str(trainer), "extra": extra or {}}
    # SB3 shares one features extractor under three names; safetensors refuses tensors
    # that share memory, so each entry gets its own copy.
    weights = {k: v.detach().cpu().clone().contiguous()
               for k, v in sb3_policy.state_dict().items()}
    folder = Path(folder)
    with atomic_dir(folder) as tmp:
        save_tensors(weights, tmp / WEIGHTS, metadata={"format": FORMAT})
        write_json_atomic(tmp / META, meta | {DIGEST_KEY: sha256_file(tmp / WEIGHTS)})
    return folder


def read_meta(folder: str | Path) -> dict[str, Any]:
    """``policy.json`` of a policy folder, checked; a clear error names what is wrong."""
    folder = Path(folder)
    path = folder / META
    if not path.is_file():
        raise FileNotFoundError(f"{folder} is not a policy folder: {META} is missing "
                                f"(policies are written by sumo_grid.policies.folder.save_policy)")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ArtifactError(path, f"not valid JSON ({err.msg})", line=err.lineno) from None
    except (OSError, UnicodeDecodeError) as err:
        raise ArtifactError(path, f"cannot be read ({err})") from None
    if not isinstance(meta, dict):
        raise ArtifactError(path, "not a JSON object")
    if meta.get("format") != FORMAT or not isinstance(meta.get("version"), int) \
            or meta["version"] > VERSION:
        raise ArtifactError(path, f"format {meta.get('format')!r} version "
                                  f"{meta.get('version')!r} is not a {FORMAT} policy of "
                                  f"version <= {VERSION}",
                            "re-save it with this sumo_grid")
    missing = [k for k in ("net_arch", "observation", "actions") if k not in meta]
    if missing:
        raise ArtifactError(path, f"missing keys {missing}")
    return meta


class NeuralPolicy:
    """A learned actor-critic policy, frozen, acting on batches of raw observations."""

    def __init__(self, module: ActorCriticPolicy, meta: dict[str, Any]) -> None:
        self.module = module.to("cpu")
        self.module.set_training_mode(False)
        for p in self.module.parameters():
            p.requires_grad_(False)
        self.meta = meta

    def _logits(self, obs: np.ndarray) -> torch.Tensor:
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        if x.ndim == len(self.module.observation_space.shape):  # one observation
            x = x.unsqueeze(0)
        with torch.no_grad():
            features = self.module.extract_features(x, self.module.pi_features_extractor)
            return self.module.action_net(self.module.mlp_extractor.forward_actor(features))

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """Action probabilities, (N, actions) float64."""
        return torch.softmax(self._logits(obs), dim=-1).double().numpy()

    def log_prob(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log pi(action | obs) of each row, (N,) float64."""
        logp = torch.log_softmax(self._logits(obs), dim=-1).double().numpy()
        idx = np.asarray(actions, dtype=np.int64).reshape(-1)
        return logp[np.arange(len(idx)), idx]

    def value(self, obs: np.ndarray) -> np.ndarray:
        """The critic's V(obs), (N,) float64."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        with torch.no_grad():
            return self.module.predict_values(x).double().numpy().reshape(-1)

    def act(self, obs: np.ndarray, *, deterministic: bool = True,
            rng: np.random.Generator | Sequence[np.random.Generator] | None = None
            ) -> np.ndarray:
        """Actions (N,) int64: the most likely, or sampled with one ``rng.random()`` per
        row (``rng``: one Generator for the batch, or one per row; None: a fresh,
        unseeded generator, so not reproducible)."""
        probs = self.probs(obs)
        if deterministic:
            return probs.argmax(axis=1).astype(np.int64)
        return sample_inverse_cdf(probs, rng)

    def sb3_policy(self, learning_rate: float = 3e-4) -> ActorCriticPolicy:
        """A trainable SB3 policy (own optimiser at ``learning_rate``) with these weights."""
        policy = build_sb3_policy(self.meta, learning_rate)
        policy.load_state_dict(self.module.state_dict())
        return policy

    def __repr__(self) -> str:
        return (f"NeuralPolicy(trainer={self.meta.get('trainer')!r}, "
                f"trained_in={self.meta.get('trained_in')!r}, "
                f"net_arch={self.meta.get('net_arch')})")


def sample_inverse_cdf(probs: np.ndarray,
                       rng: np.random.Generator | Sequence[np.random.Generator] | None
                       ) -> np.ndarray:
    """One uniform draw per row, inverted through the row's cumulative probabilities (the
    Policy protocol's one sampling rule, ``sumo_grid.policies.protocol.sample_actions``)."""
    from sumo_grid.policies.protocol import sample_actions

    return sample_actions(probs, deterministic=False, rng=rng)


def load_policy(path: str | Path) -> NeuralPolicy:
    """The policy saved in folder ``path`` (weights read with safetensors: nothing is
    unpickled), its weights checked against their digest and for finite values."""
    folder = Path(path)
    meta = read_meta(folder)
    weights = load_tensors(folder / WEIGHTS, meta.get(DIGEST_KEY), folder / META)
    try:
        policy = build_sb3_policy(meta, trainable=False)
        policy.load_state_dict(weights)
    except (RuntimeError, KeyError, TypeError, ValueError) as err:
        raise ArtifactError(folder / WEIGHTS, f"the weights do not fit the architecture "
                                              f"in {META}: {' '.join(str(err).split())}"
                            ) from None
    return NeuralPolicy(policy, meta)
