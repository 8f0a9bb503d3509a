"""Stage ``grid``: fit GRID to the run's recordings, judge the split on held-out episodes
against the recorded ground truth, and save the best seed to ``DIR/grid/model``
(``GeneralReward.from_file(DIR/grid/model)``; figures: ``sumo_grid.grid.diagnostics``)."""

from __future__ import annotations

from typing import Any

import numpy as np
from omegaconf import OmegaConf

from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.grid import GridConfig, GridDataset, load_preset, save
from sumo_grid.grid.assessment import assess, diagnostics_markdown
from sumo_grid.grid.diagnostics import embedding_spread, plot_diagnostics, state_overlap
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.study.layout import RunLayout


@stage("grid", inputs=("seed", "grid"), after=("record",))
def run(ctx: StageContext) -> dict[str, Any]:
    """Fit every preset on every GRID seed; save the chosen preset's best seed."""
    cfg, gcfg = ctx.cfg, ctx.cfg.grid
    data = GridDataset.from_recordings(ctx.upstream("record"), checkpoints=gcfg.checkpoints)
    split_seed = int(cfg.seed if gcfg.split_seed is None else gcfg.split_seed)
    fit_rows, held_rows = data.split(float(gcfg.held_out), split_seed)
    train, held = data.subset(fit_rows), data.subset(held_rows)
    split = _split_record(data, held_rows, split_seed, float(gcfg.held_out))
    write_json_atomic(ctx.dir / "split.json", split)

    overrides = OmegaConf.to_container(gcfg.overrides, resolve=True) if gcfg.overrides else {}
    presets = list(dict.fromkeys([str(gcfg.preset), *[str(p) for p in gcfg.compare]]))
    blocks: dict[str, dict[str, Any]] = {}
    kept = None
    for name in presets:
        configs = [_config(name, s, overrides, cfg, ctx) for s in gcfg.seeds]
        block, best, ceiling = assess(train, held, configs, bool(gcfg.references))
        blocks[name] = block
        if name == gcfg.preset:
            kept = best, ceiling
    assert kept is not None
    fitted, ceiling = kept
    fitted.extra = {"preset": str(gcfg.preset), "seed": blocks[gcfg.preset]["kept_seed"],
                    "split": {k: v for k, v in split.items() if k != "held_out_episodes"},
                    "recordings": str(RunLayout(ctx.run_dir).recordings)}
    save(fitted, RunLayout(ctx.run_dir).grid_model)
    plots = []
    if gcfg.plots:
        title = f"{gcfg.preset}, seed {fitted.extra['seed']}, held-out episodes"
        plots = [p.name for p in plot_diagnostics(fitted, held, ctx.dir, title, ceiling)]
    overlap = state_overlap(data)
    spread = embedding_spread(fitted, data)
    top = {k: v for k, v in blocks[gcfg.preset].items() if k != "per_seed"}
    metrics = {
        "preset": str(gcfg.preset),
        **top,
        "state_overlap": {str(k): v for k, v in overlap.items()},
        "embedding_spread": spread,
        "presets": blocks,
        "split": {k: v for k, v in split.items() if k != "held_out_episodes"},
        "model": "grid/model",
        "plots": plots,
    }
    write_text_atomic(ctx.dir / "diagnostics.md",
                      diagnostics_markdown(metrics) + _spread_markdown(spread))
    return metrics


def _split_record(data: GridDataset, held_rows: np.ndarray, seed: int, fraction: float
                  ) -> dict[str, Any]:
    rows = data.rows
    episodes = rows[["simulator", "checkpoint", "episode"]].drop_duplicates()
    held = rows.iloc[held_rows][["simulator", "checkpoint", "episode"]].drop_duplicates()
    return {"seed": seed, "held_out_fraction": fraction, "episodes": len(episodes),
            "held_out_episodes_n": len(held), "rows": len(data),
            "held_out_rows": len(held_rows),
            "held_out_episodes": held.sort_values(list(held.columns)).to_dict("records")}


def _config(name: str, seed: int, overrides: dict[str, Any], cfg, ctx: StageContext
            ) -> GridConfig:
    extra = {**overrides, "seed": int(seed), "progress": bool(cfg.progress),
             "log_dir": str(ctx.dir / "tb" / f"{name}-seed{seed}")}
    return load_preset(name, extra)


def _spread_markdown(spread: dict[str, Any]) -> str:
    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    lines = ["\n## Agent embeddings w_p by preference (saved seed)\n",
             f"Within-group spread {f(spread['within'])}, between-group {f(spread['between'])}, "
             f"ratio {f(spread['ratio'])} (random regroupings: median {f(spread['null_ratio'])},"
             f" p = {f(spread['p_value'])}); nearest own-group centroid for "
             f"{f(spread['nearest_own'])} of the agents.\n",
             "| group | agents | w_p |", "|---|---|---|"]
    for key, agents in spread["groups"].items():
        values = "; ".join(" ".join(f"{v:+.3f}" for v in spread["embeddings"][a])
                           for a in agents)
        lines.append(f"| {key} | {', '.join(agents)} | {values} |")
    return "\n".join(lines) + "\n"
