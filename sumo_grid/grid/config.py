"""Typed configuration of a GRID model and its trainer, and the presets that ship with it.

The dataclasses are Hydra structured configs: they are registered in Hydra's ConfigStore
(group ``grid``, name ``base_grid``), so a YAML preset or a command-line override that
names a field which does not exist, or gives it the wrong type, fails loudly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, OmegaConf

#: Folder holding the YAML presets (``sumo_grid/conf/grid``).
PRESET_DIR = Path(__file__).resolve().parents[1] / "conf" / "grid"


@dataclass
class MLPConfig:
    """Size of one multilayer perceptron."""

    hidden: int = 64
    """Width of every hidden layer."""
    depth: int = 2
    """Number of hidden layers (0 gives a linear map)."""


@dataclass
class GridConfig:
    """Everything that defines a GRID fit: networks, losses, targets, optimisation.

    Every loss has a weight, and a weight of 0 switches it off, so the paper's ablations
    (and ours) are configurations rather than code paths.
    """

    # --- networks -------------------------------------------------------------------
    embedding_dim: int = 1
    """d, the size of each agent's learned embedding w_p (drawn once from N(0, I))."""
    general: MLPConfig = field(default_factory=lambda: MLPConfig(1024, 4))
    """R_g(s, a): the large, shared network."""
    specific: MLPConfig = field(default_factory=lambda: MLPConfig(64, 4))
    """R_s(s, a, w_p): the deliberately small, per-agent network."""
    embedding_net: MLPConfig = field(default_factory=lambda: MLPConfig(128, 2))
    """q(s, a, R_hat) -> w_hat, which tries to recover w_p."""
    activation: str = "relu"
    """Hidden activation of all three networks: relu, tanh or silu."""
    specific_state_columns: list[int] | None = None
    """Which state features R_s sees (indices into s). None: all of them, as R_g does."""

    # --- losses ---------------------------------------------------------------------
    reconstruction_weight: float = 1.0
    """Weight of (R_g + R_s - R_p)^2."""
    emphasis_weight: float = 0.05
    """lambda_1, weight of -exp(R_g) / (exp(R_g) + exp(R_s))."""
    embedding_weight: float = 0.1
    """lambda_2, weight of mean_d (w_hat - w_p)^2 (its gradients reach w_p)."""
    centring_weight: float = 0.0
    """Not in the paper: weight of (mean_p R_s(s, a, w_p))^2, the specific rewards of all
    agents at the same (s, a) pushed to average 0. Pins the general/specific split."""
    centring: str = "mean"
    """Which centre of the agents' specific rewards the centring penalty pins to 0:
    ``mean`` or ``median``. The mean moves the agents' average preference into R_g; the
    median leaves it in R_s while fewer than half of the agents share a preference."""

    # --- targets --------------------------------------------------------------------
    normalise_targets: bool = False
    """Not in the paper: standardise R_p (mean 0, std 1) for training. Outputs are mapped
    back, with the mean assigned to R_g."""

    # --- optimisation ---------------------------------------------------------------
    lr: float = 1e-4
    """Adam learning rate of R_g, q and the embeddings."""
    lr_specific: float | None = None
    """Adam learning rate of R_s; None uses lr."""
    epochs: int = 100
    """Maximum number of passes over the training split."""
    batch_size: int = 256
    """Minibatch size."""
    val_fraction: float = 0.1
    """Share held out for early stopping (0 switches early stopping off): of the
    dataset's groups (its episodes, when it has them), else of its rows."""
    patience: int | None = 10
    """Epochs without a held-out improvement before stopping; None never stops early.
    The weights of the best held-out epoch are kept either way."""
    stop_on: str = "reconstruction"
    """Held-out loss that early stopping and the kept epoch follow: ``reconstruction``
    (R_g + R_s against R_p) or ``total`` (the weighted objective). ``total`` includes
    the emphasis term, which keeps falling while a constant drifts from R_s into R_g,
    so it judges the split rather than the fit (one driving fit stopped at epoch 25)."""
    seed: int = 0
    """Seeds the embeddings, the weights, the split and the minibatch order."""
    threads: int = 1
    """torch CPU threads while training. 1 (the default) keeps a fit reproducible: float
    reductions differ between thread counts, and on driving data those few bits can
    decide the split. It is also the fair share on a busy machine (torch's threads spin
    against another process; 1 thread beat 2 in every row of benchmarks/grid_train.py
    under load). 0: the cores not busy when the fit starts (faster on an idle machine,
    but the result then depends on the machine's load)."""
    device: str = "auto"
    """torch device to train on: ``auto`` (CUDA where torch sees a GPU, else the CPU;
    the fitted model is handed back on the CPU either way), or a torch device such as
    ``cpu`` or ``cuda``. On a machine without a GPU ``auto`` is ``cpu``: the same fit."""
    progress: bool = True
    """Show a tqdm progress bar."""
    log_dir: str | None = None
    """TensorBoard log folder; None writes no logs."""
    resume_path: str | None = None
    """File that keeps the fit's loop state every minute or so, so that an interrupted
    fit resumes where it stopped with the same result (``sumo_grid.grid.fit_state``);
    None: an interrupted fit starts over. The grid stage keeps one per fit."""

    # --- rescaling of R_g onto [-1, 1] ------------------------------------------------
    rescale_percentiles: list[float] = field(default_factory=lambda: [1.0, 99.0])
    """R_g over the training rows is mapped affinely so that these percentiles land on
    -1 and +1; values outside are clipped. [0, 100] uses the exact min and max."""


