"""The demonstrations GRID learns from: rows of (agent p, state s, action a or none, R_p)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class GridDataset:
    """Rows of (p, s, a, R_p) as numpy arrays.

    ``p``: int agent index per row, in [0, n_agents). ``s``: float state features,
    (rows, state_dim) (a flattened observation or any feature vector). ``a``: int
    discrete action per row in [0, n_actions), or None for a task without actions.
    ``r``: the agent's own reward R_p(s, a) per row.
    """

    p: np.ndarray
    s: np.ndarray
    a: np.ndarray | None
    r: np.ndarray
    n_agents: int
    n_actions: int = 0

    @classmethod
    def from_arrays(
        cls,
        p: np.ndarray,
        s: np.ndarray,
        a: np.ndarray | None,
        r: np.ndarray,
        n_agents: int | None = None,
        n_actions: int | None = None,
    ) -> GridDataset:
        """Validate and convert arrays; n_agents / n_actions default to max index + 1.

        Pass them explicitly when some agent or action may be absent from the rows,
        so that the one-hot width and the embedding table match the environment.
        """
        p = np.asarray(p).astype(np.int64).reshape(-1)
        s = np.asarray(s, dtype=np.float32)
        s = s.reshape(len(s), -1) if s.ndim != 2 else s
        r = np.asarray(r, dtype=np.float32).reshape(-1)
        if not len(p) == len(s) == len(r):
            raise ValueError(f"p, s and r need one row each: got {len(p)}, {len(s)}, {len(r)}")
        if len(p) == 0:
            raise ValueError("the GRID dataset is empty")
        if not np.all(np.isfinite(s)) or not np.all(np.isfinite(r)):
            raise ValueError("states and rewards must be finite (found NaN or inf)")
        if p.min() < 0:
            raise ValueError("agent indices must be >= 0")
        n_agents = int(p.max()) + 1 if n_agents is None else int(n_agents)
        if p.max() >= n_agents:
            raise ValueError(f"agent index {p.max()} >= n_agents {n_agents}")
        if a is not None:
            a = np.asarray(a).astype(np.int64).reshape(-1)
            if len(a) != len(p):
                raise ValueError(f"a needs one row per sample: got {len(a)}, expected {len(p)}")
            n_actions = int(a.max()) + 1 if n_actions is None else int(n_actions)
            if a.min() < 0 or a.max() >= n_actions:
                raise ValueError(f"actions must lie in [0, {n_actions}); got {a.min()}..{a.max()}")
        else:
            n_actions = 0
        return cls(p=p, s=s, a=a, r=r, n_agents=n_agents, n_actions=n_actions)

    def __len__(self) -> int:
        return len(self.p)

    @property
    def state_dim(self) -> int:
        """Number of state features."""
        return int(self.s.shape[1])
