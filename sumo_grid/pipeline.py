"""Stages of a run: each writes its artefacts, a ``metrics.json`` and a ``timing.json``
(its wall time) into ``out/<stage>/``.

A stage is skipped when its folder holds a ``metrics.json`` and a fingerprint equal to the
current one: a hash of the config sections the stage reads and of its upstream stages'
fingerprints, so changing an input reruns that stage and everything after it.

A stage also records, in ``upstream.json``, the fingerprints its upstream stages' folders
held when it ran. It runs, or is skipped, only while every upstream folder holds the
output of the current configuration: an upstream folder that is missing, unfinished or
another configuration's (a later run with other settings rewrote it) refuses the stage,
naming the stages to run first; a skipped stage whose recorded upstream prints differ
from what the upstream folders hold now runs again.

A stage can be turned off by the configuration (``off_when``: e.g. ``ippo`` when the
recordings come from rule-based drivers): it is not run, its fingerprint is ``off``, and
the stages after it do not ask for its folder.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from sumo_grid.atomic import write_json_atomic, write_text_atomic
from sumo_grid.study.layout import RunLayout


@dataclass(frozen=True)
class StageContext:
    """What a stage gets: the resolved config, the run directory and its own folder."""

    cfg: DictConfig
    run_dir: Path
    dir: Path

    def upstream(self, name: str) -> Path:
        """Folder of an earlier stage of the same run."""
        return RunLayout(self.run_dir).stage(name)


@dataclass(frozen=True)
class Stage:
    """A named step of the pipeline."""

    name: str
    run: Callable[[StageContext], dict[str, Any]]
    inputs: tuple[str, ...]
    """Config keys the stage reads (top-level names or sections)."""
    after: tuple[str, ...] | Callable[[], tuple[str, ...]] = ()
    """Stages whose outputs this one reads (names of stages not registered are passed
    over), or a function giving them when asked (the evaluate stage's: every stage that
    trains a method of ``study.methods``, so a method registered later is waited for)."""
    off_when: Callable[[DictConfig], str | None] | None = None
    """Why this configuration turns the stage off (None: it runs)."""

    def upstream(self) -> tuple[str, ...]:
        """The registered stages whose outputs this one reads."""
        after = self.after() if callable(self.after) else self.after
        return tuple(u for u in after if u in STAGES)

    def off(self, cfg: DictConfig) -> str | None:
        """The reason the stage does not run under ``cfg``, or None."""
        return self.off_when(cfg) if self.off_when is not None else None


STAGES: dict[str, Stage] = {}
"""Every stage, in pipeline order (see ``order_stages``)."""


OFF = "off"
"""The fingerprint of a stage the configuration turns off."""


def stage(name: str, inputs: tuple[str, ...],
          after: tuple[str, ...] | Callable[[], tuple[str, ...]] = (),
          off_when: Callable[[DictConfig], str | None] | None = None
          ) -> Callable[[Callable[[StageContext], dict[str, Any]]], Callable]:
    """Register a function as the stage ``name``."""

    def register(fn: Callable[[StageContext], dict[str, Any]]) -> Callable:
        STAGES[name] = Stage(name, fn, inputs, after, off_when)
        return fn

    return register


def stage_summaries(names: Iterable[str]) -> dict[str, str]:
    """The first docstring line of each stage's function, read from the source of
    ``sumo_grid/stages/<name>.py`` without importing it: the stages import torch, SB3 and
    the simulators (seconds), and ``--help`` only needs their words. A stage whose
    module is not found, or not registered there under its name, is listed without one."""
    import ast

    folder = Path(__file__).parent / "stages"
    out = {}
    for name in names:
        out[name] = ""
        path = folder / f"{name}.py"
        if not path.is_file():
            continue
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.FunctionDef) and any(
                    isinstance(d, ast.Call) and getattr(d.func, "id", None) == "stage"
                    and d.args and getattr(d.args[0], "value", None) == name
                    for d in node.decorator_list):
                out[name] = (ast.get_docstring(node) or "").strip().split("\n")[0]
    return out


def order_stages(names: tuple[str, ...]) -> None:
    """Put the registered stages in pipeline order; every stage must come after its inputs.

    ``names`` must name every registered stage; names of stages not registered are
    passed over.
    """
    missing = [n for n in STAGES if n not in names]
    if missing:
        raise ValueError(f"order {names} must name every stage; it lacks {missing}")
    names = tuple(n for n in names if n in STAGES)
    for i, name in enumerate(names):
        late = [u for u in STAGES[name].upstream() if u not in names[:i]]
        if late:
            raise ValueError(f"stage {name} needs {late} before it")
    ordered = {n: STAGES[n] for n in names}
    STAGES.clear()
    STAGES.update(ordered)


ADDED_OPTIONS: dict[str, Any] = {"baselines.airl.absorbing": False}
"""Options added after runs were published, each with the value that reproduces those
runs: at that value an option stays out of its stage's fingerprint, so the finished
stages of those runs, and their bundles, still match; any other value enters it."""


def _without_added_options(inputs: dict[str, Any]) -> dict[str, Any]:
    """``inputs`` (a stage's config sections) less every ``ADDED_OPTIONS`` key that holds
    its reproducing value."""
    for key, value in ADDED_OPTIONS.items():
        *path, leaf = key.split(".")
        node: Any = inputs
        for part in path:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and leaf in node and node[leaf] == value:
            del node[leaf]
    return inputs


def fingerprint(cfg: DictConfig, st: Stage, upstream: dict[str, str]) -> str:
    """Hash of the stage's config inputs and its upstream fingerprints; a scenario input
    counts with its version, so a scenario whose behaviour changed reruns the stage
    (``ADDED_OPTIONS`` at their reproducing value left out)."""
    inputs = _without_added_options(
        {k: OmegaConf.to_container(cfg, resolve=True).get(k) for k in st.inputs})
    if "scenario" in inputs:
        from sumo_grid.scenario import load_scenario

        inputs["scenario_version"] = load_scenario(cfg.scenario).version
    blob = json.dumps({"stage": st.name, "inputs": inputs,
                       "upstream": {u: upstream.get(u) for u in st.upstream()}},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def check_names(names: list[str], valid: Iterable[str]) -> None:
    """Raise ``KeyError`` naming the ``valid`` stages when one of ``names`` is not one."""
    valid = list(valid)
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise KeyError(f"unknown stage(s) {', '.join(unknown)}; valid stages: "
                       f"{', '.join(valid)}")


def select(names: list[str]) -> list[Stage]:
    """The stages to run, in pipeline order; raise ``KeyError`` naming the valid ones."""
    check_names(names, STAGES)
    return [s for n, s in STAGES.items() if not names or n in names]


class StaleUpstreamError(RuntimeError):
    """A stage's upstream folder is missing, unfinished or holds another configuration."""


def finished_print(layout: RunLayout, stage: str) -> str | None:
    """The fingerprint of a finished stage's folder (None: missing or unfinished)."""
    print_file = layout.fingerprint(stage)
    if not (layout.metrics(stage).is_file() and print_file.is_file()):
        return None
    return print_file.read_text().strip()


def held_print(cfg: DictConfig, layout: RunLayout, stage: str) -> str | None:
    """What stage ``stage`` holds for ``cfg``: ``OFF`` when the configuration turns it
    off, else its finished folder's fingerprint (None: missing or unfinished)."""
    return OFF if STAGES[stage].off(cfg) else finished_print(layout, stage)


def _read_upstream(layout: RunLayout, stage: str) -> dict[str, str] | None:
    """The recorded upstream prints (None: a folder from before they were recorded)."""
    try:
        recorded = json.loads(layout.upstream(stage).read_text())
    except (OSError, ValueError):
        return None
    return recorded if isinstance(recorded, dict) else None


def _stale_text(name: str, stale: list[str], layout: RunLayout) -> str:
    """Why stage ``name`` cannot run on its upstream folders, and what to run first."""
    how = []
    for u in stale:
        folder = layout.stage(u)
        if not folder.is_dir():
            how.append(f"{folder} is missing")
        elif finished_print(layout, u) is None:
            how.append(f"{folder} is unfinished")
        else:
            how.append(f"{folder} holds the output of another configuration")
    return (f"stage {name} needs the output of {', '.join(stale)} as this configuration "
            f"makes it, but {'; '.join(how)}. Fix: run "
            f"{'it' if len(stale) == 1 else 'them'} first "
            f"(stages=[{','.join([*stale, name])}])")


def _cpu_seconds() -> float:
    """User + system CPU time of this process and of its waited-for children."""
    import resource

    own, kids = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                  resource.RUSAGE_CHILDREN))
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def stage_prints(cfg: DictConfig) -> dict[str, str]:
    """Every registered stage's fingerprint under ``cfg`` (``OFF`` for a stage the
    configuration turns off), computed without running anything."""
    prints: dict[str, str] = {}
    for st in STAGES.values():  # in order, so upstream prints are known
        prints[st.name] = OFF if st.off(cfg) else fingerprint(cfg, st, prints)
    return prints


