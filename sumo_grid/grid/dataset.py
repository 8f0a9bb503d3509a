"""The demonstrations GRID learns from: rows of (agent p, state s, action a or none, R_p).

``GridDataset.from_recordings`` is the one way from the recorded Parquet shards (see
``sumo_grid.data``) to GRID; ``from_arrays`` builds a dataset from anything else.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from sumo_grid.data import read_recordings
from sumo_grid.envs.common import REWARD_COMPONENTS, Action

#: Recording columns kept beside the arrays, for the split and the diagnostics.
ROW_COLUMNS = ("simulator", "scenario", "checkpoint", "episode", "t", "agent", "p",
               "general_reward", "specific_reward",
               *(f"rc_{k}" for k in REWARD_COMPONENTS), "lane", "preferred_lane",
               "preferred_route", "route", "speed", "crashed", "terminated", "truncated")


@dataclass
class GridDataset:
    """Rows of (p, s, a, R_p) as numpy arrays.

    ``p``: int agent index per row, in [0, n_agents). ``s``: float state features,
    (rows, state_dim) (a flattened observation or any feature vector). ``a``: int
    discrete action per row in [0, n_actions), or None for a task without actions.
    ``r``: the agent's own reward R_p(s, a) per row. ``groups``: optional int per row
    naming the episode it belongs to; held-out splits never cut a group. ``rows``:
    optional per-row table of the recording's other columns (ground truth, lane, speed,
    crashes), used only to judge a fit, never to train it. ``agents``: agent names by p.
    """

    p: np.ndarray
    s: np.ndarray
    a: np.ndarray | None
    r: np.ndarray
    n_agents: int
    n_actions: int = 0
    groups: np.ndarray | None = None
    rows: pd.DataFrame | None = None
    agents: tuple[str, ...] = ()

    @classmethod
    def from_recordings(
        cls,
        root: str | Path,
        checkpoints: list[int] | None = None,
        simulators: list[str] | None = None,
    ) -> GridDataset:
        """Rows of a recording folder (``DIR/record`` or its ``shards/``).

        States are the recorded observations, flattened; actions the recorded
        meta-actions; R_p the recorded ``reward``. Groups are episodes, keyed by
        (simulator, checkpoint, episode). Optionally only some checkpoints/simulators.
        """
        frame = read_recordings(root, checkpoints=checkpoints, simulators=simulators)
        if frame.empty:
            raise ValueError(f"{root}: no recorded rows (checkpoints={checkpoints}, "
                             f"simulators={simulators})")
        s = np.stack([np.asarray(o, dtype=np.float32) for o in frame["obs"]])
        names = frame.drop_duplicates("p").sort_values("p")
        agents = tuple(str(a) for a in names["agent"])
        if list(names["p"]) != list(range(len(agents))):
            raise ValueError(f"{root}: agent indices p are {list(names['p'])}, expected "
                             f"0..{len(agents) - 1} (one name each)")
        groups = frame.groupby(["simulator", "checkpoint", "episode"], sort=True).ngroup()
        rows = frame[[c for c in ROW_COLUMNS if c in frame.columns]].reset_index(drop=True)
        data = cls.from_arrays(frame["p"].to_numpy(), s, frame["action"].to_numpy(),
                               frame["reward"].to_numpy(), n_agents=len(agents),
                               n_actions=len(Action))
        return replace(data, groups=groups.to_numpy(np.int64), rows=rows, agents=agents)

    def subset(self, index: np.ndarray) -> GridDataset:
        """The rows ``index`` (integer positions), with their groups and row table."""
        index = np.asarray(index, dtype=np.int64)
        return replace(
            self, p=self.p[index], s=self.s[index],
            a=None if self.a is None else self.a[index], r=self.r[index],
            groups=None if self.groups is None else self.groups[index],
            rows=None if self.rows is None else self.rows.iloc[index].reset_index(drop=True))

    def split(self, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
        """Seeded (kept, held-out) row positions: ``fraction`` of the groups (episodes)
        held out whole, or of the rows when the dataset has no groups."""
        if not 0.0 <= fraction < 1.0:
            raise ValueError(f"held-out fraction must lie in [0, 1); got {fraction}")
        keys = self.groups if self.groups is not None else np.arange(len(self))
        unique = np.unique(keys)
        n_out = round(len(unique) * fraction) if fraction > 0 else 0
        if fraction > 0 and (n_out < 1 or n_out >= len(unique)):
            what = "episodes" if self.groups is not None else "rows"
            raise ValueError(f"held-out fraction {fraction} of {len(unique)} {what} leaves "
                             f"none to fit or none held out; record more episodes")
        held = np.random.default_rng(seed).permutation(unique)[:n_out]
        mask = np.isin(keys, held)
        return np.flatnonzero(~mask), np.flatnonzero(mask)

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
