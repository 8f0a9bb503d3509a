"""Stage ``evaluate`` (last): every policy the run produced, and the built-in references
(``evaluate.references``), in BOTH simulators whichever trained it, on the same number of
evaluation seeds in each, disjoint from every training and recording seed, in each mode
of ``evaluate.modes`` (greedy and sampled). Writes ``results.parquet`` (one row per
policy, simulator, mode, seed and vehicle), ``results.md`` and ``metrics.json`` (the
aggregates)."""

from __future__ import annotations

from typing import Any

from sumo_grid import executor
from sumo_grid.atomic import write_text_atomic, write_with_atomic
from sumo_grid.pipeline import StageContext, stage
from sumo_grid.report.tables import headline_table
from sumo_grid.rl import training
from sumo_grid.rollout import both_simulators
from sumo_grid.rollout.catalogue import discover
from sumo_grid.rollout.evaluation import env_overrides
from sumo_grid.rollout.modes import eval_modes
from sumo_grid.scenario import load_scenario
from sumo_grid.seeding import evaluation_seeds
from sumo_grid.stages import demonstrators
from sumo_grid.study import methods


@stage("evaluate", inputs=("scenario", "simulator", "backend", "seed", "evaluate"),
       after=methods.training_stages)
def run(ctx: StageContext) -> dict[str, Any]:
    """Evaluate what the run produced; skip (and name) what it did not."""
    cfg, ecfg = ctx.cfg, ctx.cfg.evaluate
    scenario = load_scenario(cfg.scenario)
    entries, skipped = discover(ctx.run_dir, list(scenario.agent_names), str(cfg.simulator),
                                list(ecfg.references), demonstrators.ippo_off(cfg))
    for line in skipped:
        print(f"evaluate: skipped {line}")
    simulators = list(ecfg.simulators)
    duration = float(ecfg.duration) if ecfg.duration is not None else None
    overrides = {sim: env_overrides(cfg, sim, duration) for sim in simulators}
    plan = both_simulators.Plan(
        scenario=str(cfg.scenario), simulators=simulators,
        seeds={s: evaluation_seeds(int(cfg.seed), int(ecfg.episodes)) for s in simulators},
        overrides=overrides, n_envs=training.n_processes(ecfg.n_envs),
        executor=executor.from_config(cfg),
        modes=eval_modes(cfg), single_vehicle=bool(ecfg.single_vehicle),
        progress=bool(cfg.progress))
    results, work = both_simulators.evaluate(entries, plan)
    write_with_atomic(ctx.dir / "results.parquet",
                      lambda tmp: results.to_parquet(tmp, index=False))
    aggregates = both_simulators.aggregate(results, work["scenarios"]) if len(results) else {
        "policies": {}, "methods": {}}
    table = headline_table(aggregates["policies"], simulators, plan.modes)
    # A method this run did not train is named, never left out in silence.
    table += "".join(f"\n\nNot evaluated: {line}" for line in skipped + work["not_loaded"])
    write_text_atomic(ctx.dir / "results.md", table + "\n")
    print(table)
    return {**aggregates, "seeds": plan.seeds, "skipped": skipped + work["not_loaded"],
            "evaluated": sorted(results["policy"].unique()) if len(results) else [],
            "wall_s": work["wall_s"], "modes": plan.modes,
            "rows": len(results), "scenario": {"name": scenario.name,
                                               "version": scenario.version}}