PARTIAL_TIMING = "timing.partial.json"
"""An interrupted stage's time so far (``timing.json`` is written when it finishes)."""


def _earlier_sittings(path: Path, print_: str) -> dict[str, float]:
    """The wall and CPU seconds and sittings an interrupted stage of this configuration
    (fingerprint ``print_``) spent before this sitting, from its ``PARTIAL_TIMING`` file
    ``path``; zeros where it was never interrupted or ran another configuration."""
    zero = {"wall_s": 0.0, "cpu_s": 0.0, "sittings": 0}
    try:
        held = json.loads(path.read_text())
    except (OSError, ValueError):
        return zero
    if not (isinstance(held, dict) and held.get("print") == print_):
        return zero
    try:
        return {"wall_s": float(held["wall_s"]), "cpu_s": float(held["cpu_s"]),
                "sittings": int(held.get("sittings", 1))}
    except (KeyError, TypeError, ValueError):
        return zero


def _spent(before: dict[str, float], started: float, cpu: float) -> dict[str, Any]:
    """A stage's time over its sittings: ``before`` (``_earlier_sittings``) plus this
    sitting's, begun at ``started`` (perf_counter) and ``cpu`` (``_cpu_seconds``). CPU
    seconds (this process and its finished workers) sit beside the wall time: on a shared
    machine they say more about the stage's cost than the wall clock does."""
    return {"wall_s": before["wall_s"] + time.perf_counter() - started,
            "cpu_s": before["cpu_s"] + _cpu_seconds() - cpu,
            "sittings": before["sittings"] + 1}


