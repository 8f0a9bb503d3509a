"""The runs of a ``-m`` sweep at once: each in a fresh process of this machine (the default),
in a Ray task under ``executor=ray`` (on a local Ray instance or a cluster), or, under
``launcher=ray``, each whole run a Ray task of a cluster that shares no filesystem.

A run started here is the run started alone: its own fresh process (``spawn``; a Ray
worker that serves one task and exits), the config composed from the same overrides, its
own run directory, so a swept seed gives the same numbers as ``sumo-grid seed=N``. Runs
that write the same run directory (a sweep over a key the directory's name leaves out)
run one after another in the order given, as they did before the fan-out. Each run's
output goes to ``<run directory>/run.log``; this process prints one line as each run
starts and ends, failures as the CLI's one ``error:`` line.

``launcher=ray``: each run is a task declaring the CPUs its environment workers take
(``launch_cpus``); its log is streamed here, each line led by the run's name; its bundle
(``sumo_grid.study.bundle``) comes back and is written into its run directory here. A node
without the sweep's folder runs it in a folder of its own. A run whose bundle here matches
its configuration is not submitted again, so rerunning a sweep submits only what is
missing; a failed run is named and the others finish.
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


def run_jobs(jobs: list[list[str]], out: str, cwd: str, stream: str | None = None
             ) -> list[str | None]:
    """Run ``jobs`` (override lists writing run directory ``out``) one after another from
    folder ``cwd`` (the sweep's, so relative paths mean what they mean alone), their
    output appended to ``out/run.log`` (and, with ``stream``, written to this process's
    own stdout too, each line led by ``[stream]``); per job None, or its one-line error."""
    from sumo_grid.launch import compose, error_text, run
    from sumo_grid.signals import end_on_sigterm

    if not Path(cwd).is_dir():  # a cluster node without the sweep's filesystem
        return [f"error: the sweep's folder {cwd} does not exist on this Ray node. Fix: "
                "start the sweep from a folder that every node shares"] * len(jobs)
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():  # a Ray worker keeps Ray's own handling
        end_on_sigterm()
    os.chdir(cwd)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    results: list[str | None] = []
    with _output_to(folder / LOG, stream):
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


@contextlib.contextmanager
def _output_to(path: Path, stream: str | None) -> Iterator[Any]:
    """Send this process's output, its descriptors too (environment worker processes
    write there as well), to the log file ``path``; with ``stream``, a thread copies each
    line to the original stdout as well, led by ``[stream]`` (what Ray forwards to the
    sweep's driver)."""
    import threading

    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    log = open(path, "ab", buffering=0)  # noqa: SIM115  (closed in the finally below)
    pump = None
    if stream is None:
        target = log.fileno()
    else:
        read, target = os.pipe()
        lead = f"[{stream}] ".encode()

        def copy() -> None:
            with os.fdopen(read, "rb") as source:
                for line in source:
                    log.write(line)
                    os.write(saved[0], lead + line)

        pump = threading.Thread(target=copy, daemon=True)
        pump.start()
    os.dup2(target, 1)
    os.dup2(target, 2)
    if stream is not None:
        os.close(target)  # only descriptors 1 and 2 hold the pipe now
    text = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115  (flushed below)
    old = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = text
    try:
        yield text
    finally:
        text.flush()
        sys.stdout, sys.stderr = old
        os.dup2(saved[0], 1)  # closes the pipe's last write ends: the pump sees its end
        os.dup2(saved[1], 2)
        if pump is not None:
            pump.join(timeout=10)
        for fd in saved:
            os.close(fd)
        log.close()


def launch_cpus(cfg: Any) -> int:
    """The CPUs a run declares under ``launcher=ray``: the most environment workers any of
    its stages opens (the largest ``n_envs`` its config sets), at least one. A stage whose
    ``n_envs`` is null takes the node's CPU count, which is not known before the run is
    placed: set ``n_envs`` for a cluster."""
    from omegaconf import OmegaConf

    found: list[int] = []

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key == "n_envs" and isinstance(value, int):
                    found.append(value)
                else:
                    walk(value)

    walk(OmegaConf.to_container(cfg, resolve=True))
    return max([1, *found])


def launched_run(jobs: list[list[str]], out: str, cwd: str, name: str
                 ) -> tuple[list[str | None], dict[str, bytes]]:
    """A ``launcher=ray`` task: the run directory's jobs (``run_jobs``, the log streamed),
    from the sweep's folder where this node has it, else from a folder of this node's
    own; then the bundle's files (path in the bundle -> bytes; none when the run did not
    finish)."""
    import hashlib
    import tempfile

    from sumo_grid.study.bundle import FOLDER, is_bundle, pack

    if not Path(cwd).is_dir():  # a node without the sweep's filesystem: a folder of its own
        cwd = str(Path(tempfile.gettempdir()) / "sumo-grid-launcher"
                  / hashlib.sha256(cwd.encode()).hexdigest()[:12])
        Path(cwd).mkdir(parents=True, exist_ok=True)
    results = run_jobs(jobs, out, cwd, stream=name)
    bundle = Path(cwd) / out / FOLDER
    return results, (pack(bundle) if is_bundle(bundle) else {})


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
              executor: Any, cpus: list[int] | None = None
              ) -> Iterator[tuple[int, list[str | None] | BaseException]]:
    """The same as ``_process_runs`` with one Ray task per group (a worker used once):
    ``run_jobs`` on one CPU, or, given each group's ``cpus`` (``launcher=ray``),
    ``launched_run`` declaring them, whose bundle is written into its run directory here."""
    from sumo_grid.executor import connect
    from sumo_grid.study.bundle import FOLDER, unpack

    launched = cpus is not None
    if launched:  # every line of every run's log here (Ray folds alike lines by default)
        os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    ray = connect(executor)
    task = ray.remote(max_calls=1)(launched_run if launched else run_jobs)
    if cpus is None:
        cpus = [1] * len(groups)
    # A task asking for more CPUs than any node has would wait for ever.
    largest = max((n["Resources"].get("CPU", 0) for n in ray.nodes() if n.get("Alive")),
                  default=1)
    if any(c > largest for c in cpus):
        print(f"launcher=ray: no node has more than {largest:g} CPUs; runs asking for more "
              f"declare {largest:g}")
        cpus = [min(c, int(largest)) or 1 for c in cpus]
    queue = list(enumerate(groups))
    running: dict[Any, int] = {}
    try:
        while queue or running:
            while queue and (parallel is None or len(running) < parallel):
                g, (jobs, out) = queue.pop(0)
                args = (jobs, out, os.getcwd(), *([Path(out).name] if launched else []))
                running[task.options(num_cpus=cpus[g]).remote(*args)] = g
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                g = running.pop(ref)
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as err:
                    yield g, err
                    continue
                if launched:
                    outcome, files = outcome
                    if files:
                        unpack(files, Path(groups[g][1]) / FOLDER)
                yield g, outcome
    finally:
        for ref in running:
            with contextlib.suppress(Exception):
                ray.cancel(ref, force=True)


