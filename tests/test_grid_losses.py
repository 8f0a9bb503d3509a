"""GRID's loss terms against values worked out by hand on tiny tensors."""

import math

import pytest
import torch

from sumo_grid.grid import GridModel, load_preset
from sumo_grid.grid.losses import (
    centring_loss,
    embedding_loss,
    emphasis_loss,
    reconstruction_loss,
)


def test_reconstruction_by_hand():
    R_g = torch.tensor([1.0, 0.0])
    R_s = torch.tensor([0.5, -1.0])
    R_p = torch.tensor([2.0, 1.0])
    # residuals -0.5 and -2.0 -> (0.25 + 4) / 2
    assert torch.isclose(reconstruction_loss(R_g, R_s, R_p), torch.tensor(2.125))


def test_emphasis_by_hand_and_stable():
    R_g = torch.tensor([0.0, math.log(3.0)])
    R_s = torch.tensor([0.0, 0.0])
    # -e^g / (e^g + e^s): -1/2 and -3/4 -> mean -0.625
    assert torch.isclose(emphasis_loss(R_g, R_s), torch.tensor(-0.625))
    # Large rewards would overflow exp() in float32; the stable form stays exact.
    big = emphasis_loss(torch.tensor([200.0]), torch.tensor([-200.0]))
    assert torch.isfinite(big) and torch.isclose(big, torch.tensor(-1.0))
    small = emphasis_loss(torch.tensor([-200.0]), torch.tensor([200.0]))
    assert torch.isclose(small, torch.tensor(0.0))


def test_embedding_by_hand():
    w_hat = torch.tensor([[1.0, 2.0], [0.0, 0.0]])
    w_p = torch.tensor([[0.0, 0.0], [1.0, -1.0]])
    # per row mean_d: (1 + 4) / 2 = 2.5 and (1 + 1) / 2 = 1 -> mean 1.75
    assert torch.isclose(embedding_loss(w_hat, w_p), torch.tensor(1.75))


def test_centring_by_hand():
    R_s_all = torch.tensor([[1.0, -1.0, 3.0], [0.0, 0.0, 0.0]])
    # agent means 1 and 0 -> (1 + 0) / 2
    assert torch.isclose(centring_loss(R_s_all), torch.tensor(0.5))


def test_embedding_loss_moves_w_p():
    cfg = load_preset("synthetic", ["general.hidden=8", "general.depth=1"])
    torch.manual_seed(0)
    model = GridModel(cfg, state_dim=3, n_agents=2, n_actions=0)
    s = torch.randn(5, 3)
    p = torch.tensor([0, 1, 0, 1, 1])
    out = model(s, None, p)
    embedding_loss(out.w_hat, out.w_p).backward()
    assert model.embeddings.grad is not None
    assert model.embeddings.grad.abs().sum() > 0
    before = model.embeddings.detach().clone()
    torch.optim.SGD([model.embeddings], lr=0.1).step()
    assert not torch.equal(before, model.embeddings.detach())


def test_median_centring_by_hand():
    # Rows of three agents' R_s: the median is 0 where only one agent has a bonus.
    R_s_all = torch.tensor([[0.5, 0.0, 0.0], [0.0, 0.0, 0.5], [1.0, 2.0, 4.0]])
    # medians 0, 0, 2 -> mean of squares 4/3; the mean centre would penalise rows 1-2 too.
    assert torch.isclose(centring_loss(R_s_all, "median"), torch.tensor(4.0 / 3.0))
    assert centring_loss(R_s_all[:2], "median") == 0
    assert centring_loss(R_s_all[:2], "mean") > 0
    with pytest.raises(ValueError, match="mean or median"):
        centring_loss(R_s_all, "mode")
