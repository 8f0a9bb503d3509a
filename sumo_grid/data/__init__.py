"""Recordings of the population: Parquet shards, a manifest, and a reader for GRID."""

from sumo_grid.data.reader import GridArrays, grid_arrays, read_recordings
from sumo_grid.data.schema import SCHEMA_VERSION, columns
from sumo_grid.data.writer import RecordingWriter, ShardPlan, plan_shards

__all__ = ["SCHEMA_VERSION", "GridArrays", "RecordingWriter", "ShardPlan", "columns",
           "grid_arrays", "plan_shards", "read_recordings"]
