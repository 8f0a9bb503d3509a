"""What a simulator reports of one controlled vehicle after a decision period
(``AgentState``): the environment computes observation, reward and infos from it, and
the renderer draws it. Its own module so that both read it and neither imports the
other for it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class AgentState:
    """One controlled vehicle after a decision period, in the common frame."""

    status: str
    """``alive``, ``crashed`` or ``left`` (drove off the network)."""
    ego: np.ndarray = field(default_factory=lambda: np.zeros(4))
    """(x, y, vx, vy) of the vehicle's centre."""
    others: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    """(n, 4) rows of (x, y, vx, vy) around the ego: at least the vehicles within perception."""
    lane: int = -1
    speed: float = 0.0
    forward_speed: float = 0.0
    route: str = ""
    """The branch taken at the network's split (its edge); "" before it, or without one."""
    lane_range: tuple[int, int] | None = None
    """(first, end) scenario lanes of the edge the vehicle is on; None: all of them."""
