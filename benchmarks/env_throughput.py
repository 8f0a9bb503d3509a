"""Decision steps per second: the SUMO env, raw libsumo, and highway-env, side by side;
and what a seeded reset costs, in decision steps.

    python benchmarks/env_throughput.py [--episodes 20] [--highway-steps 40] [--repeats 3]
                                        [--resets 20]
    python benchmarks/env_throughput.py --profile 10   # where a decision's time goes

One run on one machine measures:
- ``sumo_env``: the SUMO ParallelEnv on 4lane, every agent IDLE, episodes from
  ``reset(seed=s)``, decision steps only (the resets are timed apart);
- ``sumo_env_unseeded``: the same env, episodes one after another from unseeded resets,
  which ``sumo_env_with_resets`` counts in, as the figure before 2026-12-17 did;
- ``raw_libsumo``: the same episodes as ``sumo_env`` (each placed by ``reset(seed=s)``, so
  the same traffic and agents), then only ``simulationStep`` on the same decision clock for
  as many decisions as the env's episode took, every subscription dropped (no reads, no
  observation or reward work): the ceiling for any wrapper;
- ``raw_libsumo_flows``: the figure before 2026-12-17: libsumo started with the env's own
  command line, the road filled by 120 s of the flows (not the env's t = 0 layout, so less
  traffic), agents of the same speed and lane-change modes, only ``simulationStep``;
- ``highway_env``: highway-env's own multi-agent highway-v0 with the same agents, lanes
  and background vehicle count, IDLE, collision checks as upstream ships them;
- ``highway_twin``: our highway-env ParallelEnv on 4lane (``simulator="highway"``: the same
  agents, lanes and background count, IDLE, resets included) with its speed-ups: collision
  checks for agents only, neighbour search by bisection, no upstream observation/reward
  work per step (dynamics bit-identical to upstream's road, see tests/test_highway.py);
- ``seeded reset``: ``reset(seed=s)`` for ``--resets`` seeds (SUMO reloads with the seed
  and places the traffic at t = 0), in the env's own decision steps of the same run;
- reading the agents' surroundings: raw libsumo per decision with no subscription, one
  context subscription per agent (what the env does) and one edge-wide context
  subscription shared by all agents (the alternative, measured and not taken).
The SUMO measurements are interleaved ``--repeats`` times and the medians reported, so
that a busy second core shifts both alike; beside the rates, CPU-seconds per decision
(process time, which a loaded machine shifts less than wall time) and the load average.
Ratios are printed at the end.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

import sumo_grid
from sumo_grid.envs.common import Action
from sumo_grid.envs.sumo import LANE_CHANGE_MODE_UNSAFE, SPEED_MODE_UNSAFE, SumoEnv
from sumo_grid.envs.sumo_connection import Simulator

SCENARIO = "4lane"
RAW_WARMUP = 120.0
"""Seconds of flows that fill raw libsumo's empty road before it is timed."""


def sumo_env_rate(episodes: int) -> dict[str, float]:
    """The SUMO env (all agents IDLE): decision steps/s and CPU-seconds per decision with
    the unseeded resets at episode starts left out, the same with them in, and the mean
    unseeded reset's wall time."""
    env = sumo_grid.make_env(SCENARIO, seed=0)
    env.reset(seed=0)
    steps, stepping, cpu, resetting = 0, 0.0, 0.0, 0.0
    for _ in range(episodes):
        t0 = time.perf_counter()
        env.reset()
        resetting += time.perf_counter() - t0
        while env.agents:
            t, c = time.perf_counter(), time.process_time()
            env.step(dict.fromkeys(env.agents, int(Action.IDLE)))
            stepping += time.perf_counter() - t
            cpu += time.process_time() - c
            steps += 1
    env.close()
    return {"rate": steps / stepping, "cpu": cpu / steps,
            "with_resets": steps / (stepping + resetting), "reset": resetting / episodes}


