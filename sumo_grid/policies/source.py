"""A policy named on a command line, behind the ``Policy`` protocol: a policy folder
(``load_policy``), a stable-baselines3 ``.zip`` (PPO, A2C or DQN, trained for instance on
``gymnasium.make("sumo_grid/4lane-v0")``) or ``module:function``, a function returning one
action per observation of a batch.

An SB3 ``.zip`` is read without unpickling anything: the algorithm, the spaces and the
network's layout come from the JSON it keeps in ``data`` (the readable fields SB3 writes
beside each pickled one), the weights from ``policy.pth`` with ``torch.load(...,
weights_only=True)``, into a policy built here from the scenario's own spaces. A file that
is not what is needed (missing, another algorithm, another observation shape, a callable
that answers in the wrong shape) raises ``PolicySourceError`` naming it and the fix.
"""

from __future__ import annotations

import importlib
import io
import json
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from sumo_grid.policies.builtin import SB3Policy
from sumo_grid.policies.protocol import Rng, sample_actions

ALGORITHMS = ("PPO", "A2C", "DQN")
"""The SB3 algorithms whose ``.zip`` a ``PolicySource`` reads (discrete actions)."""


class PolicySourceError(ValueError):
    """A policy on the command line that cannot drive the scenario; the message names it
    and the fix."""


class DqnZip:
    """A DQN policy read from an SB3 ``.zip``: greedy in Q, or epsilon-greedy with its final
    exploration rate (one draw per row: the protocol's sampling rule on the epsilon-greedy
    probabilities)."""

    def __init__(self, policy: Any, epsilon: float) -> None:
        self.policy, self.epsilon = policy, float(epsilon)

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """Epsilon-greedy action probabilities (N, n_actions)."""
        import torch

        with torch.no_grad():
            q = self.policy.q_net(torch.as_tensor(np.asarray(obs, np.float32))).numpy()
        n = q.shape[1]
        probs = np.full(q.shape, self.epsilon / n)
        probs[np.arange(len(q)), q.argmax(axis=1)] += 1.0 - self.epsilon
        return probs

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """(N,) actions."""
        return sample_actions(self.probs(obs), deterministic=deterministic, rng=rng)


class CallablePolicy:
    """``module:function`` as a policy: ``function(obs)`` gets the (N, vehicles, features)
    batch and returns N actions; it has no mode of its own (greedy and sampled alike)."""

    def __init__(self, name: str, function: Callable[[np.ndarray], Any], n_actions: int
                 ) -> None:
        self.name, self.function, self.n_actions = name, function, int(n_actions)

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """The function's actions, checked: N integers in 0..n_actions-1."""
        try:
            out = np.asarray(self.function(obs))
        except Exception as err:  # the user's code: say whose it is
            raise PolicySourceError(f"{self.name} raised {type(err).__name__}: {err}. Fix: "
                                    "make it return one action per observation row") from err
        n = len(obs)
        numeric = out.dtype.kind in "iuf"
        integral = numeric and bool(np.all(out == np.round(out))) if out.size else numeric
        in_range = not out.size or (numeric and out.min() >= 0 and out.max() < self.n_actions)
        if out.shape != (n,) or not integral or not in_range:
            shown = out.shape if out.ndim else "a scalar"
            raise PolicySourceError(
                f"{self.name} returned {shown} of dtype {out.dtype} for {n} observations; it "
                f"must return {n} integer actions in 0..{self.n_actions - 1}. Fix: return "
                "an array of shape (N,), one meta-action per row of the (N, vehicles, "
                "features) batch")
        return out.astype(np.int64)


def load_sb3_zip(path: Path, obs_space: spaces.Box, act_space: spaces.Discrete
                 ) -> SB3Policy | DqnZip:
    """The policy in an SB3 ``.zip``, rebuilt on the scenario's spaces (nothing unpickled)."""
    import torch

    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
            weights = torch.load(io.BytesIO(archive.read("policy.pth")), map_location="cpu",
                                 weights_only=True)
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, RuntimeError) as err:
        raise PolicySourceError(f"{path} is not a stable-baselines3 model file ({err}). Fix: "
                                "pass the .zip that model.save() wrote") from None
    algorithm = _algorithm(data)
    if algorithm is None:
        module = (data.get("policy_class") or {}).get("__module__", "an unknown policy")
        raise PolicySourceError(
            f"{path} holds a {module} policy; sumo-grid evaluate reads {', '.join(ALGORITHMS)}"
            " models (the scenario's actions are Discrete(5) meta-actions). Fix: train one of"
            " those on the Gymnasium id, e.g. PPO('MlpPolicy', gymnasium.make("
            "'sumo_grid/4lane-v0'))")
    shape = tuple((data.get("observation_space") or {}).get("_shape") or ())
    n = str((data.get("action_space") or {}).get("n", ""))
    if shape != obs_space.shape or n != str(act_space.n):
        raise PolicySourceError(
            f"{path} was trained on observations of shape {shape} and {n or 'non-discrete'} "
            f"actions; the scenario observes {obs_space.shape} and has {act_space.n} actions."
            " Fix: evaluate it on the scenario it was trained on, or train it on this "
            "scenario's Gymnasium id")
    kwargs = _policy_kwargs(path, data.get("policy_kwargs") or {})
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.dqn.policies import DQNPolicy

    cls = DQNPolicy if algorithm == "DQN" else ActorCriticPolicy
    policy = cls(obs_space, act_space, lambda _: 0.0, **kwargs)
    try:
        policy.load_state_dict(weights)
    except (RuntimeError, KeyError) as err:
        raise PolicySourceError(f"{path}: its weights do not fit an MLP {algorithm} policy "
                                f"({' '.join(str(err).split())[:200]}). Fix: save a model "
                                "with SB3's MlpPolicy") from None
    policy.set_training_mode(False)
    if algorithm == "DQN":
        return DqnZip(policy, float(data.get("exploration_final_eps", 0.05)))
    return SB3Policy(policy)  # PPO and A2C: an actor-critic, like a live SB3 policy


