"""Per-agent decision cost at 3, 10, 30 and 100 controlled agents, SUMO env and twin.

    python benchmarks/population_scaling.py [--agents 3 10 30 100] [--episodes 2]
                                            [--repeats 3] [--simulators sumo highway]

The road is the same for every population size: ``crowd30``'s 5-lane, 4 km highway with
its background (5 vehicles/km/lane, 100 laid out at t = 0), the spawn range widened to
200-2000 m so that 100 agents fit (``scenario.loader.check_capacity``), preferred lanes
drawn uniformly over lanes 1-4 (``scenario.population.draw_labels``, seed 0). Only the
number of controlled vehicles changes.

No policy: agent k takes ``PATTERN[(t + k) % len(PATTERN)]`` at decision t (IDLE mostly,
some speed and lane changes), the same sequence in both simulators. Each episode starts
with ``reset(seed=episode)``; the reset is not timed. The cost of one decision of one agent
is the wall time of ``env.step`` divided by the live agents it stepped, summed over the
episode; the ``--repeats`` rounds interleave the sizes so that load on the machine shifts
them alike, and the median is reported. Printed: ms per agent-decision and the ratio to
the 3-agent cost of the same run.

``--ippo``: instead, seconds per IPPO update at the default budget's settings
(``budget=default``: n_steps 512, its learning rate, obs_scale and training reward; the
SUMO env, ``--n-envs`` workers) for ``4lane`` (3 agents, one learner each, the default)
and ``crowd30`` (30 agents) with ``ippo.learners=group`` (one learner per preferred lane,
4 learners) and optionally ``per_agent`` (``--ippo-per-agent``, 30 learners), each over
``--updates`` updates, side by side in one run; multiplied by the default budget's
updates, the time the ippo stage's training would take.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import sumo_grid
from sumo_grid.envs.common import Action
from sumo_grid.provenance import provenance_line
from sumo_grid.scenario.loader import check_capacity
from sumo_grid.scenario.model import AgentSpec, Scenario
from sumo_grid.scenario.population import draw_labels

BASE = "crowd30"
SPAWN = (200.0, 2000.0)
PATTERN = (Action.IDLE, Action.IDLE, Action.FASTER, Action.IDLE, Action.LANE_LEFT,
           Action.IDLE, Action.SLOWER, Action.IDLE, Action.LANE_RIGHT, Action.IDLE)


def population(n: int) -> Scenario:
    """``crowd30``'s road and traffic with ``n`` agents preferring lanes 1-4."""
    base = sumo_grid.load_scenario(BASE)
    lanes = draw_labels(n, [0, 1, 1, 1, 1], np.random.default_rng(0))
    agents = tuple(AgentSpec(name=f"agent_{k}", index=k, preferred_lane=int(lanes[k]))
                   for k in range(n))
    pop = dataclasses.replace(base.population, agents=agents, spawn_min=SPAWN[0],
                              spawn_max=SPAWN[1])
    check_capacity(pop, base.lanes, base.path, None)
    return dataclasses.replace(base, population=pop)


def per_agent_seconds(scenario: Scenario, simulator: str, episodes: int) -> float:
    """Wall seconds of ``env.step`` per live agent and decision, over ``episodes``."""
    env = sumo_grid.make_env(scenario, simulator, seed=0)
    index = {a: k for k, a in enumerate(env.possible_agents)}
    seconds, agent_steps = 0.0, 0
    try:
        for episode in range(episodes):
            env.reset(seed=episode)
            t = 0
            while env.agents:
                actions = {a: int(PATTERN[(t + index[a]) % len(PATTERN)]) for a in env.agents}
                start = time.perf_counter()
                env.step(actions)
                seconds += time.perf_counter() - start
                agent_steps += len(actions)
                t += 1
    finally:
        env.close()
    return seconds / agent_steps