def register_configs() -> None:
    """Register the schema with Hydra's ConfigStore (group ``grid``, name ``base_grid``)."""
    cs = ConfigStore.instance()
    cs.store(group="grid", name="base_grid", node=GridConfig)


register_configs()


def preset_names() -> list[str]:
    """Names of the shipped presets (the YAML files in ``conf/grid``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def _preset_node(name: str, seen: tuple[str, ...] = ()) -> DictConfig:
    """Resolve a preset's Hydra defaults list (schema, sibling presets, then itself)."""
    path = PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown GRID preset {name!r}; choose one of {preset_names()}")
    if name in seen:
        raise ValueError(f"GRID preset {name!r} includes itself via {' -> '.join(seen)}")
    raw = OmegaConf.load(path)
    defaults = raw.pop("defaults", []) if isinstance(raw, DictConfig) else []
    node = OmegaConf.structured(GridConfig)
    for entry in defaults:
        if entry in ("_self_", "base_grid"):
            continue  # the schema is the starting point; self is applied last below
        node = OmegaConf.merge(node, _preset_node(str(entry), (*seen, name)))
    return OmegaConf.merge(node, raw)


def load_preset(name: str, overrides: dict[str, Any] | list[str] | None = None) -> GridConfig:
    """Return the preset ``name`` as a GridConfig, with optional overrides.

    ``overrides`` is a nested dict, or a list of dotted ``key=value`` strings as on a
    Hydra command line (``["general.hidden=256", "epochs=20"]``). Unknown keys or wrongly
    typed values raise an error instead of being ignored.
    """
    node = _preset_node(name)
    if overrides:
        extra = (
            OmegaConf.from_dotlist(list(overrides))
            if isinstance(overrides, list)
            else OmegaConf.create(overrides)
        )
        node = OmegaConf.merge(node, extra)
    return OmegaConf.to_object(node)  # type: ignore[return-value]


def config_to_dict(config: GridConfig) -> dict[str, Any]:
    """A plain, JSON-ready dict of a GridConfig."""
    return OmegaConf.to_container(OmegaConf.structured(config))  # type: ignore[return-value]


def config_from_dict(data: dict[str, Any]) -> GridConfig:
    """Inverse of config_to_dict; unknown keys raise."""
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(GridConfig), data))  # type: ignore[return-value]
