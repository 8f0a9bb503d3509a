"""The synthetic basis-function experiment: does GRID recover a known decomposition?

Three agents share the states x (2000 values on [-4 pi, 4 pi]) and have rewards
R_1 = cos x + x, R_2 = cos x, R_3 = cos x - x. The general part is cos x, the specific
parts are +x, 0 and -x, each up to a constant (a constant can move between R_g and R_s).

State features: the sinusoidal positional encoding ``encode(x)``, i.e. column 0 is
x / (4 pi) and then sin(2^k x), cos(2^k x) for k = -3 .. 2 (periods 16 pi down to pi / 2).
Every x appears once for each agent (6000 rows), so the only way to explain the rows of
one x is to share: with a different x per row the 1024-wide R_g could memorise each
row's own target.

CLI (Hydra-style ``key=value`` overrides, typed: a typo fails)::

    python -m sumo_grid.analysis.grid_basis out=DIR [seeds=[0,1,2]] [variant=NAME]
        [extra_variants=[synthetic_centred]] [epochs=20] [general_hidden=1024]
        [+grid.specific.hidden=8] [threads=1] [stacked=false] [workers=1]

The default runs the four variants on seeds 0-9 at R_g 256x4, the seeds of each variant
fitted together, the variants in as many processes as there are idle cores (``workers``;
each process then fits with one thread, so a variant's numbers are those of
``workers=1 threads=1``); ``general_hidden=1024`` is the paper's exact width (README:
measured times).

writes DIR/metrics.json, DIR/variants/<preset>.json (per-seed figures) with the seed-0
model beside it (both reused by a rerun with the same settings), and DIR/<preset>.png
(Figure 3 / 8 style curves, seed 0).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from sumo_grid.grid.config import GridConfig, config_to_dict, load_preset
from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.fitted import FittedGrid
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.model_file import load, save
from sumo_grid.grid.train import fit, fit_seeds, idle_cores

SLOPES = (1.0, 0.0, -1.0)
"""The specific linear terms of the three agents."""
FREQUENCIES = tuple(2.0**k for k in range(-3, 3))
"""Frequencies of the positional encoding."""
X_RANGE = 4 * math.pi


def encode(x: np.ndarray) -> np.ndarray:
    """Sinusoidal positional encoding: [x / 4pi, sin(f x), cos(f x) for f in FREQUENCIES]."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    f = np.asarray(FREQUENCIES).reshape(1, -1)
    feats = [x / X_RANGE, np.sin(f * x), np.cos(f * x)]
    return np.concatenate(feats, axis=1).astype(np.float32)


def make_dataset(n_samples: int = 2000, seed: int = 0) -> tuple[GridDataset, np.ndarray]:
    """The three agents' rows at the same ``n_samples`` x values; returns (data, x)."""
    x = np.sort(np.random.default_rng(seed).uniform(-X_RANGE, X_RANGE, n_samples))
    s = encode(x)
    p = np.repeat(np.arange(len(SLOPES)), n_samples)
    r = np.concatenate([np.cos(x) + k * x for k in SLOPES])
    data = GridDataset.from_arrays(p, np.tile(s, (len(SLOPES), 1)), None, r, n_agents=3)
    return data, x


