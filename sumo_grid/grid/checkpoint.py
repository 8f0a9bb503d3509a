"""Saving and loading a fitted GRID model: safetensors weights plus a small JSON.

A saved model is a folder holding ``grid.safetensors`` (every tensor, nothing pickled)
and ``grid.json`` (format marker, schema version, sizes, configuration, rescaling,
training summary). Loading checks the marker and the version and fails with
GridFileError, a ValueError that names the file and what is wrong with it.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from sumo_grid.grid.config import config_from_dict, config_to_dict
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.rescaling import Rescaling

FORMAT = "sumo_grid.grid"
SCHEMA_VERSION = 1
WEIGHTS_FILE = "grid.safetensors"
META_FILE = "grid.json"


class GridFileError(ValueError):
    """A path that does not hold a loadable GRID model."""

    def __init__(self, path: Path | str, problem: str):
        super().__init__(f"{path}: not a GRID model ({problem})")
        self.path = Path(path)
        self.problem = problem


def save(model: GridModel, path: str | Path) -> Path:
    """Write ``model`` into the folder ``path`` (created if missing); returns the folder."""
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    save_file(tensors, str(folder / WEIGHTS_FILE), metadata={"format": FORMAT})
    meta = {
        "format": FORMAT,
        "schema_version": SCHEMA_VERSION,
        "state_dim": model.state_dim,
        "n_agents": model.n_agents,
        "n_actions": model.n_actions,
        "config": config_to_dict(model.config),
        "rescaling": None if model.rescaling is None else model.rescaling.to_dict(),
        "best_epoch": model.best_epoch,
        "epochs_run": len(model.history),
        "final_losses": model.history[-1] if model.history else None,
    }
    (folder / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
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


def load(path: str | Path, device: str | torch.device = "cpu") -> GridModel:
    """Rebuild a model written by ``save``; its outputs are bit-identical to the saved one.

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
        tensors = load_file(str(weights))
    except (SafetensorError, OSError, ValueError) as err:
        raise GridFileError(weights, f"unreadable safetensors file: {err}") from None
    try:
        config = config_from_dict(meta["config"])
        model = GridModel(config, meta["state_dim"], meta["n_agents"], meta["n_actions"])
        model.load_state_dict(tensors, strict=True)
    except (KeyError, RuntimeError, ValueError, TypeError) as err:
        problem = f"weights do not match the stored configuration: {err}"
        raise GridFileError(folder, problem) from None
    model.rescaling = None if meta["rescaling"] is None else Rescaling.from_dict(meta["rescaling"])
    model.best_epoch = int(meta.get("best_epoch", -1))
    return model.to(device).eval()
