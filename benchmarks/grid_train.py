"""GRID training throughput at the driving preset: seeds at once, threads, a busy core,
and the fraction of this machine's matmul rate.

First a table of samples/s (rows x epochs x seeds per second of ``fit_seeds``) for 1 and
for 5 seeds fitted at once, with 1 thread and with every core, on the machine as it is
("as found") and with one core kept busy by a spinning process this script starts (and
stops), side by side in one run. Then the matmul fraction:

Trains the ``driving`` preset (R_g 1024x4, R_s 64x4, q 128x2, batch 256) on random
driving-shaped rows (25 state features, 5 actions, 3 agents) and reports samples/s of
``fit()`` end to end. Then, in alternating short rounds (best round of each kept), it
times the trainer's own steps (loss terms, backward, fused Adam) and bare torch matmuls
of exactly the shapes one step multiplies (forward, input gradient, weight gradient of
every linear layer), in the same process and thread count, and prints the fraction of
that dense-matmul rate the training steps reach.
The gap is everything else in a step: activations, the loss terms, Adam, Python.

    python benchmarks/grid_train.py [--rows 6000] [--epochs 1] [--seeds 1,5] [--rounds 20]
        [--device cpu] [--no-busy] [--no-matmul]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import torch

from sumo_grid.grid import GridDataset, GridModel, fit, load_preset
from sumo_grid.grid.train import fit_seeds


def linear_shapes(model: GridModel) -> list[tuple[int, int, bool]]:
    """(in, out, needs input gradient) of every linear layer one training row passes."""
    shapes = []
    for net, first_needs_grad in (
        (model.general, False),  # its input is data
        (model.specific, True),  # its input holds w_p, a trained parameter
        (model.embedding_net, True),  # its input holds R_hat, a network output
    ):
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        for i, lin in enumerate(linears):
            shapes.append((lin.in_features, lin.out_features, first_needs_grad or i > 0))
    return shapes


def flops_per_row(shapes: list[tuple[int, int, bool]]) -> float:
    """Multiply-add FLOPs per row of forward plus backward over those layers."""
    return float(sum(2 * i * o * (3 if grad_in else 2) for i, o, grad_in in shapes))


def matmul_rate(shapes, batch: int, device: torch.device, seconds: float = 3.0) -> float:
    """FLOP/s of bare torch.mm over one step's matmuls (same shapes, same order)."""
    mats = []
    for i, o, grad_in in shapes:
        x = torch.randn(batch, i, device=device)
        w = torch.randn(i, o, device=device)
        g = torch.randn(batch, o, device=device)
        mats.append((x, w, g, grad_in))

    def one_step() -> None:
        for x, w, g, grad_in in mats:
            torch.mm(x, w)  # forward
            torch.mm(x.t(), g)  # weight gradient
            if grad_in:
                torch.mm(g, w.t())  # input gradient

    for _ in range(5):
        one_step()
    _sync(device)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        one_step()
        steps += 1
    _sync(device)
    elapsed = time.perf_counter() - start
    return flops_per_row(shapes) * batch * steps / elapsed


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def seeds_table(data: GridDataset, epochs: int, seed_counts: list[int], threads: list[int],
                device: str, busy: bool) -> list[dict]:
    """samples/s of ``fit_seeds`` for each (condition, threads, seeds), one run."""
    conditions = ["as found", "one core busy"] if busy else ["as found"]
    out = []
    for condition in conditions:
        spinner = None
        if condition == "one core busy":
            spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            time.sleep(1.0)
        try:
            load = os.getloadavg()[0]
            for th in threads:
                for k in seed_counts:
                    cfgs = [load_preset("driving", [f"epochs={epochs}", "val_fraction=0.0",
                                                    "progress=false", f"threads={th}",
                                                    f"device={device}", f"seed={s}"])
                            for s in range(k)]
                    fit_seeds([data] * k, [replace(c, epochs=1) for c in cfgs])  # warm-up
                    start = time.perf_counter()
                    fit_seeds([data] * k, cfgs)
                    rate = len(data) * epochs * k / (time.perf_counter() - start)
                    out.append({"condition": condition, "load": load, "threads": th,
                                "seeds": k, "samples_per_s": rate})
                    print(f"{condition:14s} load {load:4.1f}  threads {th}  seeds {k}: "
                          f"{rate:8,.0f} samples/s", flush=True)
        finally:
            if spinner is not None:
                spinner.kill()  # the process this function started, by its handle
                spinner.wait()
    return out


