"""The demonstrators a run records, and the one expert bar they are judged on.

``record.demonstrators`` chooses them:

- ``ippo``: the ippo stage's learners; the recorded levels are its kept checkpoints
  (update counts), the expert demonstrations come from the final one.
- ``drivers``: one rule-based ``Overtaking`` driver per agent, keeping that agent's
  preferred lane (``policies.drivers``). They are deterministic, so the recording gets its
  spread from a stated mix: level ``k`` replaces the driver's action by a uniformly random
  one with probability ``record.epsilons[k]``, standing in for IPPO's checkpoints from
  untrained to final; the recordings' ``checkpoint`` column holds ``k`` and the manifest the
  epsilons. The expert demonstrations come from the last level. The ippo stage is off.

``judge`` is the bar both populations are measured against (``rollout.metrics.EXPERT_BAR``
per agent, and a general return above IDLE's), beside the random policy and IDLE, with the
lane occupancy table, lane counts and plot: the ippo stage writes it for IPPO, the record
stage for the drivers.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from sumo_grid.atomic import write_text_atomic
from sumo_grid.policies import Policy, RandomPolicy
from sumo_grid.policies.builtin import builtin_team
from sumo_grid.policies.drivers import driver_team, records_drivers
from sumo_grid.policies.team import load_team
from sumo_grid.report.population import (
    agent_table,
    lane_counts_table,
    own_lane_margin,
    plot_agent_occupancy,
)
from sumo_grid.rl import training as lockstep
from sumo_grid.rollout import metrics
from sumo_grid.rollout.evaluation import team_episodes, team_of
from sumo_grid.study.layout import RunLayout


def ippo_off(cfg: Any) -> str | None:
    """Why the ippo stage does not run (the ``off_when`` of ``stages.ippo``)."""
    if records_drivers(cfg):
        return "record.demonstrators=drivers (the rule-based drivers are recorded instead)"
    return None


@dataclass(frozen=True)
class Demonstrators:
    """Who the record stage records, level by level."""

    kind: str
    """``ippo`` or ``drivers``."""
    levels: list[int]
    """The recorded levels: IPPO checkpoints (update counts) or epsilon indices."""
    final: int
    """The level of the expert demonstrations."""
    ident: str
    """What identifies them in the recordings' run id (IPPO's fingerprint, or a hash of
    the drivers' mix)."""
    epsilons: list[float] | None = None
    train_dir: Path | None = None

    def team(self, level: int, scenario: Any) -> dict[str, Policy]:
        """Agent -> policy at ``level``."""
        if self.kind == "drivers":
            return driver_team(scenario, self.epsilons[level])
        return lockstep.checkpoint_policies(self.train_dir, level)

    def manifest(self) -> dict[str, Any]:
        """What the recording manifests say about them."""
        out: dict[str, Any] = {"demonstrators": self.kind}
        if self.epsilons is not None:
            out["epsilons"] = self.epsilons
        return out


def of_run(cfg: Any, run_dir: Path) -> Demonstrators:
    """The demonstrators ``cfg`` records in ``run_dir``."""
    if records_drivers(cfg):
        epsilons = [float(e) for e in cfg.record.epsilons]
        ident = hashlib.sha256(json.dumps({"drivers": "overtaking", "epsilons": epsilons}
                                          ).encode()).hexdigest()[:8]
        return Demonstrators("drivers", lockstep.recorded_levels(cfg), len(epsilons) - 1,
                             f"drivers-{ident}", epsilons)
    layout = RunLayout(run_dir)
    fingerprint = layout.fingerprint("ippo").read_text().strip()
    return Demonstrators("ippo", lockstep.recorded_levels(cfg),
                         int(lockstep.kept_checkpoints(cfg.ippo)[-1]), fingerprint[:8],
                         train_dir=layout.stage("ippo"))


def judge(pool: Any, name: str, team: dict[str, Policy], seeds: list[int], *,
          deterministic: bool, out: Path, title: str) -> dict[str, Any]:
    """``team`` beside random and IDLE on ``seeds``: ``evaluation.csv``,
    ``lane_occupancy.md``/``.png`` and ``lane_counts.md`` in ``out``; returns the
    per-agent summaries and the expert bar's checks."""
    scenario, agents = pool.scenario, list(pool.possible_agents)
    teams = {name: team, "random": team_of(RandomPolicy(), agents),
             "idle": builtin_team("idle", scenario)}
    tables = {n: team_episodes(pool, t, seeds, deterministic=deterministic).assign(policy=n)
              for n, t in teams.items()}
    lanes = scenario.lanes
    pd.concat(list(tables.values()), ignore_index=True).to_csv(out / "evaluation.csv",
                                                               index=False)
    summaries = {n: metrics.summarise_by(t, scenario, ["agent"]) for n, t in tables.items()}
    preferred = {a.name: a.preferred_lane if a.preferred_lane is not None else -1
                 for a in scenario.population.agents}
    table = agent_table(summaries, preferred, lanes)
    write_text_atomic(out / "lane_occupancy.md", table + "\n")
    write_text_atomic(out / "lane_counts.md",
                      lane_counts_table(tables[name], preferred, lanes) + "\n")
    plot_agent_occupancy(summaries[name], preferred, lanes, out / "lane_occupancy.png", title)
    print(table)
    ours, rnd, idle = summaries[name], summaries["random"], summaries["idle"]
    checks = {
        "own_lane_most": all((own_lane_margin(m, preferred[a]) or 0) > 0
                             for a, m in ours.items()),
        "fewer_crashes_than_random": all(
            ours[a]["crash_rate"]["mean"] < rnd[a]["crash_rate"]["mean"] for a in ours),
        "faster_than_random": all((ours[a]["mean_speed"]["mean"] or 0)
                                  > (rnd[a]["mean_speed"]["mean"] or 0) for a in ours),
    }
    bar = {a: metrics.expert_checks(m["lane_occupancy_sumo"][preferred[a]],
                                    m["crash_rate"]["mean"], m["mean_speed"]["mean"],
                                    rnd[a]["mean_speed"]["mean"]) for a, m in ours.items()}
    checks |= {
        f"own_lane_share_at_least_{metrics.EXPERT_BAR['own_lane']}":
            all(b["own_lane"] for b in bar.values()),
        f"crash_rate_at_most_{metrics.EXPERT_BAR['crash_rate']}":
            all(b["crash_rate"] for b in bar.values()),
    }
    # A general return (normalised, as every table computes it) above IDLE's, same reward.
    checks["general_return_above_idle"] = all(
        ours[a]["return"]["mean"] > idle[a]["return"]["mean"] for a in ours)
    checks["expert"] = all(b["expert"] for b in bar.values())
    print(f"{name} checks: " + ", ".join(f"{k}={v}" for k, v in checks.items()))
    return {"evaluation": summaries, "checks": checks, "eval_seeds": seeds}


def expert_label(cfg: Any) -> str:
    """How the tables name the demonstrators the generalists are compared with."""
    if records_drivers(cfg):
        return "rule-based drivers"
    return "IPPO demonstrators"


def expert_team(cfg: Any, run_dir: Path, scenario: Any) -> dict[str, Policy]:
    """Those demonstrators, agent -> policy: the final IPPO population, or the drivers at
    the expert demonstrations' level."""
    if records_drivers(cfg):
        return driver_team(scenario, float(cfg.record.epsilons[-1]))
    return load_team(run_dir)
