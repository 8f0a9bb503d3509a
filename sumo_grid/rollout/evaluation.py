"""The one evaluation recipe: the run's environment spec (the one place that knows which
options go to which simulator) and ``evaluate_teams``, which runs teams of policies on
seeds through the one episode runner and scores them with the one metrics module.

Every stage, the fine-tuning curves, the evaluate stage and the report's pictures
evaluate this way: the policy drives its controlled vehicles on the run's evaluation
seeds, and each figure is a mean ± s.e. over vehicle-episodes (lane occupancy pooled per
step, entropy in bits), scored on the ground-truth general reward.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import pandas as pd
from omegaconf import OmegaConf

from sumo_grid import executor
from sumo_grid.envs.pool import EnvSpec
from sumo_grid.envs.registry import get_simulator
from sumo_grid.policies import Policy
from sumo_grid.rollout import metrics
from sumo_grid.rollout.modes import eval_deterministic
from sumo_grid.rollout.runner import run_episodes
from sumo_grid.seeding import evaluation_seeds


def env_overrides(cfg: Any, simulator: str | None = None, duration: float | None = None,
                  reward: dict[str, float] | None = None, agents: int | None = None
                  ) -> dict[str, Any]:
    """``make_env`` options of the run's environments in ``simulator`` (default: the
    run's): a duration override, reward coefficient overrides, a number of controlled
    vehicles, and the SUMO backend (for SUMO only: the twin has none)."""
    sim = str(simulator or cfg.simulator)
    over: dict[str, Any] = {f"reward_{k}": float(v) for k, v in (reward or {}).items()}
    if duration is not None:
        over["duration"] = duration
    if agents is not None:
        over["agents"] = int(agents)
    if "backend" in get_simulator(sim).options:  # SUMO's libsumo or TraCI
        over["backend"] = cfg.backend
    return over


def env_spec(cfg: Any, duration: float | None, reward: dict[str, float] | None = None,
             simulator: str | None = None, agents: int | None = None) -> EnvSpec:
    """The environment every worker of the run builds (``env_overrides``), and where the
    workers run (``executor``)."""
    sim = str(simulator or cfg.simulator)
    return EnvSpec(str(cfg.scenario), sim,
                   env_overrides(cfg, sim, duration, reward, agents),
                   executor.from_config(cfg))


def eval_seeds(cfg: Any) -> list[int]:
    """The run's evaluation seeds (``evaluate.episodes``, default 20), apart from training."""
    episodes = OmegaConf.select(cfg, "evaluate.episodes", default=20)
    return evaluation_seeds(int(cfg.seed), int(episodes))


def eval_duration(cfg: Any) -> float | None:
    """Evaluation episode length override (``evaluate.duration``; None: the scenario's)."""
    return OmegaConf.select(cfg, "evaluate.duration", default=None)


def team_episodes(pool: Any, team: dict[str, Policy], seeds: Sequence[int], *,
                  deterministic: bool, on_episode: Callable[[], None] | None = None
                  ) -> pd.DataFrame:
    """The vehicle-episodes (``metrics.vehicle_episodes``) of one team (agent -> policy)
    on ``seeds``; ``on_episode`` is called after each episode (a progress bar)."""
    return metrics.vehicle_episodes(team_rows(pool, team, seeds, deterministic=deterministic,
                                              on_episode=on_episode), pool.scenario)


def team_rows(pool: Any, team: dict[str, Policy], seeds: Sequence[int], *,
              deterministic: bool, on_episode: Callable[[], None] | None = None
              ) -> list[dict[str, Any]]:
    """The per-step rows of one team on ``seeds`` (``team_episodes`` before it groups
    them into vehicle-episodes)."""
    rows: list[dict[str, Any]] = []
    for episode in run_episodes(pool, team, seeds, deterministic=deterministic):
        rows += episode
        if on_episode is not None:
            on_episode()
    return rows


def evaluate_teams(pool: Any, teams: dict[str, dict[str, Policy]], seeds: Sequence[int], *,
                   deterministic: bool, on_episode: Callable[[], None] | None = None
                   ) -> tuple[dict[str, dict[str, Any]], pd.DataFrame]:
    """Run each team on ``seeds``: (``metrics.summarise`` per team, every team's
    vehicle-episodes with a ``policy`` column naming the team); ``on_episode`` is called
    after each episode (a progress bar)."""
    frames = [team_episodes(pool, team, seeds, deterministic=deterministic,
                            on_episode=on_episode).assign(policy=name)
              for name, team in teams.items()]
    episodes = pd.concat(frames, ignore_index=True)
    summaries = {name: metrics.summarise(episodes[episodes["policy"] == name], pool.scenario)
                 for name in teams}
    return summaries, episodes


def team_of(policy: Policy, agents: Sequence[str]) -> dict[str, Policy]:
    """One policy driving every controlled vehicle."""
    return dict.fromkeys(agents, policy)


def evaluate_run(cfg: Any, make_teams: Callable[[Any], dict[str, dict[str, Policy]]],
                 pool: Any = None) -> tuple[dict[str, dict[str, Any]], pd.DataFrame, Any,
                                            list[int]]:
    """A stage's evaluation: the run's evaluation pool (``pool``, or one opened on the
    run's evaluation env spec), the teams ``make_teams(pool)`` builds on it, evaluated on
    the run's evaluation seeds. Returns (summaries, vehicle-episodes, the scenario the
    episodes ran in, the seeds)."""
    seeds = eval_seeds(cfg)
    if pool is None:
        from sumo_grid.envs.pool import EnvPool
        from sumo_grid.rl import training

        with EnvPool(env_spec(cfg, eval_duration(cfg)),
                     training.n_processes(cfg.ippo.n_envs)) as opened:
            return evaluate_run(cfg, make_teams, opened)
    summaries, episodes = evaluate_teams(pool, make_teams(pool), seeds,
                                         deterministic=eval_deterministic(cfg))
    return summaries, episodes, pool.scenario, seeds