def run_stages(cfg: DictConfig, run_dir: Path, names: list[str], force: bool = False,
               log: Callable[[str], None] = print) -> dict[str, dict[str, Any]]:
    """Run the selected stages; return each stage's metrics (read back when cached)."""
    chosen = select(names)
    prints = stage_prints(cfg)
    results = {}
    layout = RunLayout(run_dir)
    for st in chosen:
        reason = st.off(cfg)
        if reason:
            log(f"[{st.name}] not run: {reason}")
            continue
        folder = layout.stage(st.name)
        metrics_file, print_file = layout.metrics(st.name), layout.fingerprint(st.name)
        upstream = {u: held_print(cfg, layout, u) for u in st.upstream()}
        stale = [u for u, p in upstream.items() if p != prints[u]]
        if stale:
            raise StaleUpstreamError(_stale_text(st.name, stale, layout))
        done = finished_print(layout, st.name) == prints[st.name]
        if done and not force:
            recorded = _read_upstream(layout, st.name)
            changed = [u for u in upstream if recorded is not None
                       and recorded.get(u) != upstream[u]]
            if not changed:
                log(f"[{st.name}] up to date, not rerun ({metrics_file})")
                results[st.name] = json.loads(metrics_file.read_text())
                continue
            log(f"[{st.name}] ran against other output of {', '.join(changed)} than "
                f"{'it holds' if len(changed) == 1 else 'they hold'} now; running again")
        folder.mkdir(parents=True, exist_ok=True)
        print_file.unlink(missing_ok=True)
        log(f"[{st.name}] running -> {folder}")
        started, cpu = time.perf_counter(), _cpu_seconds()
        partial = layout.timing(st.name).with_name(PARTIAL_TIMING)
        before = _earlier_sittings(partial, prints[st.name])
        try:
            metrics = st.run(StageContext(cfg, run_dir, folder))
        except BaseException:
            # An interrupted stage resumes where it stopped: its time so far is kept, so
            # the finished stage's timing counts every sitting, not the last one only (best
            # effort: a full disk must surface as the stage's own error, not this file's).
            with contextlib.suppress(OSError):
                write_json_atomic(partial, _spent(before, started, cpu)
                                  | {"print": prints[st.name]})
            raise
        write_json_atomic(layout.timing(st.name), _spent(before, started, cpu)
                          | {"finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
        partial.unlink(missing_ok=True)
        write_json_atomic(metrics_file, metrics)
        write_json_atomic(layout.upstream(st.name), upstream)
        # The fingerprint is written last: a stage interrupted before it reruns next time.
        write_text_atomic(print_file, prints[st.name] + "\n")
        results[st.name] = metrics
    return results
