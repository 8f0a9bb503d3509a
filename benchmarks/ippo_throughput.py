"""Environment steps per second of IPPO training (simulation plus learning), SUMO vs the
highway twin, with the same hyperparameters, one run each on one machine.

    python benchmarks/ippo_throughput.py [--n-steps 128] [--updates 2] [--n-envs 2]

An env step is one lockstep decision of one environment (all its live agents act); each
learner trains on what its agent collected, so the learning cost is included. Both runs
use 4lane, the same IppoConfig and the same number of worker processes; only
``simulator`` differs. The ratio sumo/highway is printed at the end.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path


def rate(simulator: str, args: argparse.Namespace) -> dict:
    """Train a fresh population for ``args.updates`` updates in ``simulator``."""
    from sumo_grid.conf.schema import IppoConfig
    from sumo_grid.rl.env_pool import EnvPool, EnvSpec
    from sumo_grid.rl.training import train

    cfg = IppoConfig(updates=args.updates, n_steps=args.n_steps, n_envs=args.n_envs,
                     checkpoints=[])
    with tempfile.TemporaryDirectory() as tmp, \
            EnvPool(EnvSpec("4lane", simulator, {}), args.n_envs) as pool:
        out = train(cfg, pool, Path(tmp), seed=0, key=simulator, progress=False,
                    log=lambda _: None)
    return out


def main() -> None:
    """Measure both simulators and print steps/s and the ratio."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-steps", type=int, default=128,
                        help="lockstep decisions per environment per update")
    parser.add_argument("--updates", type=int, default=2)
    parser.add_argument("--n-envs", type=int, default=2, help="worker processes")
    args = parser.parse_args()
    print(f"IPPO on 4lane: {args.updates} updates x {args.n_steps} steps x {args.n_envs} "
          "envs, FACTS.md hyperparameters otherwise")
    results = {}
    for sim in ("sumo", "highway"):
        try:
            out = rate(sim, args)
        except NotImplementedError as err:
            print(f"{sim:8s} unavailable: {err}")
            continue
        results[sim] = out["env_steps_per_s"]
        print(f"{sim:8s} {out['env_steps']:6d} env steps in {out['seconds']:7.1f} s = "
              f"{out['env_steps_per_s']:8.1f} env steps/s")
    if len(results) == 2:
        print(f"ratio sumo/highway: {results['sumo'] / results['highway']:.1f}x")


if __name__ == "__main__":
    main()
