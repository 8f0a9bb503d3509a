"""The highway twin's decision rate with each model of its background, side by side in one
run: upstream's ``IDMVehicle`` objects, the numpy batch (``envs/twin_traffic.py``,
``traffic=batched``) and the compiled kernel (``envs/twin_kernel.py``, ``traffic=compiled``,
which moves the agents too); optionally IPPO in the twin.

    python benchmarks/twin_traffic.py [--episodes 4] [--repeats 3] [--models M ...] [--ippo]
                                      [--ippo-updates 2] [--ippo-n-steps 64] [--n-envs CORES]

- ``env``: the twin on 4lane (3 agents, 64 background vehicles) without a policy: every
  episode ``reset(seed=k)`` then a fixed action sequence (drawn once from a seeded
  generator, the same for every model), until every agent is done; decisions per second
  of wall time and per CPU-second of the process (the fairer figure on a loaded machine).
  The models are interleaved ``--repeats`` times and the medians reported, so that a
  busy second core slows all alike. The compiled kernel is compiled (or loaded from
  numba's cache) before the clock starts: its first-call cost is printed apart.
- ``--ippo``: IPPO training in the twin at the default budget's settings (as
  ``benchmarks/ippo_throughput.py`` runs it, ``--ippo-n-steps`` decisions per worker per
  update), once per model: env steps/s including the PPO updates (wall time; the workers
  are other processes).

Printed: each rate and the ratios to ``batched`` (the model before the kernel).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import sumo_grid

SCENARIO = "4lane"
MODELS = ("upstream", "batched", "compiled")


def action_sequence(length: int, agents: int) -> np.ndarray:
    """The fixed (length, agents) meta-action sequence both models replay."""
    return np.random.default_rng(0).integers(0, 5, size=(length, agents))


def first_call() -> float:
    """Seconds to compile the kernel or load it from numba's cache (one tiny substep)."""
    start = time.perf_counter()
    env = sumo_grid.make_env(SCENARIO, "highway", seed=0, traffic="compiled")
    env.reset(seed=0)
    env.step(dict.fromkeys(env.agents, 1))
    env.close()
    return time.perf_counter() - start


def env_rate(traffic: str, episodes: int) -> tuple[float, float, int]:
    """Decisions per wall second and per CPU-second of the twin with background model
    ``traffic``, and decisions made."""
    env = sumo_grid.make_env(SCENARIO, "highway", seed=0, traffic=traffic)
    actions = action_sequence(env.scenario.timing.max_steps, len(env.possible_agents))
    index = {a: i for i, a in enumerate(env.possible_agents)}
    decisions, start, cpu = 0, time.perf_counter(), time.process_time()
    for episode in range(episodes):
        env.reset(seed=episode)
        t = 0
        while env.agents:
            env.step({a: int(actions[t, index[a]]) for a in env.agents})
            t += 1
        decisions += t
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    env.close()
    return decisions / seconds, decisions / cpu, decisions


def ippo_rate(traffic: str, updates: int, n_steps: int, n_envs: int) -> dict:
    """Train a fresh IPPO population in the twin with background model ``traffic``."""
    from sumo_grid.envs.pool import EnvPool
    from sumo_grid.rl.training import train
    from sumo_grid.rollout.evaluation import env_spec
    from sumo_grid.run import compose

    run = compose([f"scenario={SCENARIO}", "budget=default", "simulator=highway",
                   f"ippo.updates={updates}", f"ippo.n_steps={n_steps}",
                   f"ippo.n_envs={n_envs}", "ippo.checkpoints=[]"])
    spec = env_spec(run, run.ippo.duration)
    spec = dataclasses.replace(spec, overrides={**spec.overrides, "traffic": traffic})
    with tempfile.TemporaryDirectory() as tmp, EnvPool(spec, n_envs) as pool:
        return train(run.ippo, pool, Path(tmp), seed=0, key=f"highway-{traffic}",
                     progress=False, log=lambda _: None)


def main() -> None:
    """Measure both models and print the rates and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=4, help="episodes per repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    parser.add_argument("--ippo", action="store_true", help="also IPPO in the twin")
    parser.add_argument("--ippo-updates", type=int, default=2)
    parser.add_argument("--ippo-n-steps", type=int, default=64)
    parser.add_argument("--n-envs", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    models = args.models
    print(f"{SCENARIO}, highway twin, fixed action sequence, {args.episodes} seeded "
          f"episodes x {args.repeats} repeats per model (interleaved); "
          f"{os.cpu_count()} cores")
    if "compiled" in models:
        print(f"compiled kernel, first call in this process (compile or cache load, with "
              f"an env build and one decision): {first_call():.2f} s")
    rates: dict[str, list[float]] = {m: [] for m in models}
    cpu_rates: dict[str, list[float]] = {m: [] for m in models}
    counts: dict[str, int] = dict.fromkeys(models, 0)
    for _ in range(args.repeats):
        for model in models:
            rate, cpu_rate, n = env_rate(model, args.episodes)
            rates[model].append(rate)
            cpu_rates[model].append(cpu_rate)
            counts[model] += n
    med = {m: statistics.median(r) for m, r in rates.items()}
    cpu = {m: statistics.median(r) for m, r in cpu_rates.items()}
    for model in models:
        print(f"env  {model:9s} {med[model]:8.1f} decisions/s wall, {cpu[model]:8.1f} per "
              "CPU-second (medians; wall runs " + ", ".join(f"{r:.1f}" for r in rates[model])
              + f"; {counts[model]} decisions)")
    if "batched" in models:
        for model in models:
            if model != "batched":
                print(f"ratio env {model} / batched: {med[model] / med['batched']:6.2f}x wall,"
                      f" {cpu[model] / cpu['batched']:6.2f}x CPU")
    if args.ippo:
        runs = {m: ippo_rate(m, args.ippo_updates, args.ippo_n_steps, args.n_envs)
                for m in models}
        for model, out in runs.items():
            print(f"ippo {model:9s} {out['env_steps_per_s']:8.1f} env steps/s "
                  f"({out['env_steps']} env steps in {out['seconds']:.1f} s, "
                  f"{args.n_envs} workers)")
        if "batched" in runs:
            for model, out in runs.items():
                if model != "batched":
                    ratio = out["env_steps_per_s"] / runs["batched"]["env_steps_per_s"]
                    print(f"ratio ippo {model} / batched: {ratio:6.2f}x")


if __name__ == "__main__":
    main()
