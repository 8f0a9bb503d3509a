"""Every policy of a run in both simulators, whichever trained it: the vehicle-episodes
behind the ``evaluate`` stage's ``results.parquet`` (one row per policy, simulator, seed
and vehicle; figures from ``rollout.metrics``).

Experts drive their own vehicles together (one episode gives each expert's rows);
generalists and fine-tuned policies drive every controlled vehicle, and generalists are
also evaluated alone (``agents=1``: one car among the traffic, the paper's picture);
built-in references drive every vehicle.

Every learned policy is evaluated in each mode of ``Plan.modes`` on the same seeds
(``greedy``: its most likely action; ``sampled``: a draw), the ``mode`` column of the
rows. The built-in references ignore the mode (``policies.builtin``), so they are driven
once and their rows carry every mode: the same seeds would give the same rows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pandas as pd
from tqdm import tqdm

from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.executor import Executor
from sumo_grid.policies import Policy, builtin_team
from sumo_grid.rollout import metrics
from sumo_grid.rollout.catalogue import PolicyEntry
from sumo_grid.rollout.evaluation import team_of, team_rows
from sumo_grid.rollout.modes import MODES, is_greedy

ID_COLUMNS: tuple[str, ...] = ("policy", "method", "kind", "trained_in", "simulator", "mode",
                               "seed",
                               "episode", "vehicle", "n_vehicles", "scenario",
                               "scenario_version")


def policy_loader() -> Callable[[Any], Policy] | None:
    """``load_policy`` of ``sumo_grid.policies.folder`` (None while it is not installed)."""
    try:
        from sumo_grid.policies.folder import load_policy
    except ImportError:
        return None
    return load_policy


@dataclass
class Plan:
    """What to evaluate and how."""

    scenario: str
    simulators: list[str]
    seeds: dict[str, list[int]]
    """Evaluation seeds per simulator."""
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    """``make_env`` overrides per simulator (``evaluation.env_overrides``)."""
    n_envs: int = 1
    executor: Executor = field(default_factory=Executor)
    """Where the environment workers that run the seeds live (it changes no result)."""
    modes: list[str] = field(default_factory=lambda: list(MODES))
    """Evaluation modes (``modes.MODES``): each learned policy in each."""
    single_vehicle: bool = True
    progress: bool = True


@dataclass
class Job:
    """One batch of episodes: a team on an environment with ``n_vehicles`` vehicles."""

    team: dict[str, Policy]
    names: dict[str, PolicyEntry]
    """Vehicle -> the entry whose rows it yields."""
    n_vehicles: int


def jobs_for(entries: list[PolicyEntry], loaded: dict[str, Policy], scenario,
             single_vehicle: bool) -> list[Job]:
    """The batches that evaluate ``entries`` (``loaded``: name -> learned policy)."""
    agents = list(scenario.agent_names)
    jobs = []
    experts = [e for e in entries if e.kind == "expert" and e.name in loaded]
    for e in entries:
        if e.kind == "reference":
            jobs.append(Job(builtin_team(e.name, scenario), dict.fromkeys(agents, e),
                            len(agents)))
        elif e.kind in ("generalist", "finetune") and e.name in loaded:
            jobs.append(Job(team_of(loaded[e.name], agents), dict.fromkeys(agents, e),
                            len(agents)))
            if single_vehicle and e.kind == "generalist" and len(agents) > 1:
                jobs.append(Job({agents[0]: loaded[e.name]}, {agents[0]: e}, 1))
    if experts and len(experts) == len(agents):
        jobs.insert(sum(e.kind == "reference" for e in entries),
                    Job({e.agent: loaded[e.name] for e in experts},
                        {e.agent: e for e in experts}, len(agents)))
    return jobs


def _builtin(job: Job) -> bool:
    """A job of built-in references only (they ignore the mode)."""
    return all(e.kind == "reference" for e in job.names.values())


def evaluate(entries: list[PolicyEntry], plan: Plan,
             log: Callable[[str], None] = print) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Vehicle-episodes of every entry in every simulator of ``plan``, and a summary of
    the work: wall time per simulator, policies that could not be loaded, and the
    scenario each simulator ran (with its overrides)."""
    load = policy_loader()
    loaded: dict[str, Policy] = {}
    failed = []
    for e in entries:
        if e.path is None:
            continue
        if load is None:
            failed.append(f"{e.name}: sumo_grid.policies.folder.load_policy is not available")
            continue
        loaded[e.name] = load(e.path)  # a folder that does not load fails the stage
    for line in failed:
        log(f"evaluate: skipped {line}")
    frames, walls, scenarios = [], {}, {}
    for sim in plan.simulators:
        started = time.perf_counter()
        pools: dict[int, EnvPool] = {}
        try:
            for n in (None, 1) if plan.single_vehicle else (None,):
                over = dict(plan.overrides.get(sim, {}))
                if n is not None:
                    over["agents"] = n
                pools[n or 0] = EnvPool(EnvSpec(plan.scenario, sim, over, plan.executor),
                                        plan.n_envs)
            scenario = scenarios[sim] = pools[0].scenario
            jobs = jobs_for(entries, loaded, scenario, plan.single_vehicle)
            seeds = plan.seeds[sim]
            runs = [(job, mode) for job in jobs
                    for mode in (plan.modes[:1] if _builtin(job) else plan.modes)]
            bar = tqdm(total=len(runs) * len(seeds), desc=f"evaluate {sim}", unit="ep",
                       disable=not plan.progress)
            rows: dict[int, list[dict[str, Any]]] = {n: [] for n in pools}
            for i, (job, mode) in enumerate(runs):
                n = 0 if job.n_vehicles == len(scenario.agent_names) else 1
                rows[n] += [r | {"_run": i} for r in team_rows(
                    pools[n], job.team, seeds, deterministic=is_greedy(mode),
                    on_episode=bar.update)]
            bar.close()
            # One grouping of the steps into vehicle-episodes per pool, not one per run.
            by_run = {}
            for n, pool in pools.items():
                episodes = metrics.vehicle_episodes(rows[n], pool.scenario, by=["_run"])
                empty = episodes.iloc[:0].drop(columns="_run")
                by_run |= {int(i): g.drop(columns="_run").reset_index(drop=True)
                           for i, g in episodes.groupby("_run", sort=True)}
            for i, (job, mode) in enumerate(runs):
                ep_frame = by_run.get(i, empty)
                for row_mode in plan.modes if _builtin(job) else [mode]:
                    for vehicle, entry in job.names.items():
                        mine = ep_frame[ep_frame["agent"] == vehicle].rename(
                            columns={"agent": "vehicle"})
                        frames.append(mine.assign(
                            policy=entry.name, method=entry.method, kind=entry.kind,
                            trained_in=entry.trained_in, simulator=sim, mode=row_mode,
                            n_vehicles=job.n_vehicles, scenario=scenario.name,
                            scenario_version=scenario.version))
        finally:
            for pool in pools.values():
                pool.close()
        walls[sim] = time.perf_counter() - started
    if not frames:
        work = {"wall_s": walls, "not_loaded": failed, "scenarios": scenarios}
        return pd.DataFrame(columns=list(ID_COLUMNS)), work
    out = pd.concat(frames, ignore_index=True)
    first = [c for c in ID_COLUMNS if c in out.columns]
    out = out[first + [c for c in out.columns if c not in first]]
    return out, {"wall_s": walls, "not_loaded": failed, "scenarios": scenarios}


def aggregate(results: pd.DataFrame, scenarios: dict[str, Any]) -> dict[str, Any]:
    """``summarise`` per (policy, mode, simulator, n_vehicles) and per (method, mode,
    simulator, n_vehicles): nested ``{name: {mode: {simulator: {str(n_vehicles):
    summary}}}}``. ``scenarios``: simulator -> the scenario its episodes ran in (lanes,
    coefficients)."""
    out: dict[str, Any] = {"policies": {}, "methods": {}}
    for column, key in (("policy", "policies"), ("method", "methods")):
        for (name, mode, sim, n), group in results.groupby(
                [column, "mode", "simulator", "n_vehicles"], sort=True):
            out[key].setdefault(name, {}).setdefault(mode, {}).setdefault(sim, {})[
                str(n)] = metrics.summarise(group, scenarios[sim])
    return out