def same_episodes(episodes: int) -> dict[str, dict[str, float]]:
    """The SUMO env and bare libsumo on the same ``episodes`` seeded episodes (IDLE), one
    episode of each in turn (so that a load that comes and goes shifts both alike):
    decision steps/s and CPU-seconds per decision of each, resets not timed."""
    from traci import constants as tc

    env = sumo_grid.make_env(SCENARIO, seed=0)
    period = env.scenario.timing.decision_period
    perception = env.scenario.observation.perception
    steps, wall, cpu, raw_wall, raw_cpu = 0, 0.0, 0.0, 0.0, 0.0
    for seed in range(episodes):
        env.reset(seed=seed)
        n, t, c = 0, time.perf_counter(), time.process_time()
        while env.agents:
            env.step(dict.fromkeys(env.agents, int(Action.IDLE)))
            n += 1
        wall, cpu = wall + time.perf_counter() - t, cpu + time.process_time() - c
        env.reset(seed=seed)  # the same episode again, stepped bare
        conn = env.sim.conn
        for vid in env.vehicle_ids.values():
            conn.vehicle.unsubscribeContext(vid, tc.CMD_GET_VEHICLE_VARIABLE, perception)
        conn.simulation.unsubscribe("")
        now = conn.simulation.getTime()
        t, c = time.perf_counter(), time.process_time()
        for _ in range(n):
            now = round(now + period, 6)
            conn.simulationStep(now)
        raw_wall, raw_cpu = raw_wall + time.perf_counter() - t, raw_cpu + time.process_time() - c
        steps += n
    env.close()
    return {"env": {"rate": steps / wall, "cpu": cpu / steps},
            "raw": {"rate": steps / raw_wall, "cpu": raw_cpu / steps}}


def profile_env(episodes: int, top: int = 12) -> None:
    """cProfile of the SUMO env's decision steps (IDLE, seeded episodes, resets not
    profiled): per decision, the whole ``step``, libsumo's ``simulationStep`` inside it and
    the rest (Python), then the ``top`` functions by own time. The profiler's own cost
    falls on Python calls, so the Python share here is an upper bound."""
    import cProfile
    import pstats

    env = sumo_grid.make_env(SCENARIO, seed=0)
    profiler, steps = cProfile.Profile(), 0
    for seed in range(episodes):
        env.reset(seed=seed)
        actions = dict.fromkeys(env.possible_agents, int(Action.IDLE))
        profiler.enable()
        while env.agents:
            env.step({a: actions[a] for a in env.agents})
            steps += 1
        profiler.disable()
    env.close()
    stats = pstats.Stats(profiler)
    entries = stats.stats  # (file, line, name) -> (calls, primitive, own, cumulative, callers)
    step = sum(v[3] for k, v in entries.items() if k[2] == "step" and k[0].endswith("base.py"))
    sim = sum(v[2] for k, v in entries.items() if "simulation_step" in k[2])
    print(f"profile of {steps} decisions ({episodes} seeded episodes, IDLE): env.step "
          f"{1000 * step / steps:.3f} ms per decision = libsumo simulationStep "
          f"{1000 * sim / steps:.3f} ms ({100 * sim / step:.0f}%) + the rest "
          f"{1000 * (step - sim) / steps:.3f} ms ({100 * (step - sim) / step:.0f}%)")
    print(f"top {top} by own time (ms per decision, calls per decision, function):")
    ranked = sorted(entries.items(), key=lambda kv: -kv[1][2])[:top]
    for (file, line, name), (calls, _, own, _, _) in ranked:
        where = f"{Path(file).parent.name}/{Path(file).name}:{line}" if line else "built-in"
        print(f"  {1000 * own / steps:7.3f}  {calls / steps:6.1f}  {name} ({where})")


def seeded_reset_seconds(resets: int) -> float:
    """Mean wall time (s) of ``reset(seed=s)`` over ``resets`` seeds."""
    env = sumo_grid.make_env(SCENARIO, seed=0)
    env.reset(seed=0)
    start = time.perf_counter()
    for seed in range(1, resets + 1):
        env.reset(seed=seed)
    cost = (time.perf_counter() - start) / resets
    env.close()
    return cost


