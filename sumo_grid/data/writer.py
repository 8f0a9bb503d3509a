"""Writing recordings: atomic Parquet shards and a manifest, resumable without duplicates.

Layout of a recording folder::

    manifest.json                      what was planned and which shards are complete
    shards/<simulator>-update<checkpoint:06d>-part<part:04d>.parquet

A shard is written under a hidden ``.partial`` name and renamed into place once complete,
so a kill loses at most the shard being written; readers (ours, pandas, duckdb, all of
which skip hidden files) never see half a shard. The plan of shards is a pure function of
the configuration, so a rerun writes exactly the missing shards.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from sumo_grid.atomic import write_json_atomic, write_with_atomic
from sumo_grid.data.schema import ADDED, SCHEMA_VERSION, arrow_schema

RECORD_SEED_OFFSET = 500_000_000
"""Recorded episodes draw seeds from here: apart from training and evaluation seeds."""


@dataclass(frozen=True)
class ShardPlan:
    """One shard to write: some episodes of one checkpoint."""

    checkpoint: int
    part: int
    episodes: tuple[int, ...]
    """Episode indices within the checkpoint."""
    seeds: tuple[int, ...]
    """The ``reset`` seed of each episode."""

    def file_name(self, simulator: str) -> str:
        """The shard's file name."""
        return f"{simulator}-update{self.checkpoint:06d}-part{self.part:04d}.parquet"


def record_seeds(seed: int, episodes: int) -> list[int]:
    """Seeds of the recorded episodes of run ``seed``; every checkpoint reuses them, so
    checkpoints are compared on the same traffic."""
    return [(RECORD_SEED_OFFSET + seed * 10_000 + i) % 2**31 for i in range(episodes)]


def plan_shards(checkpoints: list[int], episodes: int, per_shard: int, seed: int
                ) -> list[ShardPlan]:
    """``episodes`` episodes from each checkpoint, ``per_shard`` episodes to a shard."""
    if episodes < 1 or per_shard < 1:
        raise ValueError(f"record.episodes ({episodes}) and record.episodes_per_shard "
                         f"({per_shard}) must be >= 1")
    seeds = record_seeds(seed, episodes)
    plan = []
    for ck in sorted(set(checkpoints)):
        for part, lo in enumerate(range(0, episodes, per_shard)):
            idx = tuple(range(lo, min(lo + per_shard, episodes)))
            plan.append(ShardPlan(ck, part, idx, tuple(seeds[i] for i in idx)))
    return plan


def rows_to_table(rows: list[dict[str, Any]], meta: dict[str, Any]) -> pa.Table:
    """Rows from ``run_episodes`` plus the run-level columns in ``meta`` -> an Arrow table.

    A row without the columns a schema version added gets their ``ADDED`` value."""
    schema = arrow_schema({k: meta[k] for k in ("run_id", "simulator", "scenario")})
    added = {k: v for columns in ADDED.values() for k, v in columns.items()}
    n = len(rows)
    data: dict[str, Any] = {}
    for name in schema.names:
        if name in ("run_id", "simulator", "scenario"):
            data[name] = [str(meta[name])] * n
        elif name == "checkpoint":
            data[name] = [int(meta["checkpoint"])] * n
        elif name == "obs":
            data[name] = [np.asarray(r["obs"], dtype=np.float32) for r in rows]
        elif name in added:  # rows made without the route columns (a straight road)
            data[name] = [r.get(name, added[name]) for r in rows]
        else:
            data[name] = [r[name] for r in rows]
    return pa.Table.from_pydict(data, schema=schema)


def write_shard_atomic(table: pa.Table, path: Path) -> str:
    """Write ``table`` to ``path`` atomically (hidden temporary file, then a rename);
    return the file's sha256."""
    write_with_atomic(path, lambda tmp: pq.write_table(table, tmp, compression="zstd"))
    return hashlib.sha256(path.read_bytes()).hexdigest()


class RecordingWriter:
    """Writes the shards of a plan into ``root`` and keeps ``manifest.json`` current.

    ``meta`` holds the run-level columns (run_id, simulator, scenario) and anything else
    worth keeping in the manifest (the sampling settings). A folder holding shards of a
    different ``meta`` or plan is cleared first: a recording never mixes two runs.
    """

    def __init__(self, root: Path, meta: dict[str, Any], plan: list[ShardPlan]) -> None:
        self.root, self.meta, self.plan = Path(root), dict(meta), list(plan)
        self.shard_dir = self.root / "shards"
        self.manifest_path = self.root / "manifest.json"
        self._signature = hashlib.sha256(
            repr((SCHEMA_VERSION, sorted(self.meta.items()),
                  [asdict(s) for s in self.plan])).encode()
        ).hexdigest()[:16]
        self._entries: dict[str, dict[str, Any]] = {}
        self._adopt_existing()

    def _adopt_existing(self) -> None:
        import json

        old = {}
        if self.manifest_path.is_file():
            old = json.loads(self.manifest_path.read_text())
        if old.get("signature") != self._signature and self.shard_dir.is_dir():
            for f in self.shard_dir.iterdir():  # another run's shards: start over
                f.unlink()
        previous = {e["file"]: e for e in old.get("shards", [])}
        for shard in self.plan:
            name = shard.file_name(self.meta["simulator"])
            path = self.shard_dir / name
            if path.is_file():
                # A shard on disk is complete (atomic rename); its entry may be missing if
                # the process died between the rename and the manifest update.
                self._entries[name] = previous.get(name) or self._entry(shard, path, None)
        for f in self.shard_dir.glob(".*.partial") if self.shard_dir.is_dir() else []:
            f.unlink()  # leftovers of a killed write
        self._write_manifest()

    def _entry(self, shard: ShardPlan, path: Path, digest: str | None) -> dict[str, Any]:
        if digest is None:
            digest = hashlib.sha256(path.read_bytes()).hexdigest()
        return {"file": f"shards/{path.name}", "checkpoint": shard.checkpoint,
                "part": shard.part, "episodes": list(shard.episodes),
                "seeds": list(shard.seeds), "rows": pq.ParquetFile(path).metadata.num_rows,
                "sha256": digest}

    def pending(self) -> list[ShardPlan]:
        """Planned shards not written yet."""
        return [s for s in self.plan if s.file_name(self.meta["simulator"]) not in self._entries]

    def write(self, shard: ShardPlan, rows: list[dict[str, Any]]) -> Path:
        """Write one planned shard from its rows (atomic) and record it in the manifest."""
        table = rows_to_table(rows, self.meta | {"checkpoint": shard.checkpoint})
        path = self.shard_dir / shard.file_name(self.meta["simulator"])
        digest = write_shard_atomic(table, path)
        self._entries[path.name] = self._entry(shard, path, digest)
        self._write_manifest()
        return path

    def _write_manifest(self) -> None:
        order = [s.file_name(self.meta["simulator"]) for s in self.plan]
        shards = [self._entries[n] for n in order if n in self._entries]
        write_json_atomic(self.manifest_path, {
            "schema_version": SCHEMA_VERSION, "signature": self._signature,
            **self.meta, "planned": len(self.plan), "written": len(shards),
            "complete": len(shards) == len(self.plan),
            "rows": sum(e["rows"] for e in shards), "shards": shards,
        })
