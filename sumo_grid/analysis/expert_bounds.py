"""What the demonstrators' expert bar asks for, measured with rule-based drivers.

The bar (own lane >= 0.7 of the steps, crash rate <= 0.35, mean speed above the random
policy's) is checked here for reference drivers that read only their own observation
(``sumo_grid.policies.drivers``), next to the random policy and, with ``--run``, a run's IPPO
population::

    python -m sumo_grid.analysis.expert_bounds --episodes 100 --out docs/results/expert_bounds.md
    python -m sumo_grid.analysis.expert_bounds --run out   # adds out/ippo/policies

Every driver is evaluated on the same evaluation seeds (``sumo_grid.seeding``) of run seed
``--seed``, SUMO, scenario's own reward.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.policies import Policy, RandomPolicy
from sumo_grid.policies.drivers import CarefulLaneKeeping, Overtaking
from sumo_grid.policies.team import load_team
from sumo_grid.rollout import metrics, run_episodes
from sumo_grid.scenario.model import Scenario
from sumo_grid.seeding import evaluation_seeds


def teams(scenario: Scenario, run: Path | None) -> dict[str, dict[str, Policy]]:
    """Name -> agent -> policy: random, the reference drivers and the run's IPPO agents."""
    agents = scenario.population.agents
    rnd = RandomPolicy()
    out: dict[str, dict[str, Policy]] = {"random": {a.name: rnd for a in agents}}
    for faster, slower in ((2.0, 1.0), (1.5, 0.8)):
        out[f"careful lane keeping (faster > {faster:g} s, slower < {slower:g} s)"] = {
            a.name: CarefulLaneKeeping(a.preferred_lane, scenario, faster_above=faster,
                                       slower_below=slower) for a in agents}
    for trigger in (1.0, 1.5):
        out[f"overtaking (below {trigger:g} s of headway)"] = {
            a.name: Overtaking(a.preferred_lane, scenario, trigger=trigger) for a in agents}
    # The former return rule (back only with 30 m clear ahead, as when leaving).
    out["overtaking (below 1 s; back with 30 m clear, the former rule)"] = {
        a.name: Overtaking(a.preferred_lane, scenario, return_ahead=None) for a in agents}
    if run is not None:
        # learners.json maps agents to learners (ippo.learners=group shares one per group)
        out[f"IPPO ({run})"] = load_team(run)
    return out


def bounds_table(scenario_name: str, episodes: int, seed: int, run: Path | None,
                 n_envs: int) -> pd.DataFrame:
    """One row per driver and agent: own-lane share, crash rate, mean speed, and whether
    the agent meets each part of the bar."""
    rows = []
    with EnvPool(EnvSpec(scenario_name, "sumo"), n_envs) as pool:
        scenario = pool.scenario
        preferred = {a.name: a.preferred_lane for a in scenario.population.agents}
        seeds = evaluation_seeds(seed, episodes)
        summaries = {}
        for name, team in teams(scenario, run).items():
            ep_rows = [r for ep in run_episodes(pool, team, seeds, deterministic=False)
                       for r in ep]
            table = metrics.vehicle_episodes(ep_rows, scenario)
            summaries[name] = metrics.summarise_by(table, scenario, ["agent"])
    random_speed = {a: m["mean_speed"]["mean"] for a, m in summaries["random"].items()}
    for name, per_agent in summaries.items():
        for agent, m in per_agent.items():
            own = m["lane_occupancy_sumo"][preferred[agent]]
            crash, speed = m["crash_rate"]["mean"], m["mean_speed"]["mean"]
            rows.append({"driver": name, "agent": agent, "own lane": own,
                         "crash rate": crash, "mean speed": speed,
                         "random's speed": random_speed[agent],
                         "bar met": own >= 0.7 and crash <= 0.35
                         and speed > random_speed[agent]})
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> None:
    """Command line: evaluate the drivers and print (and with --out write) the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", default="4lane")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--run", type=Path, default=None,
                        help="a run directory whose ippo/policies to add")
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write")
    args = parser.parse_args(argv)
    if not 1 <= args.episodes <= 10_000:
        parser.error("--episodes must lie in [1, 10000]")
    table = bounds_table(args.scenario, args.episodes, args.seed, args.run, args.n_envs)
    text = (f"# The expert bar against rule-based drivers, {args.scenario} (SUMO)\n\n"
            f"Command: `python -m sumo_grid.analysis.expert_bounds --episodes {args.episodes} "
            f"--seed {args.seed}`; {args.episodes} evaluation episodes per driver, the "
            "scenario's own reward. Bar: own lane >= 0.7, crash rate <= 0.35, mean speed "
            "above random's.\n\n"
            + table.to_markdown(index=False, floatfmt=".2f") + "\n")
    print(text)
    if args.out is not None:
        write_text_atomic(args.out, text)


if __name__ == "__main__":
    main()
