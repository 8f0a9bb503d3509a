"""Training checkpoints: policy folders, and the resume state; nothing is unpickled.

Layout under a training folder::

    learners.json                            which learner drives which agent
    checkpoints/update_000010/<learner>/     each learner's policy after 10 updates, a
                                             policy folder (``policies.folder``: safetensors +
                                             json), loadable with ``load_policy``
    resume.pt                                everything needed to continue: every
                                             learner's weights and optimiser state,
                                             counters, RNG states (read with
                                             ``torch.load(weights_only=True)``, which
                                             accepts tensors and plain containers only)

An SB3 ``.zip`` unpickles part of itself on load, which is why none is read here.
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sumo_grid.atomic import atomic_dir, atomic_file


def checkpoint_name(update: int) -> str:
    """Folder name of the checkpoint taken after ``update`` updates."""
    return f"update_{update:06d}"


def save_torch_atomic(path: Path, data: Any) -> None:
    """``torch.save`` ``data`` to ``path`` atomically."""
    with atomic_file(path, "wb") as fh:
        torch.save(data, fh)


def load_weights(path: Path) -> Any:
    """Read a file written by ``save_torch_atomic`` without executing pickled code; a file
    that does not read is an ``ArtifactError`` naming it."""
    import pickle

    from sumo_grid.integrity import ArtifactError

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (OSError, EOFError, RuntimeError, ValueError, pickle.UnpicklingError) as err:
        reason = " ".join(str(err).split())[:200]
        raise ArtifactError(path, f"not a readable training state ({reason})",
                            f"delete {path}; the rerun trains from the first update") from None


def save_checkpoint(root: Path, update: int, policies: dict[str, Any], *, scenario: Any,
                    trained_in: str, trainer: str) -> Path:
    """Write one checkpoint folder (a policy folder per learner) atomically; return it.

    The folder is assembled under a temporary name and renamed into place, so a reader
    sees every learner's policy or no checkpoint at all.
    """
    from sumo_grid.policies.folder import save_policy

    final = root / checkpoint_name(update)
    with atomic_dir(final) as tmp:  # a rerun of the same update replaces the old folder
        for learner, policy in policies.items():
            save_policy(tmp / learner, policy, scenario=scenario, trained_in=trained_in,
                        trainer=trainer, extra={"update": int(update), "learner": learner})
    return final


def saved_updates(root: Path) -> list[int]:
    """Update counts of the complete checkpoints under ``root``, ascending."""
    if not root.is_dir():
        return []
    return sorted(int(p.name.split("_")[1]) for p in root.glob("update_*") if p.is_dir())


def rng_state() -> dict[str, Any]:
    """The global RNG states SB3 draws from (torch for actions, numpy for minibatches)."""
    _kind, keys, pos, has_gauss, gauss = np.random.get_state()
    return {"torch": torch.get_rng_state(),
            "numpy_keys": torch.from_numpy(keys.astype(np.int64)),
            "numpy_pos": int(pos), "numpy_has_gauss": int(has_gauss),
            "numpy_gauss": float(gauss), "python": list(random.getstate()[1]),
            "python_version": int(random.getstate()[0])}


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore what ``rng_state`` captured."""
    torch.set_rng_state(state["torch"])
    keys = state["numpy_keys"].numpy().astype(np.uint32)
    np.random.set_state(("MT19937", keys, state["numpy_pos"], state["numpy_has_gauss"],
                         state["numpy_gauss"]))
    random.setstate((state["python_version"], tuple(state["python"]), None))
