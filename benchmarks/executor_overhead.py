"""What Ray costs per lockstep step: the same EnvPool on worker processes (``local``) and
on Ray actors (``ray``, a local Ray instance), side by side in one run.

    python benchmarks/executor_overhead.py [--n-envs 2] [--steps 300] [--repeats 3]

Each pool steps ``--n-envs`` SUMO environments on 4lane in lockstep, every agent IDLE,
resetting an environment when its episode ends; the pools are measured in turn
``--repeats`` times and the medians reported, so that load on the machine shifts both
alike. ``env`` is the time the workers spent inside ``env.step`` (the rest of a step is
the link: pickling, the pipe or Ray's RPC, waiting). Without Ray installed only the local
pool is measured.
"""

from __future__ import annotations

import argparse
import statistics
import time

from sumo_grid.envs.pool import EnvPool, EnvSpec


def rate(pool: EnvPool, steps: int) -> tuple[float, float]:
    """(lockstep steps/s, share of the wall time the workers spent inside env.step)."""
    agents = list(pool.possible_agents)
    pool.reset(dict.fromkeys(range(pool.n), 0))
    inside, started = 0.0, time.perf_counter()
    for _ in range(steps):
        results = pool.step({i: dict.fromkeys(agents, 1) for i in range(pool.n)})
        inside += max(r.seconds for r in results.values())
        done = [i for i, r in results.items() if r.done]
        if done:
            pool.reset(dict.fromkeys(done))
    wall = time.perf_counter() - started
    return steps / wall, inside / wall


def main() -> None:
    """Measure both pools, print medians and the ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-envs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    from sumo_grid.executor import Executor

    kinds = ["local"]
    try:
        import ray

        ray.init(num_cpus=args.n_envs, include_dashboard=False, logging_level="warning")
        kinds.append("ray")
    except ImportError:
        print("ray is not installed: only the local pool is measured")
    pools = {k: EnvPool(EnvSpec("4lane", "sumo", {}, Executor(k)), args.n_envs)
             for k in kinds}
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in kinds}
    try:
        for _ in range(args.repeats):
            for k in kinds:
                runs[k].append(rate(pools[k], args.steps))
    finally:
        for pool in pools.values():
            pool.close()
    print(f"4lane, {args.n_envs} environments, {args.steps} lockstep steps x "
          f"{args.repeats} repeats (medians)")
    med = {k: (statistics.median(r for r, _ in v), statistics.median(s for _, s in v))
           for k, v in runs.items()}
    for k, (steps_s, inside) in med.items():
        print(f"{k:6s} {steps_s:8.1f} lockstep steps/s, {100 * inside:4.0f}% of it in env.step")
    if "ray" in med:
        print(f"ratio ray / local: {med['ray'][0] / med['local'][0]:.2f}")


if __name__ == "__main__":
    main()
