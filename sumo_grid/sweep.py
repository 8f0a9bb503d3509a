"""The runs of a ``-m`` sweep at once: each in a fresh process of this machine (the default),
or in a Ray task under ``executor=ray`` (on a local Ray instance or a cluster).

A run started here is the run started alone: its own fresh process (``spawn``; a Ray
worker that serves one task and exits), the config composed from the same overrides, its
own run directory, so a swept seed gives the same numbers as ``sumo-grid seed=N``. Runs
that write the same run directory (a sweep over a key the directory's name leaves out)
run one after another in the order given, as they did before the fan-out. Each run's
output goes to ``<run directory>/run.log``; this process prints one line as each run
starts and ends, failures as the CLI's one ``error:`` line.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

LOG = "run.log"
"""Each run's stdout and stderr, in its run directory."""


def runs_by_directory(cfgs: list[Any]) -> dict[str, list[int]]:
    """Job indices per run directory, in the order given (a directory's jobs run in turn)."""
    groups: dict[str, list[int]] = {}
    for i, cfg in enumerate(cfgs):
        groups.setdefault(str(cfg.out), []).append(i)
    return groups


def run_jobs(jobs: list[list[str]], out: str, cwd: str) -> list[str | None]:
    """Run ``jobs`` (override lists writing run directory ``out``) one after another from
    folder ``cwd`` (the sweep's, so relative paths mean what they mean alone), their
    output appended to ``out/run.log``; per job None, or its one-line error."""
    from sumo_grid.launch import compose, error_text, run

    if not Path(cwd).is_dir():  # a cluster node without the sweep's filesystem
        return [f"error: the sweep's folder {cwd} does not exist on this Ray node. Fix: "
                "start the sweep from a folder that every node shares"] * len(jobs)
    os.chdir(cwd)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    results: list[str | None] = []
    with open(folder / LOG, "a", buffering=1) as log:
        # The descriptors too: environment worker processes write there as well.
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        sys.stdout = sys.stderr = log
        for job in jobs:
            print(f"== {' '.join(job)}  ({time.strftime('%Y-%m-%dT%H:%M:%S%z')})")
            try:
                run(compose(job))
                results.append(None)
            except Exception as err:  # the CLI's contract: one line per failed run
                import traceback

                traceback.print_exc()  # the whole story stays in the run's log
                results.append(error_text(err))
            except KeyboardInterrupt:
                results.append("error: interrupted")
                break
    return results


def _process_runs(groups: list[tuple[list[list[str]], str]], parallel: int
                  ) -> Iterator[tuple[int, list[str | None] | BaseException]]:
    """(group index, its results or the failure) as each group finishes, in processes."""
    # One fresh process per group (max_tasks_per_child=1): nothing of one run (seeded
    # generators, libsumo) is left for the next.
    with ProcessPoolExecutor(max_workers=parallel, mp_context=mp.get_context("spawn"),
                             max_tasks_per_child=1) as pool:
        futures = {pool.submit(run_jobs, jobs, out, os.getcwd()): g
                   for g, (jobs, out) in enumerate(groups)}
        try:
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    err = fut.exception()
                    yield futures[fut], err if err is not None else fut.result()
        finally:
            for fut in futures:
                fut.cancel()


def _ray_runs(groups: list[tuple[list[list[str]], str]], parallel: int | None,
              executor: Any) -> Iterator[tuple[int, list[str | None] | BaseException]]:
    """The same as ``_process_runs`` with one Ray task per group (a worker used once)."""
    from sumo_grid.executor import connect

    ray = connect(executor)
    task = ray.remote(num_cpus=1, max_calls=1)(run_jobs)
    queue = list(enumerate(groups))
    running: dict[Any, int] = {}
    try:
        while queue or running:
            while queue and (parallel is None or len(running) < parallel):
                g, (jobs, out) = queue.pop(0)
                running[task.remote(jobs, out, os.getcwd())] = g
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                g = running.pop(ref)
                try:
                    yield g, ray.get(ref)
                except ray.exceptions.RayError as err:
                    yield g, err
    finally:
        for ref in running:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)


def fan_out(jobs: list[list[str]], cfgs: list[Any]) -> int:
    """Run a sweep's jobs (override lists, ``cfgs`` their composed configs) at once, on the
    first job's executor; 0 when every run succeeded, else 2."""
    from sumo_grid.console import error_line
    from sumo_grid.executor import from_config

    executor, first = from_config(cfgs[0]), cfgs[0]
    kinds = {str(c.executor) for c in cfgs}
    if len(kinds) > 1:
        from sumo_grid.launch import UsageError

        raise UsageError(f"a sweep runs on one executor, not {' and '.join(sorted(kinds))}. "
                         "Fix: give executor= once, outside the sweep")
    groups = [([jobs[i] for i in idx], out) for out, idx in runs_by_directory(cfgs).items()]
    limit = first.sweep_jobs
    parallel = int(limit) if limit else None
    where = "Ray tasks" if executor.is_ray else "processes"
    print(f"sweep: {len(jobs)} runs in {len(groups)} run directories, "
          f"{parallel or ('all' if executor.is_ray else os.cpu_count())} at once ({where}); "
          f"each run's output goes to its {LOG}")
    for jobs_, out in groups:
        for job in jobs_:
            print(f"== {' '.join(job)} -> {Path(out) / LOG}")
    started = time.perf_counter()
    stream = (_ray_runs(groups, parallel, executor) if executor.is_ray else
              _process_runs(groups, parallel or min(len(groups), os.cpu_count() or 1)))
    failed = 0
    for g, outcome in stream:
        jobs_, out = groups[g]
        if isinstance(outcome, BaseException):  # the process itself died
            outcome = [f"error: the run's {'task' if executor.is_ray else 'process'} died "
                       f"({type(outcome).__name__}); see {Path(out) / LOG}"] * len(jobs_)
        for job, err in zip(jobs_, outcome, strict=False):
            label = " ".join(job)
            if err is None:
                print(f"done {label}  ({time.perf_counter() - started:.0f} s)")
            else:
                failed += 1
                error_line(f"{err} [{label}; log: {Path(out) / LOG}]")
    return 2 if failed else 0
