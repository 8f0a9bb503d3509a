"""Stage ``grid``: fit GRID to the run's recordings, judge the split on held-out episodes
against the recorded ground truth, and save the best seed to ``DIR/grid/model``
(``GeneralReward.from_file(DIR/grid/model)``; figures: ``sumo_grid.grid.diagnostics``).

Beside it, for the generalist stage's controls: the two (s, a) references (R_g's network
fitted alone to the true general reward, ``ceiling``, and to R_p without agent identity,
``pooled``) as model folders of the same format (``RunLayout.reference_model``), and the
true general reward's range map (``RunLayout.oracle_reward``). Every map (GRID's, the
references', the oracle's) is fitted on its own training-row values and put on
``grid.reward_range``; ``diagnostics.md`` says what that range pays for
(``sumo_grid.grid.reward_range``)."""

from __future__ import annotations

import shutil
from typing import Any

import numpy as np
from omegaconf import OmegaConf

from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.grid import FittedGrid, GeneralReward, GridConfig, GridDataset, load_preset, save
from sumo_grid.grid.assessment import assess, diagnostics_markdown
from sumo_grid.grid.diagnostics import decompose, state_overlap
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.plots import plot_diagnostics
from sumo_grid.grid.rescaling import REWARD_RANGES, Rescaling
from sumo_grid.grid.reward_range import range_figures, range_markdown, speed_bands
from sumo_grid.grid.spread import embedding_spread
from sumo_grid.grid.true_general import TrueGeneralReward
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.scenario import load_scenario
from sumo_grid.scenario.model import GENERAL_COMPONENTS
from sumo_grid.study.layout import RunLayout, reference_models

RESUME = "resume"
"""The stage folder's sub-folder of the fits' loop states while the stage is under way
(``GridConfig.resume_path``): an interrupted stage resumes each fit where it stopped."""


@stage("grid", inputs=("scenario", "seed", "grid", "ippo", "record"), after=("record",))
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
        block, best, references = assess(train, held, configs, bool(gcfg.references))
        blocks[name] = block
        if name == gcfg.preset:
            kept = best, references, configs[0]
    assert kept is not None
    fitted, references, first = kept
    layout = RunLayout(ctx.run_dir)
    reward_range = str(gcfg.reward_range)
    fitted.rescaling = fitted.rescaling.with_range(reward_range)
    split_facts = {k: v for k, v in split.items() if k != "held_out_episodes"}
    fitted.extra = {"preset": str(gcfg.preset), "seed": blocks[gcfg.preset]["kept_seed"],
                    "split": split_facts, "recordings": str(layout.recordings)}
    save(fitted, layout.grid_model)
    scenario = load_scenario(str(cfg.scenario))
    rewards = {"GRID": GeneralReward(fitted)}
    # The references and the oracle: maps fitted on the rows the references trained on.
    inner = train.subset(train.split(first.val_fraction, first.seed)[0])
    percentiles = tuple(first.rescale_percentiles)
    oracle = TrueGeneralReward.fit(TrueGeneralReward.of_scenario(scenario),
                                   _components(inner), percentiles, reward_range)
    oracle.save(layout.oracle_reward)
    rewards["oracle"] = oracle
    saved = {}
    for name in reference_models():
        folder = layout.reference_model(name)
        if name not in references:  # not fitted: no stale folder for a control to use
            shutil.rmtree(folder, ignore_errors=True)
            continue
        ref = _reference(references[name], inner, percentiles, reward_range,
                         {"reference": name, "preset": str(gcfg.preset),
                          "split": split_facts, "recordings": str(layout.recordings)})
        save(ref, folder)
        rewards[name] = GeneralReward(ref)
        saved[name] = layout.relative(folder)
    plots = []
    if gcfg.plots:
        title = f"{gcfg.preset}, seed {fitted.extra['seed']}, held-out episodes"
        plots = [p.name for p in plot_diagnostics(fitted, held, ctx.dir, title,
                                                  references.get("ceiling"))]
    range_block = _range_block(data, rewards, scenario, cfg, reward_range)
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
        "references": saved,
        "oracle_reward": layout.relative(layout.oracle_reward),
        "reward_range": range_block,
        "plots": plots,
    }
    write_text_atomic(ctx.dir / "diagnostics.md",
                      diagnostics_markdown(metrics) + _spread_markdown(spread)
                      + range_markdown(reward_range, range_block["bounds"],
                                       range_block["gamma"], range_block["horizon"],
                                       range_block["figures"]))
    shutil.rmtree(ctx.dir / RESUME, ignore_errors=True)  # the fits are done: their states go
    return metrics


def _components(data: GridDataset) -> dict[str, np.ndarray]:
    """The recorded unweighted general components of ``data``'s rows."""
    return {k: data.rows[f"rc_{k}"].to_numpy(np.float64) for k in GENERAL_COMPONENTS}


def _reference(model: GridModel, inner: GridDataset, percentiles: tuple[float, ...],
               reward_range: str, extra: dict[str, Any]) -> FittedGrid:
    """A reference model with its own range map, fitted on its training-row outputs."""
    rescaling = Rescaling.fit(decompose(model, inner)["general"], percentiles,  # type: ignore[arg-type]
                              reward_range)
    return FittedGrid(model=model, rescaling=rescaling, extra=extra)


def _range_block(data: GridDataset, rewards: dict[str, Any], scenario, cfg, reward_range: str
                 ) -> dict[str, Any]:
    """``grid.reward_range``'s figures (``sumo_grid.grid.reward_range``) of every reward a
    generalist trains on, over every recorded row. gamma: the generalists' PPO discount
    (``ippo.gamma``: the generalist stage does not override it); the horizon: the recorded
    episode in decisions (``record.duration`` or the scenario's)."""
    gamma = float(cfg.ippo.gamma)
    duration = cfg.record.duration or scenario.timing.duration
    horizon = max(1, round(float(duration) / scenario.timing.decision_period))
    bands = speed_bands(scenario.reward.speed_min, scenario.reward.speed_max)
    values = {name: (r(_components(data)) if isinstance(r, TrueGeneralReward)
                     else r(data.s, data.a)) for name, r in rewards.items()}
    return {"name": reward_range, "bounds": list(REWARD_RANGES[reward_range]),
            "gamma": gamma, "horizon": horizon,
            "figures": {name: range_figures(v, data.rows, bands, gamma, horizon)
                        for name, v in values.items()}}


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
             "log_dir": str(ctx.dir / "tb" / f"{name}-seed{seed}"),
             "resume_path": str(ctx.dir / RESUME / f"{name}-seed{seed}.pt")}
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