@torch.no_grad()
def decompose(model: GridModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_g at x, R_s of every agent at x) in reward units; shapes (n,), (n, agents)."""
    s = torch.from_numpy(encode(x)).to(model.target_mean.device)
    R_g = model.general_reward(s, None)
    R_s = model.specific_reward_all_agents(s, None)
    R_g, R_s = model.to_reward_units(R_g, R_s)
    return R_g.cpu().double().numpy(), R_s.cpu().double().numpy()


def _r2(pred: np.ndarray, truth: np.ndarray, centred: bool, scale: np.ndarray | None = None):
    """R^2 of pred against truth; ``centred`` removes both means first (offset-free)."""
    if centred:
        pred, truth = pred - pred.mean(), truth - truth.mean()
    ref = truth if scale is None else scale
    denom = float(((ref - ref.mean()) ** 2).sum())
    return 1.0 - float(((pred - truth) ** 2).sum()) / denom


def _coefficients(y: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """Least-squares (cos x coefficient, x coefficient) of y on [cos x, x, 1]."""
    design = np.stack([np.cos(x), x, np.ones_like(x)], axis=1)
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    return float(coef[0]), float(coef[1])


def split_metrics(model: GridModel, x: np.ndarray) -> dict[str, Any]:
    """Every figure of merit of one fit, on the training states x.

    r2_general: R_g against cos x, both means removed. r2_specific[p]: R_s of agent p
    against its slope term, means removed, over the variance of x; for the two slope
    agents this is the ordinary R^2, for the flat agent it is 1 - var(R_s) / var(x).
    r2_reconstruction: R_g + R_s against R_p over all rows, offsets included.
    general_variance_ratio: var(R_g) / var(cos x). Coefficients come from a least-squares
    fit on [cos x, x, 1]; leak_into_specific is the mean cos x coefficient of the R_s.
    """
    R_g, R_s = decompose(model, x)
    cos = np.cos(x)
    truth = np.stack([cos + k * x for k in SLOPES], axis=1)
    total = R_g[:, None] + R_s
    g_cos, g_slope = _coefficients(R_g, x)
    s_coef = [_coefficients(R_s[:, i], x) for i in range(len(SLOPES))]
    return {
        "r2_general": _r2(R_g, cos, centred=True),
        "r2_specific": [_r2(R_s[:, i], k * x, centred=True, scale=x) for i, k in enumerate(SLOPES)],
        "r2_reconstruction": _r2(total.ravel(), truth.ravel(), centred=False),
        "general_variance_ratio": float(R_g.var() / cos.var()),
        "general_cos_coef": g_cos,
        "general_slope": g_slope,
        "general_offset": float(R_g.mean()),
        "specific_cos_coef": [c for c, _ in s_coef],
        "specific_slope": [k for _, k in s_coef],
        "leak_into_specific": float(np.mean([c for c, _ in s_coef])),
    }


# --- the CLI --------------------------------------------------------------------------

# The direction of "worse" for each scalar, for the worst-over-seeds column.
_HIGHER_IS_BETTER = {"r2_general", "r2_reconstruction", "r2_specific", "general_cos_coef"}
_LOWER_IS_BETTER = {"leak_into_specific"}


@dataclass
class BasisConfig:
    """Command-line settings of the basis experiment."""

    out: str = "grid_basis"
    """Output folder (metrics.json, plots, per-variant caches)."""
    seeds: list[int] = field(default_factory=lambda: list(range(10)))
    """Seeds of every variant; each seeds the data, the weights and the minibatches. Ten,
    because a few bits of floating-point difference decide the split on some seeds."""
    variant: str = "synthetic_recommended"
    """Preset reported in the "full" block (the recommended configuration)."""
    paper: str = "synthetic"
    """Preset with the paper's exact settings, reported in the "paper" block."""
    ablation_capacity: str = "synthetic_ablation_capacity"
    """Preset of paper ablation (a)."""
    ablation_emphasis: str = "synthetic_ablation_emphasis"
    """Preset of paper ablation (b)."""
    extra_variants: list[str] = field(default_factory=list)
    """More presets to run and report under "variants"."""
    n_samples: int = 2000
    """Number of shared x values."""
    epochs: int | None = None
    """Override the epochs of every variant (a reduced setting); None keeps the presets'."""
    grid: dict[str, Any] = field(default_factory=dict)
    """GridConfig overrides applied to every variant, e.g. ``+grid.general.hidden=256``
    (checked against the GridConfig schema, so a typo still fails)."""
    threads: int = 0
    """torch CPU threads; 0 uses every core (one per process when ``workers`` > 1)."""
    workers: int = 0
    """Variants fitted at once, each in a process of its own; 0: the idle cores
    (``grid.train.idle_cores``), at most the number of variants to fit."""
    general_hidden: int = 256
    """Width of R_g in every variant (the ablations' R_s follows it). The paper's is
    1024: ``general_hidden=1024`` runs the full paper-width set (README: its time)."""
    stacked: bool = True
    """Fit the seeds of a variant together (stacked weights, batched matmuls)."""
    device: str = "auto"
    """torch device (``auto``: CUDA where present, else the CPU; grid.train.resolve_device)."""
    progress: bool = True
    """Show progress bars."""
    plots: bool = True
    """Write the PNG figures."""
    reuse: bool = True
    """Reuse DIR/variants/<preset>.json when its settings match."""


ConfigStore.instance().store(name="grid_basis", node=BasisConfig)


def variant_config(name: str, seed: int, cfg: BasisConfig) -> GridConfig:
    """The GridConfig of preset ``name`` for one seed under the CLI's settings."""
    extra = [f"seed={seed}", f"threads={cfg.threads}", f"device={cfg.device}"]
    extra.append(f"progress={str(cfg.progress).lower()}")
    if cfg.epochs is not None:
        extra.append(f"epochs={cfg.epochs}")
    # general_hidden first, so that an explicit +grid.general.hidden still wins.
    width = OmegaConf.create({"general": {"hidden": cfg.general_hidden}})
    merged = OmegaConf.merge(width, OmegaConf.create(dict(cfg.grid)),
                             OmegaConf.from_dotlist(extra))
    return load_preset(name, OmegaConf.to_container(merged))  # type: ignore[arg-type]


