"""The GRID networks: general reward R_g, specific reward R_s, embeddings w_p and q."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from sumo_grid.grid.config import GridConfig, MLPConfig

_ACTIVATIONS: dict[str, type[nn.Module]] = {"relu": nn.ReLU, "tanh": nn.Tanh, "silu": nn.SiLU}


def mlp(n_in: int, n_out: int, spec: MLPConfig, activation: str) -> nn.Sequential:
    """A plain MLP: ``spec.depth`` hidden layers of width ``spec.hidden``, linear output."""
    if activation not in _ACTIVATIONS:
        raise ValueError(f"activation {activation!r} is not one of {sorted(_ACTIVATIONS)}")
    layers: list[nn.Module] = []
    width = n_in
    for _ in range(spec.depth):
        layers += [nn.Linear(width, spec.hidden), _ACTIVATIONS[activation]()]
        width = spec.hidden
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


@dataclass
class GridOutputs:
    """What one forward pass produces, all of shape (rows,) or (rows, d)."""

    R_g: torch.Tensor
    R_s: torch.Tensor
    w_hat: torch.Tensor
    w_p: torch.Tensor


class GridModel(nn.Module):
    """R_g(s, a), R_s(s, a, w_p), the embeddings w_p and the embedding network q.

    Inputs are a float state matrix (rows, state_dim), an integer action vector (rows,)
    or None when the task has no actions (n_actions = 0), and an integer agent vector.
    Actions enter every network one-hot encoded. Outputs are in *training units*: when
    the targets were standardised, ``target_mean`` and ``target_std`` map them back
    (see ``to_reward_units``).
    """

    def __init__(self, config: GridConfig, state_dim: int, n_agents: int, n_actions: int = 0):
        super().__init__()
        self.config = config
        self.state_dim = int(state_dim)
        self.n_agents = int(n_agents)
        self.n_actions = int(n_actions)
        d = config.embedding_dim
        cols = config.specific_state_columns
        self.specific_columns: list[int] | None = None if cols is None else list(cols)
        if cols is not None and any(c < 0 or c >= state_dim for c in cols):
            raise ValueError(f"specific_state_columns {cols} out of range for {state_dim} features")
        spec_state = self.state_dim if cols is None else len(cols)
        act = config.activation
        self.general = mlp(self.state_dim + self.n_actions, 1, config.general, act)
        self.specific = mlp(spec_state + self.n_actions + d, 1, config.specific, act)
        self.embedding_net = mlp(self.state_dim + self.n_actions + 1, d, config.embedding_net, act)
        # w_p ~ N(0, I), then trained like any other weight.
        self.embeddings = nn.Parameter(torch.randn(self.n_agents, d))
        # Target standardisation (identity unless normalise_targets) travels with the weights.
        self.register_buffer("target_mean", torch.zeros(()))
        self.register_buffer("target_std", torch.ones(()))

    # --- inputs ---------------------------------------------------------------------
    def _with_action(self, s: torch.Tensor, a: torch.Tensor | None) -> torch.Tensor:
        if self.n_actions == 0:
            return s
        if a is None:
            raise ValueError(f"this GRID model takes actions ({self.n_actions} of them); got None")
        onehot = torch.nn.functional.one_hot(a.long(), self.n_actions).to(s.dtype)
        return torch.cat([s, onehot], dim=1)

    def _specific_state(self, s: torch.Tensor) -> torch.Tensor:
        return s if self.specific_columns is None else s[:, self.specific_columns]

    # --- the networks ---------------------------------------------------------------
    def general_reward(self, s: torch.Tensor, a: torch.Tensor | None = None) -> torch.Tensor:
        """R_g(s, a) in training units, shape (rows,)."""
        return self.general(self._with_action(s, a)).squeeze(-1)

    def specific_reward(
        self, s: torch.Tensor, a: torch.Tensor | None, w: torch.Tensor
    ) -> torch.Tensor:
        """R_s(s, a, w) for embeddings w of shape (rows, d), in training units."""
        x = torch.cat([self._with_action(self._specific_state(s), a), w], dim=1)
        return self.specific(x).squeeze(-1)

    def specific_reward_all_agents(self, s: torch.Tensor, a: torch.Tensor | None) -> torch.Tensor:
        """R_s(s, a, w_q) for every agent q at every row, shape (rows, n_agents)."""
        rows, P = s.shape[0], self.n_agents
        s_rep = s.repeat_interleave(P, dim=0)
        a_rep = None if a is None else a.repeat_interleave(P, dim=0)
        w_rep = self.embeddings.repeat(rows, 1)
        return self.specific_reward(s_rep, a_rep, w_rep).view(rows, P)

    def forward(self, s: torch.Tensor, a: torch.Tensor | None, p: torch.Tensor) -> GridOutputs:
        """All outputs for rows of (s, a, agent index p)."""
        w_p = self.embeddings[p]
        R_g = self.general_reward(s, a)
        R_s = self.specific_reward(s, a, w_p)
        # q sees the model's own reconstruction R_hat = R_g + R_s, not the target.
        q_in = torch.cat([self._with_action(s, a), (R_g + R_s).unsqueeze(1)], dim=1)
        return GridOutputs(R_g=R_g, R_s=R_s, w_hat=self.embedding_net(q_in), w_p=w_p)

    @torch.no_grad()
    def decompose(
        self, s: np.ndarray, a: np.ndarray | None, p: np.ndarray
    ) -> dict[str, np.ndarray]:
        """R_g, R_s and their sum, in the units of R_p, for rows of (s, a, p) as numpy.

        For diagnostics against a known split (e.g. the environment's reward components).
        """
        dev = self.target_mean.device
        s_t = torch.as_tensor(np.asarray(s, np.float32).reshape(len(p), -1), device=dev)
        a_t = None if a is None else torch.as_tensor(np.asarray(a, np.int64), device=dev)
        p_t = torch.as_tensor(np.asarray(p, np.int64), device=dev)
        out = self(s_t, a_t, p_t)
        R_g, R_s = self.to_reward_units(out.R_g, out.R_s)
        R_g, R_s = R_g.cpu().numpy(), R_s.cpu().numpy()
        return {"general": R_g, "specific": R_s, "total": R_g + R_s}

    # --- units ------------------------------------------------------------------------
    def to_reward_units(
        self, R_g: torch.Tensor, R_s: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Map training-unit outputs back to the units of R_p (the mean goes to R_g)."""
        return R_g * self.target_std + self.target_mean, R_s * self.target_std
