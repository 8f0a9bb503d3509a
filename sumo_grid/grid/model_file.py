"""Saving and loading a fitted GRID model: safetensors weights plus a small JSON.

A saved model is a folder holding ``grid.safetensors`` (every tensor, nothing pickled)
and ``grid.json`` (format marker, schema version, sizes, configuration, rescaling with its
reward range, which a loaded model applies, training summary, ``weights_sha256``: the
digest of the weights file). Loading checks the marker, the version, the digest and that
every weight is finite, and fails with GridFileError, an ``ArtifactError`` (a ValueError)
that names the file, what is wrong with it and the remedy. A model saved before digests
existed loads with an ``ArtifactWarning``; one saved before reward ranges, with paper's.
The grid stage saves GRID (``grid/model``) and, in the same format, its two (s, a)
references: R_g's network fitted alone to the true general reward and to R_p
(``RunLayout.reference_model``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from sumo_grid.atomic import atomic_dir
from sumo_grid.grid.config import config_from_dict, config_to_dict
from sumo_grid.grid.fitted import FittedGrid
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.rescaling import Rescaling
from sumo_grid.integrity import (
    DIGEST_KEY,
    ArtifactError,
    load_tensors,
    save_tensors,
    sha256_file,
)

FORMAT = "sumo_grid.grid"
SCHEMA_VERSION = 1
WEIGHTS_FILE = "grid.safetensors"
META_FILE = "grid.json"


class GridFileError(ArtifactError):
    """A path that does not hold a loadable GRID model."""

    def __init__(self, path: Path | str, problem: str):
        super().__init__(path, f"not a GRID model ({problem})")
        self.problem = problem


def save(fitted: FittedGrid, path: str | Path) -> Path:
    """Write ``fitted`` into the folder ``path``, replacing it atomically; returns the folder.

    ``fitted.extra`` (JSON-ready) is stored in ``grid.json`` under ``extra``.
    """
    folder = Path(path)
    model = fitted.model
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    meta: dict[str, Any] = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "state_dim": model.state_dim,
        "n_agents": model.n_agents,
        "n_actions": model.n_actions,
        "config": config_to_dict(model.config),
        "rescaling": fitted.rescaling.to_dict(),
        "best_epoch": fitted.best_epoch,
        "epochs_run": len(fitted.history),
        "final_losses": fitted.history[-1] if fitted.history else None,
        "history": fitted.history,
        "extra": fitted.extra,
    }
    with atomic_dir(folder) as tmp:
        save_tensors(tensors, tmp / WEIGHTS_FILE, metadata={"format": FORMAT})
        meta[DIGEST_KEY] = sha256_file(tmp / WEIGHTS_FILE)
        (tmp / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    return folder


def _read_meta(folder: Path) -> dict:
    meta_path = folder / META_FILE
    if not meta_path.is_file():
        raise GridFileError(folder, f"no {META_FILE} inside; expected a folder written by save()")
    try:
        meta = json.loads(meta_path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise GridFileError(meta_path, f"not valid JSON: {err}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise GridFileError(meta_path, f"its 'format' is not {FORMAT!r}")
    version = meta.get("schema_version")
    if version != SCHEMA_VERSION:
        raise GridFileError(
            meta_path, f"schema_version {version!r}; this code reads version {SCHEMA_VERSION}"
        )
    return meta


def load(path: str | Path, device: str | torch.device = "cpu") -> FittedGrid:
    """Rebuild a fit written by ``save``; its outputs are bit-identical to the saved one.

    ``path`` is the folder, or either file inside it.
    """
    folder = Path(path)
    if folder.is_file() and folder.name in (WEIGHTS_FILE, META_FILE):
        folder = folder.parent
    if not folder.exists():
        raise GridFileError(folder, "no such file or folder")
    if not folder.is_dir():
        raise GridFileError(folder, f"a file, not a folder holding {WEIGHTS_FILE} and {META_FILE}")
    meta = _read_meta(folder)
    weights = folder / WEIGHTS_FILE
    if not weights.is_file():
        raise GridFileError(folder, f"{WEIGHTS_FILE} is missing")
    try:
        tensors = load_tensors(weights, meta.get(DIGEST_KEY), folder / META_FILE)
    except ArtifactError as err:
        raise GridFileError(err.path, err.problem) from None
    try:
        config = config_from_dict(meta["config"])
        model = GridModel(config, meta["state_dim"], meta["n_agents"], meta["n_actions"])
        model.load_state_dict(tensors, strict=True)
    except (KeyError, RuntimeError, ValueError, TypeError) as err:
        problem = f"weights do not match the stored configuration: {err}"
        raise GridFileError(folder, problem) from None
    if not isinstance(meta.get("rescaling"), dict):
        raise GridFileError(folder, "grid.json has no rescaling; save a fitted model")
    try:
        rescaling = Rescaling.from_dict(meta["rescaling"])
    except (KeyError, IndexError, TypeError, ValueError) as err:
        raise GridFileError(folder, f"grid.json's rescaling does not read: {err}") from None
    return FittedGrid(
        model=model.to(device).eval(),
        rescaling=rescaling,
        history=list(meta.get("history") or []),
        best_epoch=int(meta.get("best_epoch", -1)),
        extra=dict(meta.get("extra") or {}),
    )