def ippo_update_seconds(scenario: str, learners: str, updates: int, n_envs: int,
                        extra: list[str]) -> tuple[float, int, dict[str, float]]:
    """Mean wall seconds per IPPO update (budget=default settings, then ``extra``
    overrides), the learner count and where an update's time went."""
    from sumo_grid.envs.pool import EnvPool
    from sumo_grid.rl.training import train
    from sumo_grid.rollout.evaluation import env_spec
    from sumo_grid.run import compose

    run = compose([f"scenario={scenario}", "budget=default", f"ippo.updates={updates}",
                   f"ippo.n_envs={n_envs}", f"ippo.learners={learners}", "ippo.checkpoints=[]",
                   *extra])
    spec = env_spec(run, run.ippo.duration)
    with tempfile.TemporaryDirectory() as tmp, EnvPool(spec, n_envs) as pool:
        out = train(run.ippo, pool, Path(tmp), seed=0, key="bench", progress=False,
                    log=lambda _: None)
    return (out["seconds"] / out["updates"], len(set(out["learners"].values())),
            out["time_per_update"])


def ippo_main(args: argparse.Namespace) -> None:
    """Print seconds per IPPO update, 3 agents against 30."""
    from sumo_grid.run import compose

    default_updates = int(compose(["budget=default"]).ippo.updates)
    cases = [("4lane", "per_agent", []), ("crowd30", "group", [])]
    if args.crowd_overrides:
        cases.append(("crowd30", "group", args.crowd_overrides))
    if args.ippo_per_agent:
        cases.append(("crowd30", "per_agent", []))
    rows = [(sc, kind, extra, *ippo_update_seconds(sc, kind, args.updates, args.n_envs, extra))
            for sc, kind, extra in cases]
    ref = rows[0][3]
    print(f"IPPO, budget=default settings, {args.n_envs} env workers, mean of {args.updates} "
          f"updates; stage training time = seconds per update x {default_updates} updates\n")
    print("| scenario | agents | learners | overrides | s per update | ratio to 4lane | "
          f"training at {default_updates} updates (min) | time per update |")
    print("|---|---:|---|---|---:|---:|---:|---|")
    for sc, kind, extra, sec, n_learners, parts in rows:
        agents = len(sumo_grid.load_scenario(sc).agent_names)
        split = ", ".join(f"{k.split('/')[-1]} {v:.1f}" for k, v in parts.items())
        print(f"| {sc} | {agents} | {kind} ({n_learners}) | {' '.join(extra) or '-'} | "
              f"{sec:.1f} | {sec / ref:.2f} | {sec * default_updates / 60:.1f} | {split} |")


def main() -> None:
    """Measure and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", type=int, nargs="+", default=[3, 10, 30, 100])
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--simulators", nargs="+", default=["sumo", "highway"])
    parser.add_argument("--ippo", action="store_true", help="time IPPO updates instead")
    parser.add_argument("--ippo-per-agent", action="store_true",
                        help="with --ippo: also crowd30 with one learner per agent")
    parser.add_argument("--crowd-overrides", nargs="*", default=[],
                        help="with --ippo: also crowd30 (group) with these overrides, "
                        "e.g. ippo.n_steps=128")
    parser.add_argument("--updates", type=int, default=2, help="with --ippo")
    parser.add_argument("--n-envs", type=int, default=2, help="with --ippo")
    args = parser.parse_args()
    print(provenance_line() + "\n")
    if args.ippo:
        ippo_main(args)
        return
    scenarios = {n: population(n) for n in args.agents}
    costs: dict[tuple[str, int], list[float]] = {}
    for _ in range(args.repeats):
        for simulator in args.simulators:
            for n in args.agents:
                costs.setdefault((simulator, n), []).append(
                    per_agent_seconds(scenarios[n], simulator, args.episodes))
    base_n = args.agents[0]
    print(f"road: {BASE} (5 lanes, 4 km, {scenarios[base_n].traffic.vehicles} background "
          f"vehicles), spawn {SPAWN[0]:g}-{SPAWN[1]:g} m; {args.episodes} episodes x "
          f"{args.repeats} interleaved rounds, medians\n")
    print(f"| simulator | agents | ms per agent-decision | ratio to {base_n} agents |")
    print("|---|---:|---:|---:|")
    for simulator in args.simulators:
        ref = statistics.median(costs[(simulator, base_n)])
        for n in args.agents:
            cost = statistics.median(costs[(simulator, n)])
            print(f"| {simulator} | {n} | {cost * 1e3:.3f} | {cost / ref:.2f} |")


if __name__ == "__main__":
    main()
