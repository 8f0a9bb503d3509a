"""Reading recordings: a pandas DataFrame, filtered (GRID's view: ``GridDataset.from_recordings``).

The shards are plain Parquet, so no code of ours is needed to read them::

    pandas.read_parquet("out/record/shards")
    duckdb.sql("SELECT * FROM 'out/record/shards/*.parquet'")
"""

from __future__ import annotations

from pathlib import Path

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
