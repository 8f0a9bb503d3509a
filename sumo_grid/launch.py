"""What running a configured study takes, shared by the command line (``run.py``) and
its sweeps (``sweep.py``): composing the typed config from overrides (``compose``),
refusing a config that cannot run before any work (``check``), running it into its run
folder (``run``) and the one ``error:`` line of a failure (``error_text``)."""

from __future__ import annotations

import hashlib
import json
import re
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

LAUNCHERS = ("process", "ray")
"""How a sweep's runs start (``launcher=``; ``sumo_grid.sweep``)."""


class UsageError(ValueError):
    """A bad command line: unknown key, wrong type, bad value."""


def compose(overrides: list[str], resolve: bool = True) -> DictConfig:
    """Compose the typed config with ``overrides``; raise ``UsageError`` on any mistake."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from sumo_grid.conf.schema import register

    register()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module="sumo_grid.conf", version_base="1.3"):
            cfg = hydra_compose(config_name="config", overrides=quote_values(overrides),
                                return_hydra_config=True)
        budget = cfg.hydra.runtime.choices.budget
        with open_dict(cfg):
            del cfg["hydra"]
        cfg.budget = budget  # the record of the preset this run was composed with
        if resolve:
            OmegaConf.resolve(cfg)
    except (HydraException, OmegaConfBaseException) as err:
        raise UsageError(hydra_error_line(err, tuple(overrides))) from None
    return cfg


def quote_values(overrides: list[str]) -> list[str]:
    """Quote a plain value that holds ``=`` (``out=runs/lr=0.1``), which Hydra's grammar
    takes for a second assignment; a value with quotes, brackets or commas (a sweep) is
    left for Hydra, whose error then names the key (``hydra_error_line``)."""
    quoted = []
    for ov in overrides:
        key, sep, value = ov.partition("=")
        if sep and "=" in value and not any(c in value for c in "'\"[]{}(),\\ "):
            ov = f"{key}='{value}'"
        quoted.append(ov)
    return quoted


def hydra_error_line(err: BaseException, overrides: tuple[str, ...] = ()) -> str:
    """Hydra/OmegaConf errors span several lines and carry internals; keep what helps."""
    parts = [str(err)]
    cause = err.__cause__ or err.__context__
    if cause is not None and str(cause) not in parts[0]:
        parts.append(str(cause))
    text = " ".join(" ".join(p.split()) for p in parts)
    unknown = re.search(r"Could not override '([^']+)'", text)
    if unknown and "reference_type=Dict" in text:  # a new key of a free-form dict
        key = unknown.group(1)
        value = next((o.split("=", 1)[1] for o in overrides if o.startswith(f"{key}=")), "...")
        return (f"'{key}' is a new key of a dictionary. Fix: add it with a leading plus, "
                f"+{key}={value}")
    if unknown and "not in" in text:
        key = unknown.group(1)
        return (f"unknown key '{key}'. Fix: check its spelling; every key is listed in "
                "sumo_grid/conf/schema.py (python -m sumo_grid.run --help)")
    missing = re.search(r"Could not find '([^'/]+)/([^']+)' Available options in '[^']+': "
                        r"([^\n]*?)(?: Config search path|$)", text)
    if missing:
        group, name, options = missing.groups()
        return (f"{group}={name}: no such preset. Fix: use one of {', '.join(options.split())} "
                f"(sumo_grid/conf/{group}/)")
    if "mismatched input '='" in text or "extraneous input '='" in text:
        bad = next((o for o in overrides if o.partition("=")[2].count("=")), None)
        if bad is not None:
            key, _, value = bad.partition("=")
            return (f"{bad}: the value of '{key}' holds '=', which Hydra reads as a second "
                    f"assignment. Fix: quote the value, \"{key}='{value}'\"")
    text = re.split(r" full_key:| object_type=| Config search path:", text)[0]
    return text


def check(cfg: DictConfig) -> Any:
    """Refuse a config that cannot run (stages, simulator, executor, scenario) before any
    work starts; return its scenario. Imports only what the checks read: a refused config
    costs no torch, pandas or scipy (the stages import them when they run)."""
    from sumo_grid.envs import SIMULATORS
    from sumo_grid.executor import from_config
    from sumo_grid.pipeline import check_names
    from sumo_grid.rollout.modes import eval_modes
    from sumo_grid.scenario import load_scenario
    from sumo_grid.study.layout import STAGE_ORDER

    try:  # the layout's stage names, which are the registered stages' (sumo_grid.stages)
        check_names(list(cfg.stages), STAGE_ORDER)
    except KeyError as err:
        raise UsageError(err.args[0]) from None
    if cfg.simulator not in SIMULATORS:
        raise UsageError(f"simulator={cfg.simulator}: use {' or '.join(SIMULATORS)}")
    try:
        check_choices(cfg)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if cfg.launcher not in LAUNCHERS:
        raise UsageError(f"launcher={cfg.launcher}: use {' or '.join(LAUNCHERS)}")
    if cfg.launcher == "ray":
        from sumo_grid.executor import ray_module

        ray_module("launcher=ray", "launcher=process")
    if cfg.sweep_jobs is not None and cfg.sweep_jobs < 1:
        raise UsageError(f"sweep_jobs={cfg.sweep_jobs}: use 1 or more (or null: one per CPU)")
    from_config(cfg)
    try:
        eval_modes(cfg)
    except ValueError as err:
        raise UsageError(str(err)) from None
    return load_scenario(cfg.scenario)


def check_choices(cfg: Any) -> None:
    """Refuse a value outside its key's choices (``grid.reward_range``,
    ``record.demonstrators`` and ``record.epsilons``, ``generalist.controls``, described
    in ``sumo_grid/conf/schema.py``) with a ``ValueError`` naming the key, the value,
    the choices and the remedy; ``check`` turns it into the command line's one-line
    error before any work starts."""
    from sumo_grid.conf.schema import baseline_methods, generalist_controls
    from sumo_grid.grid.rescaling import REWARD_RANGES

    value = OmegaConf.select(cfg, "grid.reward_range")
    if value not in REWARD_RANGES:
        choices = " or ".join(f"{k} ({list(v)})" for k, v in REWARD_RANGES.items())
        raise ValueError(f"grid.reward_range={value}: not a reward range. Fix: use {choices}")
    from sumo_grid.policies.drivers import check_demonstrators

    check_demonstrators(OmegaConf.select(cfg, "record.demonstrators"),
                        list(OmegaConf.select(cfg, "record.epsilons") or []))
    for key, valid, what in (("generalist.controls", generalist_controls(), "a control"),
                             ("baselines.methods", baseline_methods(), "a baseline")):
        chosen = list(OmegaConf.select(cfg, key) or [])
        unknown = [c for c in chosen if c not in valid]
        if unknown:
            raise ValueError(f"{key}={chosen}: {', '.join(map(str, unknown))} not {what}. "
                             f"Fix: choose from {valid} ([] for none)")


def run(cfg: DictConfig) -> dict:
    """Run the configured stages into ``cfg.out``; return their metrics."""
    import sumo_grid.stages  # noqa: F401  (registers the stages; ``check`` does not)
    from sumo_grid.atomic import write_json_atomic, write_text_atomic
    from sumo_grid.console import show_progress
    from sumo_grid.pipeline import run_stages
    from sumo_grid.provenance import provenance
    from sumo_grid.scenario.loader import describe
    from sumo_grid.scenario.population import population_csv
    from sumo_grid.seeding import seed_everything
    from sumo_grid.study.layout import RunLayout
    from sumo_grid.study.run_lock import hold_run_lock

    scenario = check(cfg)  # fail before any work on a bad config or scenario
    if cfg.bundles and not cfg.force and not cfg.stages:
        done = current_bundle(cfg)
        if done is not None:  # a study's record already holds this run
            print(f"[bundle] {done} holds this configuration's finished run; not rerun")
            return {}
    cfg.progress = show_progress(cfg.progress)  # null: bars only on a terminal
    seed_everything(cfg.seed)
    run_dir = Path(cfg.out)
    config = OmegaConf.to_container(cfg, resolve=True)
    digest = hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode())
    with hold_run_lock(run_dir, digest.hexdigest()[:16]):  # one writer per run folder
        write_json_atomic(RunLayout(run_dir).run_json, {
            "config": config,
            "scenario": describe(scenario),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "provenance": provenance(),
        })
        # The resolved population (drawn preferences included), one row per agent.
        write_text_atomic(RunLayout(run_dir).population_csv,
                          population_csv(scenario.population.agents))
        results = run_stages(cfg, run_dir, list(cfg.stages), force=cfg.force)
        if "evaluate" in results:  # the study's end: its bundle, headline and own report
            from sumo_grid.report.run_report import finish_run
            from sumo_grid.study.bundle import publish, size, write_bundle

            bundle = write_bundle(run_dir)
            print(f"[bundle] {bundle} ({size(bundle) / 1e6:.2f} MB)")
            if cfg.bundles:
                print(f"[bundle] copied to {publish(run_dir, Path(cfg.bundles) / run_dir.name)}")
            print(finish_run(run_dir))
    return results


def error_text(err: BaseException) -> str:
    """The CLI's one ``error:`` line for a failure (the exception's type named unless it is
    a usage, scenario, executor, artefact, run-lock, stale-upstream, full-disk or
    evaluate-command error, whose text says all)."""
    from sumo_grid.atomic import DiskFullError
    from sumo_grid.evaluation_command import CommandError
    from sumo_grid.executor import ExecutorError
    from sumo_grid.integrity import ArtifactError
    from sumo_grid.pipeline import StaleUpstreamError
    from sumo_grid.policies.source import PolicySourceError
    from sumo_grid.scenario import ScenarioError
    from sumo_grid.study.run_lock import RunLockedError

    plain = isinstance(err, ScenarioError | UsageError | ExecutorError | ArtifactError
                       | RunLockedError | StaleUpstreamError | DiskFullError
                       | CommandError | PolicySourceError)
    kind = "" if plain else f"{type(err).__name__}: "
    return f"error: {kind}{' '.join(str(err).split())}"


def config_prints(cfg: Any) -> dict[str, str]:
    """The fingerprints a finished run of ``cfg`` holds for its stages (those the
    configuration turns off have none), as a bundle's manifest records them. Here, not in
    ``study.bundle``: only the stages layer reads the pipeline."""
    import sumo_grid.stages  # noqa: F401  (registers the stages)
    from sumo_grid.pipeline import OFF, stage_prints

    return {k: v for k, v in stage_prints(cfg).items() if v != OFF}


def current_bundle(cfg: Any) -> Path | None:
    """A whole bundle made by exactly this configuration, or None: the published one
    (``bundles=DIR``: ``DIR/<run>``) first, then the run folder's own."""
    from sumo_grid.study.bundle import FOLDER, matches

    prints = config_prints(cfg)
    out = Path(str(cfg.out))
    places = [out / FOLDER]
    if cfg.get("bundles"):
        places.insert(0, Path(str(cfg.bundles)) / out.name)
    return next((p for p in places if matches(p, prints)), None)