def run_variant(name: str, cfg: BasisConfig) -> tuple[dict[str, Any], FittedGrid, np.ndarray]:
    """Fit preset ``name`` for every seed; returns (summary, seed-0 model, seed-0 x).

    The seeds are fitted together (``fit_seeds``: stacked weights, one batched matmul
    for all seeds) unless ``stacked`` is off or the preset holds rows out."""
    data = [make_dataset(cfg.n_samples, seed) for seed in cfg.seeds]
    configs = [variant_config(name, seed, cfg) for seed in cfg.seeds]
    start = time.perf_counter()
    if cfg.stacked and configs[0].val_fraction == 0:
        fits = fit_seeds([d for d, _ in data], configs)
        runtimes = [(time.perf_counter() - start) / len(fits)] * len(fits)
    else:
        fits, runtimes = [], []
        for (d, _), gc in zip(data, configs, strict=True):
            t0 = time.perf_counter()
            fits.append(fit(d, gc))
            runtimes.append(time.perf_counter() - t0)
    wall = time.perf_counter() - start
    per_seed = [{"seed": seed, "epochs_run": len(f.history), **split_metrics(f.model, x)}
                for seed, f, (_, x) in zip(cfg.seeds, fits, data, strict=True)]
    summary = {
        "preset": name,
        "config": config_to_dict(configs[0]),
        "seeds": list(cfg.seeds),
        "runtime_s_per_seed": runtimes,
        "runtime_s": wall,
        "threads": configs[0].threads,
        "stacked": bool(cfg.stacked and configs[0].val_fraction == 0),
        "metrics": summarise(per_seed),
        "per_seed": per_seed,
    }
    return summary, fits[0], data[0][1]


def summarise(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """mean / worst / per-seed list of every figure (per agent for list-valued ones)."""
    out: dict[str, Any] = {}
    for key in per_seed[0]:
        if key in ("seed", "epochs_run"):
            continue
        values = np.asarray([row[key] for row in per_seed], dtype=np.float64)
        if key in _HIGHER_IS_BETTER:
            worst = values.min(axis=0)
        elif key in _LOWER_IS_BETTER:
            worst = values.max(axis=0)
        else:
            worst = None
        out[key] = {
            "mean": values.mean(axis=0).tolist(),
            "worst": None if worst is None else worst.tolist(),
            "min": values.min(axis=0).tolist(),
            "max": values.max(axis=0).tolist(),
            "per_seed": values.tolist(),
        }
    return out


def plot_variant(model: GridModel, x: np.ndarray, title: str, path: Path) -> None:
    """Figure 3 / 8 style: total, general and specific curves against the truth."""
    import matplotlib

    matplotlib.use("Agg")  # files only; never needs a display
    import matplotlib.pyplot as plt

    R_g, R_s = decompose(model, x)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4), constrained_layout=True)
    colours = ("tab:red", "tab:green", "tab:blue")
    for i, k in enumerate(SLOPES):
        axes[0].plot(x, np.cos(x) + k * x, color=colours[i], lw=3, alpha=0.3)
        axes[0].plot(x, R_g + R_s[:, i], color=colours[i], lw=1, label=f"agent {i + 1}")
        axes[2].plot(x, k * x, color=colours[i], lw=3, alpha=0.3)
        axes[2].plot(x, R_s[:, i] - R_s[:, i].mean(), color=colours[i], lw=1, label=f"R_s {i + 1}")
    axes[0].set_title("total R_g + R_s (thick: true R_p)")
    axes[1].plot(x, np.cos(x), color="k", lw=3, alpha=0.3, label="cos x")
    axes[1].plot(x, R_g - R_g.mean(), color="k", lw=1, label="R_g - mean")
    axes[1].set_title("general (thick: cos x)")
    axes[2].set_title("specific, mean removed (thick: k x)")
    for ax in axes:
        ax.set_xlabel("x")
        ax.legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _block(summary: dict[str, Any], keys: list[str]) -> dict[str, Any]:
    return {k: summary["metrics"][k]["mean"] for k in keys}


def _settings(name: str, cfg: BasisConfig) -> dict[str, Any]:
    """What a cached variant must match to be reused."""
    return {"config": config_to_dict(variant_config(name, cfg.seeds[0], cfg)),
            "seeds": list(cfg.seeds), "n_samples": cfg.n_samples}


