"""Reading recordings: a pandas DataFrame, filtered, and the arrays GRID trains on.

The shards are plain Parquet, so no code of ours is needed to read them::

    pandas.read_parquet("out/record/shards")
    duckdb.sql("SELECT * FROM 'out/record/shards/*.parquet'")
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds

from sumo_grid.data.schema import METADATA_PREFIX, SCHEMA_VERSION

SORT_KEYS = ["simulator", "checkpoint", "episode", "t", "p"]


def _dataset(root: Path) -> ds.Dataset:
    root = Path(root)
    shard_dir = root / "shards" if (root / "shards").is_dir() else root
    files = sorted(str(f) for f in shard_dir.glob("*.parquet"))
    if not files:
        raise FileNotFoundError(f"no recording shards in {shard_dir}; run the record stage "
                                "(python -m sumo_grid.run stages=[record])")
    dataset = ds.dataset(files, format="parquet")
    meta = dataset.schema.metadata or {}
    version = int(meta.get(f"{METADATA_PREFIX}schema_version".encode(), b"0"))
    if version > SCHEMA_VERSION:
        raise ValueError(f"{shard_dir} holds recordings of schema version {version}; this "
                         f"code reads up to {SCHEMA_VERSION}: update sumo_grid")
    return dataset


def read_recordings(root: str | Path, checkpoints: list[int] | None = None,
                    agents: list[str | int] | None = None,
                    simulators: list[str] | None = None,
                    columns: list[str] | None = None) -> pd.DataFrame:
    """The recorded rows under ``root`` (a recording folder or its ``shards/``), sorted by
    (simulator, checkpoint, episode, t, p); optionally only some checkpoints, agents
    (names or indices p) and simulators."""
    dataset = _dataset(Path(root))
    expr = None

    def both(a, b):
        return b if a is None else a & b

    if checkpoints is not None:
        expr = both(expr, ds.field("checkpoint").isin([int(c) for c in checkpoints]))
    if agents is not None:
        names = [a for a in agents if isinstance(a, str)]
        index = [int(a) for a in agents if not isinstance(a, str)]
        expr = both(expr, ds.field("agent").isin(names) | ds.field("p").isin(index))
    if simulators is not None:
        expr = both(expr, ds.field("simulator").isin(list(simulators)))
    if columns is not None:
        columns = list(dict.fromkeys([*columns, *SORT_KEYS]))
    frame = dataset.to_table(columns=columns, filter=expr).to_pandas()
    return frame.sort_values(SORT_KEYS, kind="stable").reset_index(drop=True)


@dataclass
class GridArrays:
    """What GRID learns from, one entry per agent-step (see ``sumo_grid.grid.dataset``)."""

    p: np.ndarray
    """(N,) int64 agent index."""
    obs: np.ndarray
    """(N, obs_dim) float32 flattened observation the action was chosen from."""
    action: np.ndarray
    """(N,) int64 meta-action."""
    reward: np.ndarray
    """(N,) float32 the agent's own reward R_p."""
    general_reward: np.ndarray
    """(N,) float32 ground-truth general part (for diagnostics only)."""
    specific_reward: np.ndarray
    """(N,) float32 ground-truth specific part (for diagnostics only)."""
    checkpoint: np.ndarray
    """(N,) int64 checkpoint of the acting policy."""


def grid_arrays(frame: pd.DataFrame) -> GridArrays:
    """Arrays from a frame of ``read_recordings`` (rows in the frame's order)."""
    obs = np.stack([np.asarray(o, dtype=np.float32) for o in frame["obs"]]) if len(frame) \
        else np.zeros((0, 0), dtype=np.float32)
    return GridArrays(
        p=frame["p"].to_numpy(np.int64), obs=obs, action=frame["action"].to_numpy(np.int64),
        reward=frame["reward"].to_numpy(np.float32),
        general_reward=frame["general_reward"].to_numpy(np.float32),
        specific_reward=frame["specific_reward"].to_numpy(np.float32),
        checkpoint=frame["checkpoint"].to_numpy(np.int64))


def load_grid_arrays(root: str | Path, **filters) -> GridArrays:
    """``grid_arrays(read_recordings(root, **filters))``."""
    return grid_arrays(read_recordings(root, **filters))
