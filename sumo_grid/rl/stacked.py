"""One forward pass per decision for every learner: their networks stacked.

During collection each decision needs, for every live agent, an action, its log-probability
and V(obs) from that agent's learner. Calling each SB3 policy in turn costs one full
module call (and a torch ``Categorical`` object) per learner per decision, which in a
3-agent scenario took more time than the environments' own step. Here the learners'
weights are stacked into (learners, out, in) tensors and every row goes through one
batched matmul per layer (rows grouped by learner and padded), so the cost no longer grows
with the number of learners. Each learner keeps its own parameters and optimiser: the
stack is a read-only copy, refreshed after every update (``refresh``).

Sampling uses one uniform per row and the inverse CDF, with torch's global generator (the
one SB3 samples from, saved in ``resume.pt``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import FlattenExtractor

from sumo_grid.policies.folder import ScaledFlatten


def _mlp(seq: torch.nn.Sequential) -> tuple[list[torch.nn.Linear], list[torch.nn.Module]]:
    linears, acts = [], []
    for m in seq:
        (linears if isinstance(m, torch.nn.Linear) else acts).append(m)
    if len(acts) != len(linears):
        raise ValueError(f"expected Linear/activation pairs, got {seq}")
    return linears, acts


class StackedPolicies:
    """Read-only stacked copy of several SB3 MlpPolicies with the same architecture."""

    def __init__(self, policies: Sequence[ActorCriticPolicy]) -> None:
        self.policies = list(policies)
        first = self.policies[0]
        for p in self.policies:
            if not p.share_features_extractor:
                raise ValueError("stacking needs SB3's shared features extractor")
            if not isinstance(p.features_extractor, FlattenExtractor | ScaledFlatten):
                raise ValueError(f"cannot stack {type(p.features_extractor).__name__}")
            if [tuple(t.shape) for t in p.parameters()] != \
                    [tuple(t.shape) for t in first.parameters()] or \
                    isinstance(p.features_extractor, ScaledFlatten) != \
                    isinstance(first.features_extractor, ScaledFlatten):
                raise ValueError("stacked learners need the same architecture")
        _, self._pi_acts = _mlp(first.mlp_extractor.policy_net)
        _, self._vf_acts = _mlp(first.mlp_extractor.value_net)
        self.refresh()

    def refresh(self) -> None:
        """Copy every learner's current weights into the stack."""
        def stacked(name: str, head: str) -> list[tuple[torch.Tensor, torch.Tensor]]:
            per_policy = [[*_mlp(getattr(p.mlp_extractor, name))[0], getattr(p, head)]
                          for p in self.policies]
            return [(torch.stack([layers[i].weight.detach() for layers in per_policy]),
                     torch.stack([layers[i].bias.detach() for layers in per_policy]))
                    for i in range(len(per_policy[0]))]

        with torch.no_grad():
            self._pi = stacked("policy_net", "action_net")
            self._vf = stacked("value_net", "value_net")
            d = int(self.policies[0].observation_space.shape[-1])
            self._scale = torch.stack([
                p.features_extractor.scale.detach().clone()
                if isinstance(p.features_extractor, ScaledFlatten) else torch.ones(d)
                for p in self.policies])

    def weights(self) -> dict[str, Any]:
        """The stacked weights (tensors only, for ``resume.pt``): what ``load_weights``
        takes back, e.g. the behaviour policy of a rollout still to be learnt from."""
        return {"pi": [list(p) for p in self._pi], "vf": [list(p) for p in self._vf],
                "scale": self._scale}

    def load_weights(self, weights: dict[str, Any]) -> None:
        """Act with ``weights`` (from ``weights``) until the next ``refresh``."""
        self._pi = [tuple(p) for p in weights["pi"]]
        self._vf = [tuple(p) for p in weights["vf"]]
        self._scale = weights["scale"]

    def _groups(self, obs: torch.Tensor, learner: np.ndarray
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Rows grouped by learner into (L, B, in), and where each row went."""
        n_learners = len(self.policies)
        counts = np.bincount(learner, minlength=n_learners)
        width = int(counts.max())
        slot = np.zeros(len(learner), dtype=np.int64)
        seen = np.zeros(n_learners, dtype=np.int64)
        for r, g in enumerate(learner):
            slot[r] = seen[g]
            seen[g] += 1
        g_idx, s_idx = torch.as_tensor(learner), torch.as_tensor(slot)
        scaled = obs * self._scale[g_idx].unsqueeze(1)  # (N, V, F) * (N, 1, F)
        x = torch.zeros((n_learners, width, scaled[0].numel()))
        x[g_idx, s_idx] = scaled.flatten(1)
        return x, g_idx, s_idx

    @staticmethod
    def _run(x: torch.Tensor, layers, acts) -> torch.Tensor:
        for i, (w, b) in enumerate(layers):
            x = torch.baddbmm(b.unsqueeze(1), x, w.transpose(1, 2))
            if i < len(acts):
                x = acts[i](x)
        return x

    def logits_values(self, obs: np.ndarray, learner: np.ndarray
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        """Action logits (N, actions) and V(obs) (N,) of each row's learner."""
        with torch.no_grad():
            x, g, s = self._groups(torch.as_tensor(np.asarray(obs, dtype=np.float32)),
                                   np.asarray(learner, dtype=np.int64))
            logits = self._run(x, self._pi, self._pi_acts)[g, s]
            values = self._run(x, self._vf, self._vf_acts)[g, s, 0]
        return logits, values

    def values(self, obs: np.ndarray, learner: np.ndarray) -> np.ndarray:
        """V(obs) of each row's learner, (N,) float32."""
        with torch.no_grad():
            x, g, s = self._groups(torch.as_tensor(np.asarray(obs, dtype=np.float32)),
                                   np.asarray(learner, dtype=np.int64))
            return self._run(x, self._vf, self._vf_acts)[g, s, 0].numpy()

    def step(self, obs: np.ndarray, learner: np.ndarray, deterministic: bool = False,
             generator: torch.Generator | None = None
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(actions, values, log_probs) for every row, each from its own learner; actions
        are sampled with ``generator`` (None: torch's global one)."""
        logits, values = self.logits_values(obs, learner)
        logp = torch.log_softmax(logits, dim=-1)
        if deterministic:
            actions = logits.argmax(dim=-1)
        else:
            cdf = torch.cumsum(logp.exp(), dim=-1)
            u = torch.rand(len(logits), generator=generator) * cdf[:, -1]
            actions = torch.clamp((cdf < u.unsqueeze(1)).sum(dim=1), max=logits.shape[1] - 1)
        chosen = logp.gather(1, actions.unsqueeze(1)).squeeze(1)
        return actions.numpy(), values.numpy(), chosen.numpy()
