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


def centring_loss(R_s_all: torch.Tensor, statistic: str = "mean") -> torch.Tensor:
    """Mean over rows of (centre_p R_s(s, a, w_p))^2, with R_s_all of shape (rows, agents)
    and centre the mean or the median over agents.

    Not in the paper. Without it, any function f(s, a) can move from R_g into every R_s
    (R_g - f, R_s + f) at no cost to the reconstruction; pinning the agents' specific
    rewards at each (s, a) to centre on zero removes that freedom, constant offsets
    included. The mean puts the agents' average preference into R_g (a lane bonus
    wherever someone prefers the lane); the median does not, as long as fewer than half
    of the agents share a preference at a state (their bonus is then an outlier).
    """
    if statistic == "mean":
        centre = R_s_all.mean(dim=1)
    elif statistic == "median":
        centre = R_s_all.median(dim=1).values
    else:
        raise ValueError(f"centring statistic must be mean or median; got {statistic!r}")
    return (centre**2).mean()
