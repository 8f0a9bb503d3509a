"""Recordings of the population: Parquet shards, a manifest, and a reader."""

from sumo_grid.data.reader import read_recordings
from sumo_grid.data.schema import SCHEMA_VERSION, columns
from sumo_grid.data.writer import RecordingWriter, ShardPlan, plan_shards

__all__ = ["SCHEMA_VERSION", "RecordingWriter", "ShardPlan", "columns", "plan_shards",
           "read_recordings"]
