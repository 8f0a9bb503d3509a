"""Seconds per epoch of a GRID fit at the paper's width, and the held-out loss it reaches,
for several training settings side by side (threads, batch size, learning rate).

    python benchmarks/grid_epoch.py [--rows 20000] [--epochs 8] [--repeats 2]
        [--settings "threads=1;threads=2;processes=2;batch_size=1024,lr=2e-4"]

The ``driving`` preset (R_g 1024x4, R_s 64x4, q 128x2, batch 256, lr 1e-4) fitted with
``grid.train.fit`` on driving-shaped rows (25 state features, 5 actions, 3 agents) whose
reward has structure to learn: a general part (a fixed random tanh network of the state
and action), each agent's own part (a fixed random function of two state features) and
noise (sd 0.05). Every setting (``;``-separated, each a comma-separated list of
``GridConfig`` overrides on top of the preset; ``processes=K``: seeds 0..K-1 fitted at
once in K processes, one thread each, as the grid stage fits its seeds and references,
timed per fit) is fitted ``--repeats`` times, interleaved
with the others; printed per setting: seconds per epoch (median [min-max] over repeats),
its ratio to the first setting's (same repeat), the held-out reconstruction loss after the
last epoch and the best held-out one (each the median over repeats; every repeat of a
setting is the same fit, so a spread there is float order only).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from sumo_grid.grid import GridDataset, fit, load_preset
from sumo_grid.grid.train import fit_in_processes


def driving_rows(rows: int, seed: int = 0) -> GridDataset:
    """Driving-shaped rows with a learnable general and per-agent reward (see above)."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (rows, 25)).astype(np.float32)
    a = rng.integers(0, 5, rows)
    p = rng.integers(0, 3, rows)
    w1, w2 = rng.normal(size=(30, 32)) / np.sqrt(30), rng.normal(size=32) / np.sqrt(32)
    x = np.concatenate([s, np.eye(5)[a]], axis=1)
    general = np.tanh(x @ w1) @ w2
    specific = np.array([0.5, -0.3, 0.2])[p] * s[:, 3] + np.array([-0.2, 0.4, 0.1])[p] * s[:, 7]
    r = general + specific + rng.normal(0, 0.05, rows)
    return GridDataset.from_arrays(p, s, a, r, n_agents=3, n_actions=5)


def one_fit(data: GridDataset, overrides: list[str], epochs: int) -> dict[str, float]:
    """Fit once (``processes=K``: seeds 0..K-1 at once, ``fit_in_processes``): seconds
    per epoch of one fit (the wall time over fits x epochs) and seed 0's held-out
    reconstruction losses."""
    processes = [int(o.split("=")[1]) for o in overrides if o.startswith("processes=")]
    rest = [o for o in overrides if not o.startswith("processes=")]
    k = processes[0] if processes else 1
    cfgs = [load_preset("driving", [f"epochs={epochs}", "patience=null", "progress=false",
                                    "device=cpu", *rest, f"seed={s}"]) for s in range(k)]
    start = time.perf_counter()
    outs = fit_in_processes(data, [(fit, (c,)) for c in cfgs], workers=k) if processes \
        else [fit(data, cfgs[0])]
    seconds = time.perf_counter() - start
    val = [h["val/reconstruction"] for h in outs[0].history]
    return {"per_epoch": seconds / (k * len(outs[0].history)), "last": val[-1],
            "best": min(val)}


def main() -> None:
    """Fit every setting ``--repeats`` times, interleaved, and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=20000)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--settings", default="threads=1;threads=2;processes=2;"
                                          "batch_size=1024,lr=2e-4")
    args = ap.parse_args()
    settings = [[o for o in s.split(",") if o] for s in args.settings.split(";")]
    data = driving_rows(args.rows)
    load0 = os.getloadavg()
    print(f"driving preset (R_g 1024x4), {args.rows} rows (10% held out), {args.epochs} "
          f"epochs, {args.repeats} repeats interleaved; {os.cpu_count()} cores; load "
          f"average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    one_fit(data, ["threads=1"], 1)  # warm-up: allocator, kernels
    runs: dict[int, list[dict[str, float]]] = {i: [] for i in range(len(settings))}
    for _ in range(args.repeats):
        for i, overrides in enumerate(settings):
            runs[i].append(one_fit(data, overrides, args.epochs))
    load1 = os.getloadavg()
    med = statistics.median
    for i, overrides in enumerate(settings):
        per = [r["per_epoch"] for r in runs[i]]
        ratio = [b["per_epoch"] / r["per_epoch"] for r, b in zip(runs[i], runs[0], strict=True)]
        print(f"{','.join(overrides) or 'preset':38s} {med(per):6.2f} s/epoch "
              f"[{min(per):.2f}-{max(per):.2f}]  speed-up {med(ratio):4.2f} "
              f"[{min(ratio):.2f}-{max(ratio):.2f}]  held-out reconstruction last "
              f"{med(r['last'] for r in runs[i]):.5f} best {med(r['best'] for r in runs[i]):.5f}")
    print(f"load average after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")


if __name__ == "__main__":
    main()
