"""What the stages read from a run and how they report a policy (not a stage itself, so
no stage imports another): the run's environment spec, its evaluation settings, the
demonstrators' policies, the key a resumed training must share, and the evaluation tables.

Every figure comes from the one episode runner and the one metrics module
(``sumo_grid.rollout``): the policy drives every controlled vehicle on the run's
evaluation seeds, and each figure is a mean +- s.e. over vehicle-episodes (lane occupancy
pooled per step, entropy in bits), scored on the ground-truth general reward.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pandas as pd
from omegaconf import OmegaConf

from sumo_grid import executor
from sumo_grid.pipeline import StageContext
from sumo_grid.rl.env_pool import EnvSpec
from sumo_grid.rl.learners import LearnerMap
from sumo_grid.rl.policy import load_policy
from sumo_grid.rollout import metrics, run_episodes
from sumo_grid.seeding import evaluation_seeds


def env_spec(cfg: Any, duration: float | None, reward: dict[str, float] | None = None
             ) -> EnvSpec:
    """The environment every worker of the run builds (``reward``: coefficient overrides),
    and where the workers run (``executor``)."""
    overrides: dict[str, Any] = {f"reward_{k}": float(v) for k, v in (reward or {}).items()}
    if duration is not None:
        overrides["duration"] = duration
    if cfg.simulator == "sumo":
        overrides["backend"] = cfg.backend
    return EnvSpec(str(cfg.scenario), str(cfg.simulator), overrides, executor.from_config(cfg))


def demonstrators(ctx: StageContext) -> dict[str, Any]:
    """The final IPPO population, agent -> its policy (``DIR/ippo/policies/<learner>``,
    agents mapped to learners by ``learners.json``: with ``ippo.learners=group`` the
    agents of a preference group share one)."""
    root = ctx.upstream("ippo")
    mapping = LearnerMap.from_json((root / "learners.json").read_text())
    loaded = {name: load_policy(root / "policies" / name) for name in mapping.learners}
    return {a: loaded[mapping[a]] for a in mapping.agents}


def run_key(cfg: Any, section: Any, upstream: str) -> str:
    """What a resumed training run must share with the interrupted one."""
    blob = json.dumps({"scenario": cfg.scenario, "simulator": cfg.simulator,
                       "backend": cfg.backend, "seed": cfg.seed,
                       "ppo": OmegaConf.to_container(section, resolve=True),
                       "upstream": upstream}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def eval_seeds(cfg: Any) -> list[int]:
    """The run's evaluation seeds (``evaluate.episodes``, default 20), apart from training."""
    episodes = OmegaConf.select(cfg, "evaluate.episodes", default=20)
    return evaluation_seeds(int(cfg.seed), int(episodes))


def eval_duration(cfg: Any) -> float | None:
    """Evaluation episode length override (``evaluate.duration``; None: the scenario's)."""
    return OmegaConf.select(cfg, "evaluate.duration", default=None)


def eval_deterministic(cfg: Any) -> bool:
    """Evaluate the most likely action instead of sampling (``evaluate.deterministic``)."""
    return bool(OmegaConf.select(cfg, "evaluate.deterministic", default=False))


def evaluate(pool: Any, teams: dict[str, dict[str, Any]], scenario: Any, seeds: list[int],
             deterministic: bool) -> tuple[dict[str, dict[str, Any]], pd.DataFrame]:
    """Run each team (agent -> policy) on ``seeds``; (summary per team, vehicle-episodes)."""
    frames = []
    for name, team in teams.items():
        rows = [r for ep in run_episodes(pool, team, seeds, deterministic=deterministic)
                for r in ep]
        frames.append(metrics.vehicle_episodes(rows, scenario).assign(policy=name))
    episodes = pd.concat(frames, ignore_index=True)
    summaries = {name: metrics.summarise(episodes[episodes["policy"] == name], scenario)
                 for name in teams}
    return summaries, episodes


def _pm(block: dict[str, Any], digits: int = 1) -> str:
    mean, se = block.get("mean"), block.get("se")
    if mean is None:
        return "n/a"
    return f"{mean:.{digits}f} ± {se:.{digits}f}" if se is not None else f"{mean:.{digits}f}"


def figures_table(summaries: dict[str, dict[str, Any]], lanes: int,
                  held_out: bool = False) -> str:
    """Markdown: one row per policy; return and length on the ground-truth general reward,
    lane entropy, occupancy per lane (the paper's numbering, 0 = leftmost), crash rate,
    mean speed, and (``held_out``) the held-out lane's absolute occupancy."""
    rows = []
    for name, s in summaries.items():
        occ = s["lane_occupancy_paper"]
        row = {"policy": name, "return": _pm(s["return"]), "length": _pm(s["length"]),
               "entropy (bits)": f"{s['entropy_bits']['mean']:.2f}"
               if s["entropy_bits"]["mean"] is not None else "n/a"}
        if held_out:
            row["held-out lane abs."] = _pm(s["held_out_abs"], 3)
        row |= {f"paper lane {k}": f"{occ[k]:.2f}" if occ[k] is not None else "n/a"
                for k in range(lanes)}
        row |= {"crash rate": _pm(s["crash_rate"], 2), "mean speed": _pm(s["mean_speed"])}
        rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False)


def publish_tables(folder: Path, summaries: dict[str, dict[str, Any]],
                   episodes: pd.DataFrame, lanes: int, caption: str,
                   held_out: bool = False) -> str:
    """Write ``folder/table.md`` (provenance, caption, ``figures_table``) and
    ``folder/table_episodes.csv``, print the table and return it."""
    from sumo_grid.atomic import write_text_atomic
    from sumo_grid.provenance import provenance_line

    table = figures_table(summaries, lanes, held_out=held_out)
    write_text_atomic(folder / "table.md", f"<!-- {provenance_line()} -->\n{caption}\n\n"
                                           f"{table}\n")
    write_text_atomic(folder / "table_episodes.csv", episodes.to_csv(index=False))
    print(table)
    return table