def raw_libsumo_rate(episodes: int) -> dict[str, float]:
    """Decision steps/s and CPU-seconds per decision of bare ``simulationStep`` calls on
    the same simulation."""
    env: SumoEnv = sumo_grid.make_env(SCENARIO, seed=0)
    args, sc = env.sumo_args(0), env.scenario
    env.close()
    sim = Simulator("libsumo")
    sim.start(args)
    conn = sim.conn
    conn.route.add("raw", list(sc.population.route))
    conn.simulationStep(RAW_WARMUP)
    period, max_steps = sc.timing.decision_period, sc.timing.max_steps
    rng = np.random.default_rng(0)
    t = conn.simulation.getTime()
    steps, start, cpu = 0, time.perf_counter(), time.process_time()
    for ep in range(episodes):
        vids = []
        for k, _ in enumerate(sc.population.agents):
            vid = f"raw{ep}.{k}"
            conn.vehicle.add(vid, "raw", depart="now",
                             departLane=str(int(rng.integers(sc.lanes))),
                             departPos=f"{rng.uniform(200, 600):.1f}", departSpeed="25")
            conn.vehicle.setSpeedMode(vid, SPEED_MODE_UNSAFE)
            conn.vehicle.setLaneChangeMode(vid, LANE_CHANGE_MODE_UNSAFE)
            conn.vehicle.setSpeed(vid, 25.0)
            vids.append(vid)
        for _ in range(max_steps):
            t = round(t + period, 6)
            conn.simulationStep(t)
            steps += 1
        alive = set(conn.vehicle.getIDList())
        for vid in vids:
            if vid in alive:
                conn.vehicle.remove(vid)
    rate, cpu = steps / (time.perf_counter() - start), (time.process_time() - cpu) / steps
    sim.close()
    return {"rate": rate, "cpu": cpu}


def subscription_seconds(mode: str, decisions: int) -> float:
    """Seconds per decision of raw libsumo on 4lane with 3 agents, reading their state as
    ``mode`` says: ``none``; ``agents`` (one context subscription per agent, what the env
    does); ``edge`` (one context subscription of the whole edge, shared by all agents)."""
    from traci import constants as tc

    env: SumoEnv = sumo_grid.make_env(SCENARIO, seed=0)
    args, sc = env.sumo_args(0), env.scenario
    env.close()
    variables = [tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ANGLE, tc.VAR_LANE_INDEX,
                 tc.VAR_LENGTH, tc.VAR_ROAD_ID]
    sim = Simulator("libsumo")
    sim.start(args)
    conn = sim.conn
    edge = sc.population.route[0]
    conn.route.add("raw", [edge])
    conn.simulationStep(RAW_WARMUP)
    vids = []
    for k in range(3):
        vids.append(f"a{k}")
        conn.vehicle.add(vids[-1], "raw", departLane=str(k), departPos=f"{300 + 100 * k}",
                         departSpeed="25")
    conn.simulationStep(conn.simulation.getTime() + sc.timing.step_length)
    reach = sc.network.lane_width * sc.lanes
    if mode == "edge":
        conn.edge.subscribeContext(edge, tc.CMD_GET_VEHICLE_VARIABLE, reach, variables)
    elif mode == "agents":
        for vid in vids:
            conn.vehicle.subscribeContext(vid, tc.CMD_GET_VEHICLE_VARIABLE,
                                          sc.observation.perception, variables)
    t = conn.simulation.getTime()
    start = time.perf_counter()
    for _ in range(decisions):
        t = round(t + sc.timing.decision_period, 6)
        conn.simulationStep(t)
        if mode == "edge":
            conn.edge.getContextSubscriptionResults(edge)
        elif mode == "agents":
            for vid in vids:
                conn.vehicle.getContextSubscriptionResults(vid)
    cost = (time.perf_counter() - start) / decisions
    sim.close()
    return cost