def _fit_and_store(name: str, cfg: BasisConfig, settings: dict[str, Any]) -> dict[str, Any]:
    """Fit preset ``name`` and write its cache (``settings``: the command's, so that a
    rerun of the same command reuses it) and seed-0 model into ``cfg.out``; the summary
    (in a process of its own when the variants run in parallel)."""
    out = Path(cfg.out)
    summary, fitted, _ = run_variant(name, cfg)
    summary["settings"] = settings
    save(fitted, out / "variants" / f"{name}_seed{cfg.seeds[0]}")  # to redraw the plot
    (out / "variants" / f"{name}.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _cost(name: str, cfg: BasisConfig) -> int:
    """Rough cost of a variant (its hidden widths): the dearest start first."""
    c = variant_config(name, cfg.seeds[0], cfg)
    return c.general.hidden * c.general.depth + c.specific.hidden * c.specific.depth


def run(cfg: BasisConfig) -> dict[str, Any]:
    """Run every variant and write DIR/metrics.json (and plots); returns the metrics."""
    out = Path(cfg.out)
    (out / "variants").mkdir(parents=True, exist_ok=True)
    names = [cfg.variant, cfg.paper, cfg.ablation_capacity, cfg.ablation_emphasis]
    names += [n for n in cfg.extra_variants if n not in names]
    unique = list(dict.fromkeys(names))
    summaries: dict[str, dict[str, Any]] = {}
    for name in unique:
        cache = out / "variants" / f"{name}.json"
        model_dir = out / "variants" / f"{name}_seed{cfg.seeds[0]}"
        if cfg.reuse and cache.is_file() and (model_dir / "grid.json").is_file():
            cached = json.loads(cache.read_text())
            if cached.get("settings") == _settings(name, cfg):
                summaries[name] = cached
    todo = [n for n in unique if n not in summaries]
    workers = max(1, min(len(todo), cfg.workers or idle_cores()))
    if workers > 1:
        # One thread per process: the processes share the cores, and a torch thread that
        # shares its core with another process stalls the others (grid.train.idle_cores).
        sub = replace(cfg, threads=cfg.threads or 1, progress=False)
        todo.sort(key=lambda n: -_cost(n, sub))
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            jobs = {n: pool.submit(_fit_and_store, n, sub, _settings(n, cfg)) for n in todo}
            summaries |= {n: job.result() for n, job in jobs.items()}
    else:
        summaries |= {n: _fit_and_store(n, cfg, _settings(n, cfg)) for n in todo}
    if cfg.plots:
        x = make_dataset(cfg.n_samples, cfg.seeds[0])[1]
        for name in unique:
            if name in todo or not (out / f"{name}.png").is_file():
                model = load(out / "variants" / f"{name}_seed{cfg.seeds[0]}").model
                plot_variant(model, x, f"{name} (seed {cfg.seeds[0]})", out / f"{name}.png")
    full, cap, emp = (summaries[n] for n in names[:1] + names[2:4])
    metrics = {
        "full": _block(full, ["r2_general", "r2_specific", "r2_reconstruction"]),
        "ablation_capacity": _block(cap, ["general_variance_ratio", "r2_reconstruction"]),
        "ablation_emphasis": {
            **_block(emp, ["r2_general", "leak_into_specific"]),
            "general_cos_coef": emp["metrics"]["general_cos_coef"]["mean"],
        },
        "recommended": cfg.variant,
        "paper": _block(summaries[cfg.paper], ["r2_general", "r2_specific", "r2_reconstruction"]),
        "settings": {k: v for k, v in asdict(cfg).items() if k not in ("out", "progress")},
        "variants": {
            n: {"preset": n, "metrics": s["metrics"], "runtime_s_per_seed": s["runtime_s_per_seed"]}
            for n, s in summaries.items()
        },
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Parse Hydra-style overrides (``out=DIR seeds=[0,1]``) and run the experiment."""
    args = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in args):  # Hydra's grammar would refuse it
        print(__doc__)
        return {}
    conf_dir = str(Path(__file__).resolve().parents[1] / "conf")
    GlobalHydra.instance().clear()
    # compose() rather than @hydra.main: no output folder or log files, no change of cwd.
    with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
        node = compose(config_name="grid_basis", overrides=args)
    cfg: BasisConfig = OmegaConf.to_object(node)  # type: ignore[assignment]
    metrics = run(cfg)
    print(
        json.dumps(
            {k: metrics[k] for k in ("full", "ablation_capacity", "ablation_emphasis")}, indent=2
        )
    )
    return metrics


if __name__ == "__main__":
    main()
