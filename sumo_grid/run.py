"""``python -m sumo_grid.run scenario=4lane [key=value ...]``: the whole pipeline.

Hydra-style overrides against a typed config (``sumo_grid/conf/schema.py``); ``-m`` sweeps
comma-separated values (``-m seed=0,1,2``), whose runs go at once, one process or Ray task
each (``sumo_grid/sweep.py``). Each stage writes into ``out/<stage>/`` and is
skipped when its inputs have not changed; ``stages=[rollout]`` runs only the named ones.
Errors print one line and exit non-zero; set HYDRA_FULL_ERROR=1 for the traceback.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import sys
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf, open_dict

USAGE = """usage: sumo-grid [-m] [--cfg job] [key=value ...]   (or: python -m sumo_grid.run ...)
       sumo-grid validate FILE...       check scenario files without running them
       sumo-grid list                   the shipped scenarios and networks
       sumo-grid build-networks [NAME]  netconvert the plain-XML network sources (--help)

Runs the study's stages into out/<stage>/; a stage whose inputs have not changed is skipped.

options:
  -h, --help      this reference (every key below comes from sumo_grid/conf/schema.py)
  -m, --multirun  sweep comma-separated values, e.g. -m seed=0,1,2 (runs at once:
                  sweep_jobs=N, executor=ray; each run's output in its run.log)
  --cfg job       print the resolved config (YAML) of each job and exit
Errors print one line and exit 2; HYDRA_FULL_ERROR=1 shows the traceback."""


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
        raise UsageError(_one_line(err, tuple(overrides))) from None
    return cfg


def quote_values(overrides: list[str]) -> list[str]:
    """Quote a plain value that holds ``=`` (``out=runs/lr=0.1``), which Hydra's grammar
    takes for a second assignment; a value with quotes, brackets or commas (a sweep) is
    left for Hydra, whose error then names the key (``_one_line``)."""
    quoted = []
    for ov in overrides:
        key, sep, value = ov.partition("=")
        if sep and "=" in value and not any(c in value for c in "'\"[]{}(),\\ "):
            ov = f"{key}='{value}'"
        quoted.append(ov)
    return quoted


def _one_line(err: BaseException, overrides: tuple[str, ...] = ()) -> str:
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


def expand_sweeps(overrides: list[str]) -> list[list[str]]:
    """Cartesian product of comma-separated override values (Hydra's sweep syntax)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(quote_values(overrides))
    except HydraException as err:
        raise UsageError(_one_line(err, tuple(overrides))) from None
    choices = []
    for ov in parsed:
        if ov.is_sweep_override():
            key = ov.get_key_element()
            choices.append([f"{key}={v}" for v in ov.sweep_string_iterator()])
        else:
            choices.append([ov.input_line])
    return [list(c) for c in itertools.product(*choices)]


def check(cfg: DictConfig) -> Any:
    """Refuse a config that cannot run (stages, simulator, executor, scenario) before any
    work starts; return its scenario."""
    import sumo_grid.stages  # noqa: F401  (registers the stages)
    from sumo_grid.envs import SIMULATORS
    from sumo_grid.executor import from_config
    from sumo_grid.pipeline import select
    from sumo_grid.rollout.evaluation import eval_modes
    from sumo_grid.scenario import load_scenario

    try:
        select(list(cfg.stages))
    except KeyError as err:
        raise UsageError(err.args[0]) from None
    if cfg.simulator not in SIMULATORS:
        raise UsageError(f"simulator={cfg.simulator}: use {' or '.join(SIMULATORS)}")
    try:
        check_choices(cfg)
    except ValueError as err:
        raise UsageError(str(err)) from None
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
    from sumo_grid.atomic import write_json_atomic, write_text_atomic
    from sumo_grid.console import show_progress
    from sumo_grid.pipeline import run_stages
    from sumo_grid.provenance import provenance
    from sumo_grid.run_lock import hold_run_lock
    from sumo_grid.scenario.loader import describe
    from sumo_grid.scenario.population import population_csv
    from sumo_grid.seeding import seed_everything
    from sumo_grid.study.layout import RunLayout

    scenario = check(cfg)  # fail before any work on a bad config or scenario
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
        if "evaluate" in results:  # the study's end: the headline and the run's own report
            from sumo_grid.report.crosssim import finish_run

            print(finish_run(run_dir))
    return results


def help_text() -> str:
    """``--help``: usage, config groups, stages, and every key with its docstring."""
    import sumo_grid.stages  # noqa: F401  (registers the stages)
    from sumo_grid.conf.reference import reference
    from sumo_grid.conf.schema import RunConfig
    from sumo_grid.pipeline import STAGES

    stages = {name: (st.run.__doc__ or "").strip().split("\n")[0]
              for name, st in STAGES.items()}
    return f"{USAGE}\n\n{reference(RunConfig, compose([], resolve=False), stages)}"


def _cfg_flag(argv: list[str]) -> tuple[str | None, list[str]]:
    """Hydra's ``--cfg job`` / ``-c job`` / ``--cfg=job``: (what, the other arguments)."""
    rest, what = [], None
    args = iter(argv)
    for a in args:
        if a in ("--cfg", "-c"):
            what = next(args, "")
        elif a.startswith("--cfg="):
            what = a.split("=", 1)[1]
        else:
            rest.append(a)
    if what is not None and what != "job":
        raise UsageError(f"--cfg {what or '(nothing)'}: only --cfg job is supported (this "
                         "command composes Hydra's config API itself, so there is no "
                         "'hydra' section to print)")
    return what, rest


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, run, and turn every expected failure into one line."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from sumo_grid.console import error_line, survive_closed_pipe

    survive_closed_pipe()
    if argv and argv[0] in SUBCOMMANDS:
        return subcommand(argv[0], argv[1:])
    try:
        if any(a in ("-h", "--help") for a in argv):
            print(help_text())
            return 0
        show, argv = _cfg_flag(argv)
        multirun = any(a in ("-m", "--multirun") for a in argv)
        overrides = [a for a in argv if a not in ("-m", "--multirun")]
        jobs = expand_sweeps(overrides) if multirun else [overrides]
        if show:
            for job in jobs:
                if multirun:
                    print(f"== {' '.join(job)}")
                print(OmegaConf.to_yaml(compose(job)), end="")
            return 0
        cfgs = [compose(job) for job in jobs]  # every job's mistakes before any work
        for cfg in cfgs:
            check(cfg)
        from sumo_grid.sweep import fan_out, runs_by_directory

        if multirun and len(runs_by_directory(cfgs)) > 1:
            return fan_out(jobs, cfgs)
        for job, cfg in zip(jobs, cfgs, strict=True):
            if multirun:
                print(f"== {' '.join(job)}")
            run(cfg)
    except KeyboardInterrupt:
        print("interrupted: finished stages are kept; rerun the same command to resume",
              file=sys.stderr)
        return 130
    except Exception as err:  # the CLI's contract: one line, no traceback
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        error_line(error_text(err))  # never after a bar
        return 2
    return 0


SUBCOMMANDS = ("validate", "list", "build-networks")


def subcommand(name: str, argv: list[str]) -> int:
    """``sumo-grid validate|list|build-networks ...`` (``sumo_grid.authoring``)."""
    from sumo_grid import authoring
    from sumo_grid.console import error_line

    try:
        if name == "validate":
            return authoring.validate(argv)
        if name == "list":
            print(authoring.listing())
            return 0
        return authoring.build_networks(argv)
    except Exception as err:  # the CLI's contract: one line, no traceback
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        error_line(error_text(err))
        return 2


def error_text(err: BaseException) -> str:
    """The CLI's one ``error:`` line for a failure (the exception's type named unless it is
    a usage, scenario, executor, artefact, run-lock or stale-upstream error, whose text
    says all)."""
    from sumo_grid.executor import ExecutorError
    from sumo_grid.integrity import ArtifactError
    from sumo_grid.pipeline import StaleUpstreamError
    from sumo_grid.run_lock import RunLockedError
    from sumo_grid.scenario import ScenarioError

    plain = isinstance(err, ScenarioError | UsageError | ExecutorError | ArtifactError
                       | RunLockedError | StaleUpstreamError)
    kind = "" if plain else f"{type(err).__name__}: "
    return f"error: {kind}{' '.join(str(err).split())}"


if __name__ == "__main__":
    sys.exit(main())
