"""GRID's loss terms, each a plain function of tensors so it can be checked by hand.

All functions return the batch mean of a per-row term. Their weights and on/off switches
live in GridConfig; the trainer combines them.
"""

from __future__ import annotations

import torch


def reconstruction_loss(R_g: torch.Tensor, R_s: torch.Tensor, R_p: torch.Tensor) -> torch.Tensor:
    """Mean of (R_g + R_s - R_p)^2."""
    return ((R_g + R_s - R_p) ** 2).mean()


def emphasis_loss(R_g: torch.Tensor, R_s: torch.Tensor) -> torch.Tensor:
    """Mean of -exp(R_g) / (exp(R_g) + exp(R_s)), which pushes R_g to explain most of R_p.

    Computed as -sigmoid(R_g - R_s), the same value without overflow when the rewards are
    large (exp(20) already loses the ratio in float32).
    """
    return -torch.sigmoid(R_g - R_s).mean()


def embedding_loss(w_hat: torch.Tensor, w_p: torch.Tensor) -> torch.Tensor:
    """Mean over rows of mean_d (w_hat - w_p)^2; gradients reach both w_hat and w_p."""
    return ((w_hat - w_p) ** 2).mean()


def centring_loss(R_s_all: torch.Tensor) -> torch.Tensor:
    """Mean over rows of (mean_p R_s(s, a, w_p))^2, with R_s_all of shape (rows, agents).

    Not in the paper. Without it, any function f(s, a) can move from R_g into every R_s
    (R_g - f, R_s + f) at no cost to the reconstruction; asking the agents' specific
    rewards to average zero at each (s, a) removes that freedom, constant offsets included.
    """
    return (R_s_all.mean(dim=1) ** 2).mean()
