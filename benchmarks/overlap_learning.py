"""IPPO's learning curve in lockstep and overlapped (``ippo.overlap``), on several seeds.

    python benchmarks/overlap_learning.py [--updates 20] [--seeds 0,1,2] [--out DIR]

Trains IPPO on 4lane at ``budget=default``'s settings (2 environments, 512 lockstep steps
per environment per update) for ``--updates`` updates per seed, once in lockstep and once
overlapped, and records after every update the mean training reward per agent step of
the rollout that update learnt from (the environment's reward, every agent's steps
pooled). Overlapped, update k learns from a rollout collected by the weights of update
k - 1, so its curve point at update k shows those weights; the curves are compared
update by update. Prints the mean and the min-max over seeds per mode at every update,
and writes ``DIR/overlap_learning.csv`` and ``DIR/overlap_learning.png``. A run is
deterministic, so the machine's load changes its time, not its curve.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd


class _Curve:
    """An identity relabelling hook that keeps the mean reward of each update's batch."""

    def __init__(self) -> None:
        self.points: list[float] = []

    def __call__(self, _name, batch):
        return batch.rewards

    def after_update(self, _update, batches, _policies) -> None:
        rewards = np.concatenate([b.rewards for b in batches.values()])
        self.points.append(float(rewards.mean()))


def curve(seed: int, updates: int, overlap: bool) -> list[float]:
    """The per-update mean training reward of one IPPO run."""
    from sumo_grid.envs.pool import EnvPool
    from sumo_grid.rl.training import train
    from sumo_grid.rollout.evaluation import env_spec
    from sumo_grid.run import compose

    run = compose(["scenario=4lane", "budget=default", f"ippo.updates={updates}",
                   "ippo.n_envs=2", "ippo.checkpoints=[]",
                   f"ippo.overlap={str(overlap).lower()}"])
    hook = _Curve()
    with tempfile.TemporaryDirectory() as tmp, EnvPool(env_spec(run, run.ippo.duration),
                                                       2) as pool:
        train(run.ippo, pool, Path(tmp), seed=seed, key="curve", relabel=hook,
              progress=False, log=lambda _: None)
    return hook.points


def main() -> None:
    """Train every (seed, mode), print the curves side by side, write CSV and PNG."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=20)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default=".")
    args = ap.parse_args()
    rows = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        for mode in ("lockstep", "overlap"):
            for k, r in enumerate(curve(seed, args.updates, mode == "overlap"), start=1):
                rows.append({"seed": seed, "mode": mode, "update": k, "reward": r})
            print(f"seed {seed} {mode} done", flush=True)
    frame = pd.DataFrame(rows)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "overlap_learning.csv", index=False)
    table = frame.groupby(["update", "mode"])["reward"].agg(["mean", "min", "max"]).unstack()
    print("mean training reward per agent step: mean [min-max] over seeds")
    for k, row in table.iterrows():
        cells = [f"{m} {row[('mean', m)]:.3f} [{row[('min', m)]:.3f}-{row[('max', m)]:.3f}]"
                 for m in ("lockstep", "overlap")]
        print(f"update {k:3d}: " + "   ".join(cells))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for mode, colour in (("lockstep", "tab:blue"), ("overlap", "tab:orange")):
        ax.plot(table.index, table[("mean", mode)], color=colour, label=f"{mode} (mean)")
        ax.fill_between(table.index, table[("min", mode)], table[("max", mode)],
                        color=colour, alpha=0.2, label=f"{mode} (min-max over seeds)")
    ax.set_xlabel("PPO update")
    ax.set_ylabel("mean training reward per agent step")
    ax.set_title(f"IPPO on 4lane, budget=default, seeds {args.seeds}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "overlap_learning.png", dpi=120)


if __name__ == "__main__":
    main()