def highway_env_rate(steps: int) -> float:
    """Decision steps/s of highway-env's multi-agent highway-v0 with the same traffic."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    sc = sumo_grid.load_scenario(SCENARIO)
    n = len(sc.agent_names)
    env = gym.make("highway-v0", config={
        "controlled_vehicles": n, "lanes_count": sc.lanes,
        "vehicles_count": sc.traffic.vehicles, "duration": sc.timing.duration,
        "simulation_frequency": round(1 / sc.timing.step_length),
        "policy_frequency": round(1 / sc.timing.decision_period),
        "action": {"type": "MultiAgentAction",
                   "action_config": {"type": "DiscreteMetaAction"}},
        "observation": {"type": "MultiAgentObservation",
                        "observation_config": {"type": "Kinematics"}},
    })
    env.reset(seed=0)
    done, count, start = False, 0, time.perf_counter()
    while count < steps:
        if done:
            env.reset()
        _, _, term, trunc, _ = env.step(tuple([int(Action.IDLE)] * n))
        done = term or trunc
        count += 1
    rate = count / (time.perf_counter() - start)
    env.close()
    return rate


def highway_twin_rate(steps: int) -> float:
    """Decision steps/s of our highway-env twin (all agents IDLE), resets included."""
    env = sumo_grid.make_env(SCENARIO, "highway", seed=0)
    env.reset(seed=0)
    count, start = 0, time.perf_counter()
    while count < steps:
        if not env.agents:
            env.reset()
        env.step(dict.fromkeys(env.agents, int(Action.IDLE)))
        count += 1
    rate = count / (time.perf_counter() - start)
    env.close()
    return rate


def main() -> None:
    """Measure, print a table and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--highway-steps", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--resets", type=int, default=20)
    parser.add_argument("--profile", type=int, default=0, metavar="EPISODES",
                        help="only profile the env over this many seeded episodes")
    args = parser.parse_args()
    if args.profile:
        profile_env(args.profile)
        return
    load0 = os.getloadavg()
    same_runs, env_runs, raw_runs, reset_costs = [], [], [], []
    subs: dict[str, list[float]] = {"none": [], "agents": [], "edge": []}
    for _ in range(args.repeats):
        same_runs.append(same_episodes(args.episodes))
        raw_runs.append(raw_libsumo_rate(args.episodes))
        env_runs.append(sumo_env_rate(args.episodes))
        reset_costs.append(seeded_reset_seconds(args.resets))
        for mode, costs in subs.items():
            costs.append(subscription_seconds(mode, 40))
    med = statistics.median
    rates = {
        "raw_libsumo": med(r["raw"]["rate"] for r in same_runs),
        "sumo_env": med(r["env"]["rate"] for r in same_runs),
        "raw_libsumo_flows": med(r["rate"] for r in raw_runs),
        "sumo_env_unseeded": med(r["rate"] for r in env_runs),
        "sumo_env_with_resets": med(r["with_resets"] for r in env_runs),
        "highway_env": highway_env_rate(args.highway_steps),
        "highway_twin": highway_twin_rate(args.highway_steps),
    }
    cpu = {"raw_libsumo": med(r["raw"]["cpu"] for r in same_runs),
           "sumo_env": med(r["env"]["cpu"] for r in same_runs),
           "raw_libsumo_flows": med(r["cpu"] for r in raw_runs),
           "sumo_env_unseeded": med(r["cpu"] for r in env_runs)}
    load1 = os.getloadavg()
    print(f"scenario {SCENARIO}, IDLE policy, decision steps/s (median of {args.repeats}); "
          f"load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after "
          f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}:")
    for name, rate in rates.items():
        extra = f"   {1000 * cpu[name]:.3f} ms CPU per decision" if name in cpu else ""
        print(f"  {name:<20} {rate:10.1f}{extra}")
    reset = statistics.median(reset_costs)
    print(f"seeded reset (SUMO) = {1000 * reset:.1f} ms = "
          f"{reset * rates['sumo_env']:.1f} decision steps   (target <= 10)")
    unseeded = med(r["reset"] for r in env_runs)
    print(f"unseeded reset (SUMO) = {1000 * unseeded:.1f} ms = "
          f"{unseeded * rates['sumo_env']:.1f} decision steps")
    ratios = [r["env"]["rate"] / r["raw"]["rate"] for r in same_runs]
    print(f"sumo_env / raw_libsumo (same episodes) = "
          f"{rates['sumo_env'] / rates['raw_libsumo']:.2f} [{min(ratios):.2f}-"
          f"{max(ratios):.2f} over repeats], in CPU-seconds "
          f"{cpu['raw_libsumo'] / cpu['sumo_env']:.2f}   (target >= 0.85, resets apart)")
    print(f"sumo_env_unseeded / raw_libsumo_flows (the figure before 2026-12-17) = "
          f"{rates['sumo_env_unseeded'] / rates['raw_libsumo_flows']:.2f}; with resets "
          f"{rates['sumo_env_with_resets'] / rates['raw_libsumo_flows']:.2f}")
    base = statistics.median(subs["none"])
    print("reading 3 agents' surroundings, raw libsumo time per decision relative to none: "
          + ", ".join(f"{mode} {statistics.median(c) / base:.2f}" for mode, c in subs.items()))
    print(f"sumo_env / highway_env = {rates['sumo_env'] / rates['highway_env']:.0f}x"
          "   (target >= 100x)")
    print(f"highway_twin / highway_env = {rates['highway_twin'] / rates['highway_env']:.1f}x"
          "   (our speed-ups over upstream)")
    print(f"sumo_env / highway_twin = {rates['sumo_env'] / rates['highway_twin']:.0f}x")


if __name__ == "__main__":
    main()
