"""IPPO training throughput (simulation plus learning) against the SUMO env's own decision
rate, and against IPPO in the highway twin, measured in one run on one machine.

    python benchmarks/ippo_throughput.py [--n-envs CORES] [--n-steps 512] [--updates 2]
                                         [--highway-n-steps 64] [--env-decisions 2000]

Three figures, all on 4lane with 3 agents:

- ``env``: the SUMO env alone in this process, random meta-actions (no policy), one seeded
  reset and then unseeded resets at episode ends, as training does: lockstep decisions/s;
- ``ippo sumo``: IPPO training at the default budget's settings (``budget=default``:
  n_steps, learning rate, obs_scale, training reward) with ``n_envs`` worker processes,
  env steps/s including the PPO updates;
- ``ippo highway``: the same in the highway-env twin (shorter rollouts: it is slow).

An env step is one lockstep decision of one environment (all its live agents act). Printed:
the three rates, ``ippo sumo / env`` (target >= 0.5) and ``ippo sumo / ippo highway``
(target >= 30), and where an IPPO update's time went: policy forward passes
(``policy``), the slowest worker's own ``env.step`` (``env_compute``), the rest of the
lockstep step's wall time (``ipc``: pickling, pipes, waiting for the slowest worker),
resets, bookkeeping and the PPO epochs (``learn``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def default_run(simulator: str, updates: int, n_steps: int, n_envs: int):
    """The run config of ``budget=default`` on 4lane, IPPO resized for a benchmark."""
    from sumo_grid.run import compose

    return compose(["scenario=4lane", "budget=default", f"simulator={simulator}",
                    f"ippo.updates={updates}", f"ippo.n_steps={n_steps}",
                    f"ippo.n_envs={n_envs}", "ippo.checkpoints=[]"])


def env_rate(decisions: int) -> float:
    """Lockstep decisions/s of one SUMO env in this process, random actions."""
    import numpy as np

    from sumo_grid.envs import make_env

    env = make_env("4lane")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(decisions):
        env.step({a: int(rng.integers(5)) for a in env.agents})
        if not env.agents:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return decisions / seconds


def ippo_rate(simulator: str, updates: int, n_steps: int, n_envs: int) -> dict:
    """Train a fresh IPPO population in ``simulator``; the training summary."""
    from sumo_grid.rl.env_pool import EnvPool
    from sumo_grid.rl.training import train
    from sumo_grid.rollout.evaluation import env_spec

    run = default_run(simulator, updates, n_steps, n_envs)
    spec = env_spec(run, run.ippo.duration, dict(run.ippo.train_reward))
    with tempfile.TemporaryDirectory() as tmp, EnvPool(spec, n_envs) as pool:
        return train(run.ippo, pool, Path(tmp), seed=0, key=simulator, progress=False,
                     log=lambda _: None)


def main() -> None:
    """Measure and print the three rates, both ratios and the time breakdown."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=os.cpu_count() or 1,
                        help="IPPO worker processes (default: the machine's cores)")
    parser.add_argument("--n-steps", type=int, default=512,
                        help="lockstep decisions per environment per update (SUMO)")
    parser.add_argument("--highway-n-steps", type=int, default=64,
                        help="the same for the twin (it is about 100x slower)")
    parser.add_argument("--updates", type=int, default=2)
    parser.add_argument("--env-decisions", type=int, default=2000)
    args = parser.parse_args()
    print(f"4lane, {args.n_envs} IPPO workers, {args.updates} updates, budget=default "
          f"settings otherwise; {os.cpu_count()} cores")
    env = env_rate(args.env_decisions)
    print(f"env           {env:8.1f} decisions/s (SUMO env alone, one process, random "
          f"actions)")
    runs = {"sumo": ippo_rate("sumo", args.updates, args.n_steps, args.n_envs),
            "highway": ippo_rate("highway", args.updates, args.highway_n_steps, args.n_envs)}
    for sim, out in runs.items():
        print(f"ippo {sim:8s} {out['env_steps_per_s']:8.1f} env steps/s "
              f"({out['env_steps']} env steps in {out['seconds']:.1f} s)")
    sumo, hw = runs["sumo"]["env_steps_per_s"], runs["highway"]["env_steps_per_s"]
    print(f"ratio ippo sumo / env:          {sumo / env:6.2f}  (target >= 0.5)")
    print(f"ratio ippo sumo / ippo highway: {sumo / hw:6.1f}  (target >= 30)")
    for sim, out in runs.items():
        t = out["time_per_update"]
        total = t["time/collect"] + t["time/learn"]
        t = t | {"time/ipc": t["time/env"] - t["time/env_compute"]}
        parts = ", ".join(f"{k.split('/')[1]} {t[k]:.2f} s ({100 * t[k] / total:.0f}%)"
                          for k in ("time/policy", "time/env_compute", "time/ipc",
                                    "time/reset", "time/bookkeeping", "time/learn"))
        print(f"per update, {sim}: {total:.2f} s = {parts}")


if __name__ == "__main__":
    main()