def main() -> None:
    """Run the benchmark and print samples/s and the matmul fraction."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=6000)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--seeds", default="1,5", help="seeds fitted at once, comma-separated")
    ap.add_argument("--no-busy", action="store_true", help="skip the one-core-busy rows")
    ap.add_argument("--no-matmul", action="store_true", help="skip the matmul fraction")
    ap.add_argument("--threads", type=int, default=0, help="0: every core")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--rounds", type=int, default=20, help="alternating timing rounds")
    args = ap.parse_args()
    threads = args.threads or (os.cpu_count() or 1)
    device = torch.device(args.device)

    rng = np.random.default_rng(0)
    data = GridDataset.from_arrays(
        rng.integers(0, 3, args.rows),
        rng.uniform(-1, 1, (args.rows, 25)).astype(np.float32),
        rng.integers(0, 5, args.rows),
        rng.normal(size=args.rows),
        n_agents=3,
        n_actions=5,
    )
    cores = os.cpu_count() or 1
    seeds_table(data, args.epochs, [int(k) for k in args.seeds.split(",")],
                sorted({1, cores}), args.device, not args.no_busy)
    if args.no_matmul:
        return
    overrides = [
        f"epochs={args.epochs}",
        "val_fraction=0.0",
        "progress=false",
        f"threads={threads}",
        f"device={args.device}",
    ]
    cfg = load_preset("driving", overrides)
    fit(data, load_preset("driving", [*overrides[1:], "epochs=1"]))  # warm-up (allocator, kernels)
    start = time.perf_counter()
    model = fit(data, cfg).model
    _sync(device)
    samples_per_s = args.rows * args.epochs / (time.perf_counter() - start)

    # The ratio: training steps and bare matmuls timed in alternating short rounds, best
    # round of each kept, so that bursts of load from other jobs on a shared machine hit
    # both sides alike instead of whichever happened to run during the burst.
    torch.set_num_threads(threads)
    shapes = linear_shapes(model)
    step_rate, mm_rate = step_and_matmul_rates(model, data, cfg, shapes, device, args.rounds)
    achieved = step_rate * cfg.batch_size * flops_per_row(shapes)
    print(f"device {device}, threads {threads}, driving preset, batch {cfg.batch_size}")
    print(f"fit(): {samples_per_s:,.0f} samples/s end to end ({args.epochs} epochs)")
    print(
        f"training steps (best round): {step_rate * cfg.batch_size:,.0f} samples/s, "
        f"{achieved / 1e9:.1f} GFLOP/s in matmuls"
    )
    print(f"bare matmuls of the same shapes (best round): {mm_rate / 1e9:.1f} GFLOP/s")
    print(f"fraction of the matmul rate: {achieved / mm_rate:.2f} (target >= 0.60)")


def step_and_matmul_rates(model, data, cfg, shapes, device, rounds: int, steps: int = 10):
    """Best-of-rounds training steps/s (the trainer's loss and optimiser) and matmul FLOP/s."""
    from sumo_grid.grid.train import _take, _to_batch, loss_terms

    model.train()
    batch = _to_batch(data, np.arange(len(data)), device)
    optim = torch.optim.Adam(model.parameters(), lr=cfg.lr, fused=True)
    n = batch.r.shape[0]
    best_step, best_mm = float("inf"), 0.0
    for r in range(rounds):
        t0 = time.perf_counter()
        for i in range(steps):
            lo = ((r * steps + i) * cfg.batch_size) % max(1, n - cfg.batch_size)
            idx = torch.arange(lo, lo + cfg.batch_size, device=device)
            terms = loss_terms(model, _take(batch, idx), cfg)
            optim.zero_grad(set_to_none=True)
            terms["total"].backward()
            optim.step()
        _sync(device)
        best_step = min(best_step, (time.perf_counter() - t0) / steps)
        best_mm = max(best_mm, matmul_rate(shapes, cfg.batch_size, device, seconds=0.3))
    return 1.0 / best_step, best_mm


if __name__ == "__main__":
    main()
