"""What GRID's diagnostics accept: a fitted model in any of its forms (a ``FittedGrid``, a
``GeneralReward``, a bare ``GridModel`` or a saved model folder) and recorded rows (a
``GridDataset`` with its row table, or a recordings folder)."""

from __future__ import annotations

from pathlib import Path

from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.fitted import FittedGrid
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.model_file import load
from sumo_grid.grid.reward import GeneralReward

ModelLike = FittedGrid | GeneralReward | GridModel | str | Path
RowsLike = GridDataset | str | Path


def as_model(model: ModelLike) -> GridModel:
    """The GridModel inside any of the accepted forms (a folder is loaded)."""
    if isinstance(model, GridModel):
        return model
    if isinstance(model, (FittedGrid, GeneralReward)):
        return model.model
    return load(model).model


def as_rows(rows: RowsLike, checkpoints: list[int] | None = None) -> GridDataset:
    """A dataset with its row table; a folder is read with ``from_recordings``."""
    if isinstance(rows, GridDataset):
        if rows.rows is None:
            raise ValueError("diagnostics need recorded rows (GridDataset.from_recordings): "
                             "this dataset has no ground-truth table")
        return rows
    return GridDataset.from_recordings(rows, checkpoints=checkpoints)