def fan_out(jobs: list[list[str]], cfgs: list[Any]) -> int:
    """Run a sweep's jobs (override lists, ``cfgs`` their composed configs) at once, on the
    first job's executor; 0 when every run succeeded, else 2."""
    from sumo_grid.console import error_line
    from sumo_grid.executor import Executor, from_config

    executor, first = from_config(cfgs[0]), cfgs[0]
    for key in ("executor", "launcher"):
        kinds = {str(c[key]) for c in cfgs}
        if len(kinds) > 1:
            from sumo_grid.launch import UsageError

            raise UsageError(f"a sweep runs on one {key}, not {' and '.join(sorted(kinds))}. "
                             f"Fix: give {key}= once, outside the sweep")
    launched = str(first.launcher) == "ray"
    by_dir = runs_by_directory(cfgs)
    if launched:
        by_dir = _not_bundled(by_dir, jobs, cfgs)
        if not by_dir:
            return 0
    groups = [([jobs[i] for i in idx], out) for out, idx in by_dir.items()]
    limit = first.sweep_jobs
    parallel = int(limit) if limit else None
    where = ("Ray tasks, whole runs" if launched else
             "Ray tasks" if executor.is_ray else "processes")
    print(f"sweep: {len(jobs)} runs in {len(groups)} run directories, "
          f"{parallel or ('all' if executor.is_ray else os.cpu_count())} at once ({where}); "
          f"each run's output goes to its {LOG}")
    for jobs_, out in groups:
        for job in jobs_:
            print(f"== {' '.join(job)} -> {Path(out) / LOG}")
    started = time.perf_counter()
    if launched:
        cpus = [max(launch_cpus(cfgs[i]) for i in idx) for idx in by_dir.values()]
        stream = _ray_runs(groups, parallel, Executor("ray", first.ray_address or None), cpus)
    elif executor.is_ray:
        stream = _ray_runs(groups, parallel, executor)
    else:
        stream = _process_runs(groups, parallel or min(len(groups), os.cpu_count() or 1))
    failed = 0
    for g, outcome in stream:
        jobs_, out = groups[g]
        if isinstance(outcome, BaseException):  # the process itself died
            kind = "task" if executor.is_ray or launched else "process"
            outcome = [f"error: the run's {kind} died "
                       f"({type(outcome).__name__}); see {Path(out) / LOG}"] * len(jobs_)
        for job, err in zip(jobs_, outcome, strict=False):
            label = " ".join(job)
            if err is None:
                print(f"done {label}  ({time.perf_counter() - started:.0f} s)")
            else:
                failed += 1
                error_line(f"{err} [{label}; log: {Path(out) / LOG}]")
    return 2 if failed else 0


def _not_bundled(by_dir: dict[str, list[int]], jobs: list[list[str]], cfgs: list[Any]
                 ) -> dict[str, list[int]]:
    """The run directories whose runs are not all finished already (a bundle here that
    matches the run's configuration: ``launch.current_bundle``), naming those left out."""
    from sumo_grid.launch import current_bundle

    left = {}
    for out, idx in by_dir.items():
        done = [current_bundle(cfgs[i]) for i in idx]
        if all(d is not None for d in done):
            for i, d in zip(idx, done, strict=True):
                print(f"bundled {' '.join(jobs[i])}: {d} matches its configuration; "
                      "not submitted")
        else:
            left[out] = idx
    return left