def _algorithm(data: dict[str, Any]) -> str | None:
    """PPO, A2C or DQN from the readable fields of an SB3 ``data`` JSON (None: other)."""
    module = (data.get("policy_class") or {}).get("__module__")
    if module == "stable_baselines3.dqn.policies":
        return "DQN"
    if module == "stable_baselines3.common.policies" and "gae_lambda" in data:
        return "PPO" if "clip_range" in data else "A2C"
    return None


def _policy_kwargs(path: Path, saved: dict[str, Any]) -> dict[str, Any]:
    """The network layout of a saved model: its ``net_arch`` and activation (read from the
    readable fields; a custom features extractor cannot be rebuilt without its code)."""
    import torch

    kwargs: dict[str, Any] = {}
    if "net_arch" in saved:
        kwargs["net_arch"] = saved["net_arch"]
    activation = saved.get("activation_fn")
    if activation is not None:
        name = re.search(r"torch\.nn\.modules\.activation\.(\w+)'", str(activation))
        if name is None or not hasattr(torch.nn, name.group(1)):
            raise PolicySourceError(f"{path}: activation {activation} is not one of torch.nn's."
                                    " Fix: train with a torch.nn activation")
        kwargs["activation_fn"] = getattr(torch.nn, name.group(1))
    if "features_extractor_class" in saved:
        raise PolicySourceError(f"{path}: a custom features extractor cannot be rebuilt "
                                "without unpickling its code. Fix: train with SB3's default "
                                "(FlattenExtractor)")
    return kwargs


def load_callable(text: str, obs_space: spaces.Box, act_space: spaces.Discrete
                  ) -> CallablePolicy:
    """``module:function`` imported and checked on a probe batch of two observations."""
    module_name, _, attr = text.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise PolicySourceError(f"{text}: cannot import {module_name!r} ({err}). Fix: put "
                                "the module on PYTHONPATH or run from its folder") from None
    function = getattr(module, attr, None)
    if not callable(function):
        raise PolicySourceError(f"{text}: {module_name} has no function {attr!r}. Fix: name "
                                "a function of the module, module:function")
    policy = CallablePolicy(text, function, act_space.n)
    probe = np.zeros((2, *obs_space.shape), dtype=np.float32)
    policy.act(probe)  # a wrong answer fails here, before any simulation
    return policy


def load_source(text: str, obs_space: spaces.Box, act_space: spaces.Discrete) -> Any:
    """The policy ``text`` names: a policy folder, an SB3 ``.zip`` or ``module:function``."""
    path = Path(text)
    if path.suffix == ".zip" or path.is_file():
        if not path.is_file():
            raise PolicySourceError(f"{text}: no such file. Fix: give the path of the .zip "
                                    "that model.save() wrote")
        if path.suffix != ".zip":
            raise PolicySourceError(f"{text}: not a policy: give a policy folder, an SB3 "
                                    ".zip or module:function")
        return load_sb3_zip(path, obs_space, act_space)
    if path.is_dir():
        from sumo_grid.policies.folder import load_policy, read_meta

        meta = read_meta(path)
        shape = tuple(meta["observation"]["shape"])
        if shape != obs_space.shape or int(meta["actions"]) != act_space.n:
            raise PolicySourceError(
                f"{text}: a policy of observations {shape} and {meta['actions']} actions; the "
                f"scenario observes {obs_space.shape} with {act_space.n} actions. Fix: "
                "evaluate it on the scenario it was trained on")
        return load_policy(path)
    if re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_]\w*", text):
        return load_callable(text, obs_space, act_space)
    raise PolicySourceError(f"{text}: no such policy folder or file, and not module:function."
                            " Fix: give a folder with policy.json, an SB3 .zip or "
                            "module:function")


__all__ = ["ALGORITHMS", "CallablePolicy", "DqnZip", "PolicySourceError",
           "load_callable", "load_sb3_zip", "load_source"]
