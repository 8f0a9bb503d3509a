"""``python -m sumo_grid.run scenario=4lane [key=value ...]``: the whole pipeline.

Hydra-style overrides against a typed config (``sumo_grid/conf/schema.py``); ``-m`` sweeps
comma-separated values (``-m seed=0,1,2``), whose runs go at once, one process or Ray task
each (``sumo_grid/sweep.py``). Each stage writes into ``out/<stage>/`` and is
skipped when its inputs have not changed; ``stages=[rollout]`` runs only the named ones.
Errors print one line and exit non-zero; set HYDRA_FULL_ERROR=1 for the traceback.
"""

from __future__ import annotations

import itertools
import os
import sys

from omegaconf import OmegaConf

from sumo_grid.launch import (  # noqa: F401  (re-exported: the command line's API)
    UsageError,
    check,
    check_choices,
    compose,
    error_text,
    hydra_error_line,
    quote_values,
    run,
)

USAGE = """usage: sumo-grid [-m] [--cfg job] [key=value ...]   (or: python -m sumo_grid.run ...)
       sumo-grid validate FILE...       check scenario files without running them
       sumo-grid list                   the shipped scenarios and networks
       sumo-grid build-networks [NAME]  netconvert the plain-XML network sources (--help)
       sumo-grid evaluate POLICY...     score policies in both simulators (--help)

Runs the study's stages into out/<stage>/; a stage whose inputs have not changed is skipped.

options:
  -h, --help      this reference (every key below comes from sumo_grid/conf/schema.py)
  -m, --multirun  sweep comma-separated values, e.g. -m seed=0,1,2 (runs at once:
                  sweep_jobs=N, executor=ray; each run's output in its run.log)
  --cfg job       print the resolved config (YAML) of each job and exit
Errors print one line and exit 2; HYDRA_FULL_ERROR=1 shows the traceback."""


def expand_sweeps(overrides: list[str]) -> list[list[str]]:
    """Cartesian product of comma-separated override values (Hydra's sweep syntax)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parser = OverridesParser.create()
    try:
        parsed = parser.parse_overrides(quote_values(overrides))
    except HydraException as err:
        raise UsageError(hydra_error_line(err, tuple(overrides))) from None
    choices = []
    for ov in parsed:
        if ov.is_sweep_override():
            key = ov.get_key_element()
            choices.append([f"{key}={v}" for v in ov.sweep_string_iterator()])
        else:
            choices.append([ov.input_line])
    return [list(c) for c in itertools.product(*choices)]


def help_text() -> str:
    """``--help``: usage, config groups, stages, and every key with its docstring."""
    from sumo_grid.conf.reference import reference
    from sumo_grid.conf.schema import RunConfig
    from sumo_grid.pipeline import stage_summaries
    from sumo_grid.study.layout import STAGE_ORDER

    stages = stage_summaries(STAGE_ORDER)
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
    from sumo_grid.signals import EXIT_CODE, Terminated, end_on_sigterm

    survive_closed_pipe()
    end_on_sigterm()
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

        launched = any(str(c.launcher) == "ray" for c in cfgs)
        if launched or (multirun and len(runs_by_directory(cfgs)) > 1):
            return fan_out(jobs, cfgs)
        for job, cfg in zip(jobs, cfgs, strict=True):
            if multirun:
                print(f"== {' '.join(job)}")
            run(cfg)
    except KeyboardInterrupt as err:
        how = "terminated (SIGTERM)" if isinstance(err, Terminated) else "interrupted"
        error_line(f"{how}: finished stages are kept; rerun the same command to resume")
        return EXIT_CODE if isinstance(err, Terminated) else 130
    except Exception as err:  # the CLI's contract: one line, no traceback
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        error_line(error_text(err))  # never after a bar
        return 2
    return 0


SUBCOMMANDS = ("validate", "list", "build-networks", "evaluate")


def subcommand(name: str, argv: list[str]) -> int:
    """``sumo-grid validate|list|build-networks ...`` (``sumo_grid.authoring``) and
    ``sumo-grid evaluate ...`` (``sumo_grid.evaluation_command``)."""
    from sumo_grid import authoring
    from sumo_grid.console import error_line

    try:
        if name == "evaluate":
            from sumo_grid import evaluation_command

            return evaluation_command.main(argv)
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


if __name__ == "__main__":
    sys.exit(main())
