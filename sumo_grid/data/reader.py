"""Reading recordings: a pandas DataFrame, filtered (GRID's view: ``GridDataset.from_recordings``).

The shards are plain Parquet, so no code of ours is needed to read them::

    pandas.read_parquet("out/record/shards")
    duckdb.sql("SELECT * FROM 'out/record/shards/*.parquet'")

Ours checks them first: where the recording folder has its ``manifest.json``, every shard
must be listed there, with the sha256 and row count the manifest records; a shard that
differs, is missing, is not listed or does not parse is an ``ArtifactError`` naming the
shard file (rerun the record stage).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from sumo_grid.data.schema import ADDED, METADATA_PREFIX, OLDEST_READABLE, SCHEMA_VERSION
from sumo_grid.integrity import ArtifactError, sha256_file

SORT_KEYS = ["simulator", "checkpoint", "episode", "t", "p"]


def _dataset(root: Path) -> ds.Dataset:
    root = Path(root)
    shard_dir = root / "shards" if (root / "shards").is_dir() else root
    files = sorted(str(f) for f in shard_dir.glob("*.parquet"))
    if not files:
        raise FileNotFoundError(f"no recording shards in {shard_dir}; run the record stage "
                                "(python -m sumo_grid.run stages=[record])")
    manifest = shard_dir.parent / "manifest.json"
    if manifest.is_file():
        verify_shards(manifest, [Path(f) for f in files])
    schemas = [_schema(Path(f)) for f in files]
    key = f"{METADATA_PREFIX}schema_version".encode()
    versions = [int((sc.metadata or {}).get(key, b"0")) for sc in schemas]
    version = max(versions)
    if version > SCHEMA_VERSION:
        raise ValueError(f"{shard_dir} holds recordings of schema version {version}; this "
                         f"code reads up to {SCHEMA_VERSION}: update sumo_grid")
    if min(versions) < OLDEST_READABLE:
        raise ValueError(f"{shard_dir} holds recordings of schema version {min(versions)}, "
                         f"made before the headway reward component (version "
                         f"{OLDEST_READABLE}): their general reward is not the scenario's. "
                         "Fix: record them again (python -m sumo_grid.run stages=[record])")
    # Shards of older versions lack the columns added since; those read as null here and
    # get their documented value in ``read_recordings``.
    return ds.dataset(files, schema=pa.unify_schemas(schemas), format="parquet")


def _schema(path: Path) -> pa.Schema:
    try:
        return pq.read_schema(path)
    except (pa.ArrowException, OSError) as err:
        raise ArtifactError(path, f"not a readable Parquet shard ({err})") from None


def verify_shards(manifest: Path, files: list[Path]) -> None:
    """Refuse shards that differ from what ``manifest`` (a recording's manifest.json)
    records: each file listed, its sha256 and its row count as recorded, none missing."""
    import json

    try:
        entries = json.loads(manifest.read_text()).get("shards", [])
        listed = {(manifest.parent / e["file"]).name: e for e in entries}
    except (OSError, ValueError, AttributeError, KeyError, TypeError) as err:
        raise ArtifactError(manifest, f"not a readable recording manifest ({err})") from None
    for path in files:
        entry = listed.pop(path.name, None)
        if entry is None:
            raise ArtifactError(path, f"a shard that {manifest.name} does not list (left "
                                      "by another run, or by a write the manifest missed)")
        if entry.get("sha256") and sha256_file(path) != entry["sha256"]:
            raise ArtifactError(path, f"its sha256 differs from the one {manifest.name} "
                                      "records (the shard changed or is damaged)")
        rows = _schema_rows(path)
        if entry.get("rows") is not None and rows != int(entry["rows"]):
            raise ArtifactError(path, f"{rows} rows; {manifest.name} records "
                                      f"{entry['rows']}")
    if listed:
        missing = sorted(listed)
        raise ArtifactError(manifest.parent / "shards" / missing[0],
                            f"is missing ({len(missing)} shard(s) {manifest.name} lists "
                            "are not on disk)")


def _schema_rows(path: Path) -> int:
    try:
        return pq.ParquetFile(path).metadata.num_rows
    except (pa.ArrowException, OSError) as err:
        raise ArtifactError(path, f"not a readable Parquet shard ({err})") from None


def _fill_added(frame: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    """Give the columns that later schema versions added their value for older rows."""
    for added in ADDED.values():
        for name, value in added.items():
            if name not in names:
                continue
            if name not in frame:
                frame[name] = value
            elif frame[name].isna().any():
                frame[name] = frame[name].astype(object).where(frame[name].notna(), value)
                frame[name] = frame[name].astype(type(value))
    return frame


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
    wanted = list(dict.fromkeys([*columns, *SORT_KEYS])) if columns is not None else None
    present = dataset.schema.names
    unknown = [c for c in wanted or () if c not in present
               and not any(c in added for added in ADDED.values())]
    if unknown:
        raise ValueError(f"no column(s) {unknown} in the recordings; the columns are "
                         f"{', '.join(present)} (sumo_grid/data/schema.py)")
    table = dataset.to_table(columns=None if wanted is None else
                             [c for c in wanted if c in present], filter=expr)
    frame = _fill_added(table.to_pandas(), wanted or [*present, *(
        n for added in ADDED.values() for n in added)])
    if wanted is not None:
        frame = frame[wanted]
    return frame.sort_values(SORT_KEYS, kind="stable").reset_index(drop=True)
