"""Artefacts checked where they are read: digests, finite weights, one error type.

Every weights file the study writes (policy folders, GRID models, AIRL rewards) has its
sha256 stored in the JSON beside it; loading recomputes it and refuses a file whose bytes
changed, and refuses weights that are not finite. Recording shards carry their row count
and sha256 in the recording's manifest (``sumo_grid.data``). Whatever fails raises
``ArtifactError``: its message names the file and the remedy, and the CLI prints it as its
one ``error:`` line. A folder written before digests existed loads with an
``ArtifactWarning``.
"""

from __future__ import annotations

import hashlib
import shutil
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

DIGEST_KEY = "weights_sha256"
"""The key, in a weights file's JSON, of the weights file's sha256 (hex)."""


class ArtifactError(ValueError):
    """An artefact on disk that cannot be used: missing, unreadable, changed or not finite.

    ``path`` is the file (or folder) at fault, ``line`` the line in it where known; the
    message ends with the remedy (by default: rerun the stage that wrote it)."""

    def __init__(self, path: str | Path, problem: str, remedy: str | None = None,
                 line: int | None = None) -> None:
        self.path = Path(path)
        self.problem = problem
        self.remedy = remedy or remedy_for(self.path)
        where = f"{self.path}:{line}" if line is not None else str(self.path)
        super().__init__(f"{where}: {problem}. Fix: {self.remedy}")

    def __reduce__(self) -> tuple:
        # Crosses process boundaries (sweep workers, Ray) whatever a subclass's arguments.
        return _restore, (type(self), self.args, dict(self.__dict__))


def _restore(cls: type, args: tuple, state: dict) -> ArtifactError:
    err = cls.__new__(cls)
    Exception.__init__(err, *args)
    err.__dict__.update(state)
    return err


class ArtifactWarning(UserWarning):
    """An artefact that loads but cannot be checked (written before digests existed)."""


def stage_folder(path: str | Path) -> Path | None:
    """The stage folder (``RUN/<stage>``) that holds ``path``, or None outside a run
    folder (a run folder is one holding ``run.json``)."""
    path = Path(path).absolute()
    for folder in (path, *path.parents):
        if (folder.parent / "run.json").is_file():
            return folder
    return None


def remedy_for(path: str | Path) -> str:
    """What to do about a broken artefact at ``path``: rerun the stage that wrote it."""
    folder = stage_folder(path)
    if folder is None:
        return f"delete {path} and write it again (it was not written whole, or changed since)"
    return (f"delete the folder {folder} and rerun the same command: stage {folder.name} "
            "runs again and rewrites it")


def sha256_file(path: str | Path) -> str:
    """The sha256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def verify_digest(path: str | Path, expected: str | None, meta_file: str | Path) -> None:
    """Refuse ``path`` unless its sha256 is ``expected`` (the value stored in
    ``meta_file``); warn when ``expected`` is None (a file from before digests)."""
    if expected is None:
        warnings.warn(f"{meta_file} has no {DIGEST_KEY}: the weights in {path} cannot be "
                      "checked (written before digests existed; save it again to add one)",
                      ArtifactWarning, stacklevel=3)
        return
    try:
        actual = sha256_file(path)
    except OSError as err:
        raise ArtifactError(path, f"cannot be read ({err.strerror or err})") from None
    if actual != expected:
        raise ArtifactError(path, f"its sha256 {actual[:16]}... differs from the "
                                  f"{expected[:16]}... recorded in {Path(meta_file).name} "
                                  "(the file changed or is damaged)")


def require_finite(tensors: Mapping[str, Any], path: str | Path) -> None:
    """Refuse weights holding NaN or infinity (``tensors``: name -> torch tensor)."""
    import torch

    bad = [name for name, t in tensors.items()
           if torch.is_floating_point(t) and not bool(torch.isfinite(t).all())]
    if bad:
        shown = ", ".join(bad[:3]) + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
        raise ArtifactError(path, f"weights are not finite (NaN or inf in {shown})")


def save_tensors(tensors: Mapping[str, Any], path: str | Path,
                 metadata: dict[str, str] | None = None) -> None:
    """Write tensors as a safetensors file (nothing pickled); a full disk is a
    ``DiskFullError`` naming the file and the bytes it needs (safetensors itself says only
    ``I/O error``)."""
    from safetensors.torch import save_file

    from sumo_grid.atomic import DiskFullError, disk_full

    try:
        save_file(dict(tensors), str(path), metadata=metadata)
    except Exception as err:
        if not disk_full(err, path):
            raise
        needed = sum(t.numel() * t.element_size() for t in tensors.values())
        raise DiskFullError(path, needed, 0, shutil.disk_usage(Path(path).parent).free
                            ) from None


def load_tensors(path: str | Path, expected: str | None, meta_file: str | Path
                 ) -> dict[str, Any]:
    """A safetensors file's tensors (nothing unpickled), its digest checked against
    ``expected`` and every tensor finite; any failure is an ``ArtifactError`` naming it."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(path)
    if not path.is_file():
        raise ArtifactError(path, "is missing")
    verify_digest(path, expected, meta_file)
    try:
        tensors = load_file(str(path), device="cpu")
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise ArtifactError(path, f"not a readable safetensors file ({err})") from None
    require_finite(tensors, path)
    return tensors
