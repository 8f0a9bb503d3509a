"""What a GRID fit produces: the networks, the range map of R_g and the training record.

``fit`` returns a ``FittedGrid`` and ``load`` rebuilds one; nothing is attached to the
model from outside, so model, rescaling and checkpoint never import each other in a circle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sumo_grid.grid.model import GridModel
from sumo_grid.grid.rescaling import Rescaling


@dataclass
class FittedGrid:
    """A fitted GRID model with everything needed to use and to judge it."""

    model: GridModel
    """R_g, R_s, the embeddings and q (in eval mode)."""
    rescaling: Rescaling
    """The map of R_g onto its reward range, fitted on the training rows."""
    history: list[dict[str, Any]] = field(default_factory=list)
    """One dict of train (and held-out) losses per epoch."""
    best_epoch: int = -1
    """The epoch whose weights were kept."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Free-form, JSON-ready facts stored beside the weights (e.g. the data split)."""
