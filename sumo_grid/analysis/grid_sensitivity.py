"""What decides GRID's split on driving recordings: one factor changed at a time.

Fits a base preset on one recording (the ``grid`` stage's episode split) and then the
same with one change each: training length, learning rates, the early-stopping
criterion, target standardisation, the centring penalty, crash rows oversampled,
fewer episodes per checkpoint, only early or only late checkpoints (demonstrators that
explore against ones that keep their lanes), and the strength of the lane preference
(R_p relabelled from the recorded components with another lane coefficient; the
recorded ``rc_lane_preference`` is the 0/1 lane indicator, so no re-simulation is
needed). Every variant is judged with ``sumo_grid.grid.assessment`` on held-out episodes.

CLI (Hydra-style overrides)::

    python -m sumo_grid.analysis.grid_sensitivity recordings=RUN/record out=DIR [seeds=[0,1]]
        [base=driving_recommended] [variants=[base,lane_1.0]] [+grid.general.hidden=256]

writes DIR/variants/<name>.json (reused by a rerun with the same settings),
DIR/sensitivity.csv, DIR/sensitivity.md and DIR/sensitivity.png.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from hydra import compose, initialize_config_dir
from hydra.core.config_store import ConfigStore
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from sumo_grid.atomic import write_json_atomic, write_text_atomic, write_with_atomic
from sumo_grid.grid.assessment import assess, reference_figures, targets
from sumo_grid.grid.config import config_to_dict, load_preset
from sumo_grid.grid.dataset import GridDataset

#: name -> (GridConfig overrides, data change). Data changes: see ``_transform``.
VARIANTS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "base": ({}, {}),
    "paper_driving": ({"@preset": "driving"}, {}),
    "tanh_activation": ({"activation": "tanh"}, {}),
    "mean_centring": ({"centring": "mean"}, {}),
    "epochs_300_no_early_stop": ({"epochs": 300, "patience": None}, {}),
    "epochs_30": ({"epochs": 30}, {}),
    "lr_1e-3": ({"lr": 1e-3}, {}),
    "lr_specific_1e-3": ({"lr_specific": 1e-3}, {}),
    "stop_on_total": ({"stop_on": "total"}, {}),
    "no_standardisation": ({"normalise_targets": False}, {}),
    "no_centring": ({"centring_weight": 0.0}, {}),
    "crash_rows_x10": ({}, {"crash_copies": 10}),
    "episodes_3_per_checkpoint": ({}, {"episodes": 3}),
    "episodes_6_per_checkpoint": ({}, {"episodes": 6}),
    "early_checkpoints_0_1_3": ({}, {"checkpoints": [0, 1, 3]}),
    "late_checkpoints_10_20_40": ({}, {"checkpoints": [10, 20, 40]}),
    "lr_specific_1e-2": ({"lr_specific": 1e-2}, {}),
    "median_centring": ({"centring": "median"}, {}),
    "median_centring_lr_specific_1e-2": ({"centring": "median", "lr_specific": 1e-2}, {}),
    "lane_0.3": ({}, {"lane": 0.3}),
    "lane_1.0": ({}, {"lane": 1.0}),
    "lane_0.3_lr_specific_1e-2": ({"lr_specific": 1e-2}, {"lane": 0.3}),
    "lane_1.0_lr_specific_1e-2": ({"lr_specific": 1e-2}, {"lane": 1.0}),
}


@dataclass
class SensitivityConfig:
    """Command-line settings of the sensitivity study."""

    recordings: str = "runs/4lane-sumo-seed0/record"
    """Recording folder (a ``record`` stage's output)."""
    out: str = "grid_sensitivity"
    """Output folder."""
    base: str = "driving_median"
    """Preset every variant starts from."""
    variants: list[str] = field(default_factory=lambda: list(VARIANTS))
    """Which variants to run (names of ``VARIANTS``)."""
    seeds: list[int] = field(default_factory=lambda: [0, 1])
    """GRID seeds of every variant."""
    held_out: float = 0.2
    """Share of episodes held out, as in the ``grid`` stage."""
    split_seed: int = 0
    """Seed of the episode split (the stage uses the run's seed)."""
    grid: dict[str, Any] = field(default_factory=dict)
    """GridConfig overrides applied to every variant, e.g. ``+grid.general.hidden=256``."""
    threads: int = 1
    """torch CPU threads per fit."""
    progress: bool = False
    """Show progress bars."""


ConfigStore.instance().store(name="grid_sensitivity", node=SensitivityConfig)


def relabel_lane(data: GridDataset, coefficient: float) -> GridDataset:
    """R_p and the true specific reward with the lane preference weighted by
    ``coefficient`` (reward = general + coefficient * lane indicator + route part)."""
    from sumo_grid.scenario import load_scenario

    rows = data.rows.copy()
    reward_cfg = load_scenario(str(rows["scenario"].iloc[0])).reward
    if reward_cfg.normalize:
        raise ValueError("relabelling needs un-normalised rewards (the scenario's "
                         "<reward normalize> is true)")
    route = reward_cfg.route_preference * rows["rc_route_preference"].to_numpy()
    rows["specific_reward"] = coefficient * rows["rc_lane_preference"].to_numpy() + route
    r = (rows["general_reward"] + rows["specific_reward"]).to_numpy(np.float32)
    return replace(data, r=r, rows=rows)


def _transform(train: GridDataset, held: GridDataset, change: dict[str, Any]
               ) -> tuple[GridDataset, GridDataset]:
    if "checkpoints" in change:
        keep = set(change["checkpoints"])
        train = train.subset(np.flatnonzero(train.rows["checkpoint"].isin(keep)))
        held = held.subset(np.flatnonzero(held.rows["checkpoint"].isin(keep)))
    if "episodes" in change:  # the first k fit episodes of every checkpoint
        ep = train.rows[["checkpoint", "episode"]]
        rank = ep.drop_duplicates().groupby("checkpoint")["episode"].rank(method="first")
        firsts = ep.drop_duplicates()[rank <= change["episodes"]]
        mask = pd.MultiIndex.from_frame(ep).isin(pd.MultiIndex.from_frame(firsts))
        train = train.subset(np.flatnonzero(mask))
    if "crash_copies" in change:  # crash rows repeated: a class balance by oversampling
        crash = np.flatnonzero(train.rows["crashed"].to_numpy())
        extra = np.repeat(crash, int(change["crash_copies"]) - 1)
        train = train.subset(np.concatenate([np.arange(len(train)), extra]))
    if "lane" in change:
        train, held = relabel_lane(train, change["lane"]), relabel_lane(held, change["lane"])
    return train, held


# What the reference fits (ceiling, pooled) depend on: the data and R_g's training.
_REFERENCE_KEYS = ("general", "activation", "normalise_targets", "lr", "epochs", "batch_size",
                   "val_fraction", "patience", "seed")


def _references(out: Path, train: GridDataset, held: GridDataset, config, change
                ) -> dict[str, Any]:
    """reference_figures, cached: most variants change only R_s or the losses."""
    conf = config_to_dict(config)
    key = json.dumps({"change": change, **{k: conf[k] for k in _REFERENCE_KEYS}},
                     sort_keys=True)
    path = out / "references.json"
    known = json.loads(path.read_text()) if path.is_file() else {}
    if key not in known:
        known[key] = reference_figures(train, held, config)[0]
        write_json_atomic(path, known)
    return known[key]


def own_lane_share(data: GridDataset) -> dict[str, float]:
    """Per agent: share of its rows in its preferred lane."""
    rows = data.rows
    mine = rows["lane"] == rows["preferred_lane"]
    return {str(k): float(v) for k, v in mine.groupby(rows["agent"]).mean().items()}


def run(cfg: SensitivityConfig) -> pd.DataFrame:
    """Every chosen variant; writes the per-variant caches, the table and the plot."""
    out = Path(cfg.out)
    (out / "variants").mkdir(parents=True, exist_ok=True)
    data = GridDataset.from_recordings(cfg.recordings)
    fit_rows, held_rows = data.split(cfg.held_out, cfg.split_seed)
    train0, held0 = data.subset(fit_rows), data.subset(held_rows)
    table = []
    for name in cfg.variants:
        if name not in VARIANTS:
            raise ValueError(f"unknown variant {name!r}; choose from {list(VARIANTS)}")
        over, change = VARIANTS[name]
        over = dict(over)
        preset = over.pop("@preset", cfg.base)
        configs = [load_preset(preset, {**cfg.grid, **over, "seed": s, "threads": cfg.threads,
                                        "progress": cfg.progress}) for s in cfg.seeds]
        settings = {"config": config_to_dict(configs[0]), "seeds": list(cfg.seeds),
                    "change": change, "recordings": str(cfg.recordings),
                    "held_out": cfg.held_out, "split_seed": cfg.split_seed}
        cache = out / "variants" / f"{name}.json"
        if cache.is_file() and json.loads(cache.read_text()).get("settings") == settings:
            block = json.loads(cache.read_text())["figures"]
        else:
            train, held = _transform(train0, held0, change)
            block, _, _ = assess(train, held, configs, references=False)
            block.update(_references(out, train, held, configs[0], change))
            block["targets"] = targets(block)
            block["train_rows"], block["held_rows"] = len(train), len(held)
            block["own_lane_share"] = own_lane_share(train)
            write_json_atomic(cache, {"settings": settings, "figures": block})
        shown = {k: "-" if block.get(k) is None else f"{block[k]:.3f}" for k in (
            "pearson_general", "ceiling_pearson_general", "pearson_specific", "lane_bias")}
        print(f"[sensitivity] {name}: r_g {shown['pearson_general']} (ceiling "
              f"{shown['ceiling_pearson_general']}), r_s {shown['pearson_specific']}, "
              f"lane_bias {shown['lane_bias']}", flush=True)
        table.append(_row(name, preset, block))
    frame = pd.DataFrame(table)
    write_with_atomic(out / "sensitivity.csv", lambda tmp: frame.to_csv(tmp, index=False))
    write_text_atomic(out / "sensitivity.md", frame.to_markdown(index=False, floatfmt=".3f")
                      + "\n")
    plot(frame, out / "sensitivity.png", f"base {cfg.base}, seeds {list(cfg.seeds)}")
    strength = {"base": 0.1, "lane_0.3": 0.3, "lane_1.0": 1.0}
    if set(strength) <= set(frame["variant"]):
        plot_preference_strength(frame, data, strength, out / "preference_strength.png")
    return frame


def preference_share(data: GridDataset, coefficient: float) -> float:
    """Share of R_p's variance the lane preference carries at ``coefficient``."""
    d = relabel_lane(data, coefficient)
    return float(np.var(d.rows["specific_reward"]) / np.var(d.r))


def plot_preference_strength(frame: pd.DataFrame, data: GridDataset,
                             strength: dict[str, float], path: Path) -> None:
    """Split quality against the share of the reward the lane preference carries."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = frame.set_index("variant").loc[list(strength)]
    share = [preference_share(data, c) for c in strength.values()]
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    ax.plot(share, rows["pearson_specific"], "o-", label="pearson_specific")
    ax.plot(share, rows["pearson_general"] / rows["ceiling_pearson_general"], "s-",
            label="pearson_general / ceiling")
    ax.plot(share, rows["lane_bias"] / rows["pooled_lane_bias"], "^-",
            label="lane_bias / pooled_lane_bias")
    for x, c in zip(share, strength.values(), strict=True):
        ax.annotate(f"lane coef {c}", (x, 0.02), fontsize=7, ha="center")
    ax.set_xscale("log")
    ax.set_xlabel("share of R_p's variance carried by the lane preference")
    ax.set_ylim(0, 1.2)
    ax.axhline(0.8, color="k", ls=":", lw=0.8)
    ax.legend(fontsize=8)
    write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def _row(name: str, preset: str, b: dict[str, Any]) -> dict[str, Any]:
    keys = ("pearson_general", "pearson_general_worst", "ceiling_pearson_general",
            "pearson_reconstruction", "pearson_specific", "pearson_specific_worst",
            "lane_bias", "lane_bias_worst", "pooled_lane_bias", "collision_gap",
            "collision_gap_truth", "collision_gap_ceiling", "general_offset")
    epochs = [r["epochs_run"] for r in b["per_seed"]]
    return {"variant": name, "preset": preset, **{k: b.get(k) for k in keys},
            "epochs_run": float(np.mean(epochs)), "train_rows": b.get("train_rows")}


def plot(frame: pd.DataFrame, path: Path, title: str) -> None:
    """Bars per variant: r_g / ceiling, r_s, lane_bias (with the pooled reference)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(16, 0.35 * len(frame) + 1.5), sharey=True,
                             constrained_layout=True)
    y = np.arange(len(frame))
    axes[0].barh(y, frame["pearson_general"] / frame["ceiling_pearson_general"],
                 color="tab:blue")
    axes[0].axvline(0.95, color="k", ls="--", lw=0.8)
    axes[0].set_title("pearson_general / ceiling (target >= 0.95)", fontsize=9)
    axes[1].barh(y, frame["pearson_specific"], color="tab:green")
    axes[1].axvline(0.8, color="k", ls="--", lw=0.8)
    axes[1].set_title("pearson_specific (target >= 0.8)", fontsize=9)
    axes[2].barh(y - 0.2, frame["lane_bias"], height=0.4, color="tab:orange", label="GRID R_g")
    axes[2].barh(y + 0.2, frame["pooled_lane_bias"], height=0.4, color="0.7", label="pooled")
    axes[2].axvline(0.2, color="k", ls="--", lw=0.8)
    axes[2].set_title("lane_bias (target <= 0.2, < pooled / 2)", fontsize=9)
    axes[2].legend(fontsize=7)
    axes[3].barh(y - 0.2, frame["collision_gap"], height=0.4, color="tab:red", label="GRID R_g")
    axes[3].barh(y + 0.2, frame["collision_gap_ceiling"], height=0.4, color="0.7",
                 label="ceiling")
    axes[3].axvline(0.0, color="k", lw=0.8)
    axes[3].set_title("collision_gap (target < 0)", fontsize=9)
    axes[3].legend(fontsize=7)
    axes[0].set_yticks(y, frame["variant"], fontsize=8)
    axes[0].invert_yaxis()
    fig.suptitle(title, fontsize=9)
    write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


def main(argv: list[str] | None = None) -> pd.DataFrame:
    """Parse Hydra-style overrides and run the study."""
    args = sys.argv[1:] if argv is None else argv
    conf_dir = str(Path(__file__).resolve().parents[1] / "conf")
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=conf_dir, version_base="1.3"):
        node = compose(config_name="grid_sensitivity", overrides=args)
    cfg: SensitivityConfig = OmegaConf.to_object(node)  # type: ignore[assignment]
    print(json.dumps({k: v for k, v in asdict(cfg).items()}, default=str))
    return run(cfg)


if __name__ == "__main__":
    main()
