"""Fitting GRID to demonstrations: minibatch Adam, early stopping, logging, rescaling.

``fit`` trains the whole GRID model; ``fit_general_only`` trains the R_g network alone on
a given target (the diagnostics' ceiling and pooled references), with the same loop.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from sumo_grid.grid.config import GridConfig
from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.fit_state import FitState, fit_key
from sumo_grid.grid.fitted import FittedGrid
from sumo_grid.grid.losses import (
    centring_loss,
    embedding_loss,
    emphasis_loss,
    reconstruction_loss,
)
from sumo_grid.grid.model import GridModel
from sumo_grid.grid.rescaling import Rescaling

LOSS_NAMES = ("reconstruction", "emphasis", "embedding", "centring")


@dataclass
class _Batch:
    p: torch.Tensor
    s: torch.Tensor
    a: torch.Tensor | None
    r: torch.Tensor


def loss_terms(model: GridModel, batch: _Batch, config: GridConfig) -> dict[str, torch.Tensor]:
    """Every loss term on one batch (unweighted), plus ``total``, the weighted objective."""
    out = model(batch.s, batch.a, batch.p)
    terms = {
        "reconstruction": reconstruction_loss(out.R_g, out.R_s, batch.r),
        "emphasis": emphasis_loss(out.R_g, out.R_s),
        "embedding": embedding_loss(out.w_hat, out.w_p),
    }
    if config.centring_weight > 0:
        terms["centring"] = centring_loss(model.specific_reward_all_agents(batch.s, batch.a),
                                          config.centring)
    else:
        terms["centring"] = torch.zeros((), device=batch.r.device)
    terms["total"] = (
        config.reconstruction_weight * terms["reconstruction"]
        + config.emphasis_weight * terms["emphasis"]
        + config.embedding_weight * terms["embedding"]
        + config.centring_weight * terms["centring"]
    )
    return terms


def _to_batch(data: GridDataset, rows: np.ndarray, device: torch.device) -> _Batch:
    return _Batch(
        p=torch.from_numpy(data.p[rows]).to(device),
        s=torch.from_numpy(data.s[rows]).to(device),
        a=None if data.a is None else torch.from_numpy(data.a[rows]).to(device),
        r=torch.from_numpy(data.r[rows]).to(device),
    )


def _take(b: _Batch, idx: torch.Tensor) -> _Batch:
    return _Batch(p=b.p[idx], s=b.s[idx], a=None if b.a is None else b.a[idx], r=b.r[idx])


@torch.no_grad()
def _evaluate(model: GridModel, b: _Batch, config: GridConfig, chunk: int = 8192) -> dict:
    """Row-weighted mean of every loss term over a split, in eval mode."""
    model.eval()
    sums: dict[str, float] = {}
    n = b.r.shape[0]
    for start in range(0, n, chunk):
        idx = torch.arange(start, min(n, start + chunk), device=b.r.device)
        terms = loss_terms(model, _take(b, idx), config)
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v) * len(idx)
    model.train()
    return {k: v / n for k, v in sums.items()}


def fit(data: GridDataset, config: GridConfig) -> FittedGrid:
    """Train a GridModel on ``data`` with ``config``; returns the fitted pieces.

    ``FittedGrid`` holds the model (eval mode), ``history`` (one dict of train and
    held-out losses per epoch), ``best_epoch`` and ``rescaling`` (the [-1, 1] map of R_g
    over the training rows); ``GeneralReward(fitted)`` turns it into a reward function.
    The early-stopping split holds out ``val_fraction`` of the dataset's groups
    (episodes) when it has them. Deterministic on CPU for a fixed ``config.seed`` and
    thread count.
    """
    device = _device(config)
    with torch_threads(config.threads):
        fitted = _fit(data, config, device)
    _hand_back(fitted.model, config)
    return fitted


def _hand_back(model: torch.nn.Module, config: GridConfig) -> None:
    """A fit on ``device=auto`` returns its model on the CPU, where every user of a fitted
    GRID (rewards, diagnostics, the model file) reads it, whichever device trained it;
    its config without the fit's ``resume_path``."""
    if config.device == "auto":
        model.cpu()
    if isinstance(model, GridModel):  # the fit is over: a refit from its config starts anew
        model.config = replace(model.config, resume_path=None)


def _device(config: GridConfig) -> torch.device:
    """The device of a fit: ``config.device``, with ``auto`` resolved (``resolve_device``)."""
    device = resolve_device(config.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("config.device is cuda but torch sees no CUDA device")
    if config.stop_on not in ("reconstruction", "total"):
        raise ValueError(f"stop_on must be reconstruction or total; got {config.stop_on!r}")
    return device


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA where torch sees a GPU, else the CPU; any other name as torch reads it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def busy_cores(window_s: float = 0.25) -> float:
    """Cores busy with other processes now: the non-idle share of ``/proc/stat``'s CPU
    time over ``window_s`` seconds, times the CPU count; the 1-minute load average where
    ``/proc/stat`` is missing. Why not the load average alone: it lags by about a minute,
    so a fit that started just after another job ended saw both cores busy and ran on
    one thread."""
    def sample() -> tuple[int, int] | None:
        try:
            with open("/proc/stat") as f:
                fields = [int(v) for v in f.readline().split()[1:9]]
        except (OSError, ValueError):
            return None
        idle = fields[3] + fields[4]  # idle + iowait
        return sum(fields) - idle, sum(fields)

    first = sample()
    if first is None:
        try:
            return os.getloadavg()[0]
        except OSError:  # no load average on this platform either
            return 0.0
    time.sleep(window_s)
    second = sample() or first
    busy, total = second[0] - first[0], second[1] - first[1]
    return (os.cpu_count() or 1) * busy / total if total > 0 else 0.0


def idle_cores() -> int:
    """Cores not busy with other work (``busy_cores``, rounded), at least 1: the fair
    share of a fit that starts now.

    Why not simply every core: torch's threads spin while waiting for each other, so a
    thread that shares its core with another process stalls the others. With one of two
    cores busy, a 2-thread driving fit ran 1.7x slower than a 1-thread one (README)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)
    return max(1, min(cores, round(cores - busy_cores())))


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch's CPU thread count for the duration of a block (0: ``idle_cores()``)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(n if n > 0 else idle_cores())
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _fit(data: GridDataset, config: GridConfig, device: torch.device) -> FittedGrid:
    torch.manual_seed(config.seed)
    model = GridModel(config, data.state_dim, data.n_agents, data.n_actions)
    train_rows, val_rows = data.split(config.val_fraction, config.seed)
    if config.normalise_targets:
        r = data.r[train_rows].astype(np.float64)
        model.target_mean.fill_(float(r.mean()))
        model.target_std.fill_(float(max(r.std(), 1e-8)))
    model.to(device)
    train = _to_batch(data, train_rows, device)
    val = _to_batch(data, val_rows, device) if len(val_rows) else None
    # Train in standardised units; identity when normalise_targets is off.
    train.r = (train.r - model.target_mean) / model.target_std
    if val is not None:
        val.r = (val.r - model.target_mean) / model.target_std

    specific = list(model.specific.parameters())
    specific_ids = {id(q) for q in specific}
    rest = [q for q in model.parameters() if id(q) not in specific_ids]
    lr_s = config.lr if config.lr_specific is None else config.lr_specific
    groups = [{"params": rest, "lr": config.lr}, {"params": specific, "lr": lr_s}]
    # The fused kernel does Adam's update in one pass; the default per-tensor loop on CPU
    # took half of every step for the 1024-wide R_g (measured: 30 ms -> 15 ms per step).
    optim = torch.optim.Adam(groups, fused=device.type in ("cpu", "cuda"))

    gen = torch.Generator().manual_seed(config.seed)
    n = train.r.shape[0]
    kept = FitState(config.resume_path, fit_key(config, device, data.p, data.s, data.a,
                                                 data.r, data.groups))
    done = kept.resume(model, optim, gen)
    writer = None
    if config.log_dir is not None:
        from torch.utils.tensorboard import SummaryWriter  # optional: only when logging

        # A resumed fit's log drops what its last sitting logged after the state it resumes.
        writer = SummaryWriter(log_dir=config.log_dir, purge_step=done.epochs or None)

    bar = tqdm(range(done.epochs, 0 if done.stopped else config.epochs), desc="GRID",
               initial=done.epochs, total=config.epochs, disable=not config.progress,
               leave=False)
    model.train()
    for epoch in bar:
        order = torch.randperm(n, generator=gen).to(device)
        sums = {k: torch.zeros((), device=device) for k in (*LOSS_NAMES, "total")}
        for start in range(0, n, config.batch_size):
            idx = order[start : start + config.batch_size]
            terms = loss_terms(model, _take(train, idx), config)
            optim.zero_grad(set_to_none=True)
            terms["total"].backward()
            optim.step()
            # Accumulate without .item() so the step loop never waits on a device sync.
            for k, v in terms.items():
                sums[k] += v.detach() * len(idx)
        record = {"epoch": epoch, **{f"train/{k}": float(v) / n for k, v in sums.items()}}
        if val is not None:
            record.update({f"val/{k}": v for k, v in _evaluate(model, val, config).items()})
        done.history.append(record)
        done.epochs = epoch + 1
        if writer is not None:
            for k in LOSS_NAMES:
                writer.add_scalar(f"losses/{k}", record[f"train/{k}"], epoch)
            writer.add_scalar("losses/total", record["train/total"], epoch)
            if val is not None:
                writer.add_scalar("val/total", record["val/total"], epoch)
        bar.set_postfix(loss=f"{record['train/total']:.4f}")
        if val is not None:
            done.judge(epoch, record[f"val/{config.stop_on}"], model, config.patience)
        if done.stopped:
            break
        kept.keep(model, optim, gen, done)
    kept.keep(model, optim, gen, done, now=True)  # the finished fit's: a rerun loads it
    bar.close()
    if writer is not None:
        writer.close()
    history, best_epoch = done.history, done.best_epoch
    if done.best_state is not None:
        model.load_state_dict(done.best_state)
    else:
        best_epoch = len(history) - 1
    model.eval()
    rescaling = Rescaling.fit(
        _general_on(model, train),
        tuple(config.rescale_percentiles),  # type: ignore[arg-type]
    )
    return FittedGrid(model=model, rescaling=rescaling, history=history, best_epoch=best_epoch)


@torch.no_grad()
def _general_on(model: GridModel, b: _Batch, chunk: int = 8192) -> np.ndarray:
    """R_g in reward units at every row of a split."""
    parts = []
    for start in range(0, b.s.shape[0], chunk):
        s = b.s[start : start + chunk]
        a = None if b.a is None else b.a[start : start + chunk]
        R_g, _ = model.to_reward_units(model.general_reward(s, a), torch.zeros(()))
        parts.append(R_g.cpu().numpy())
    return np.concatenate(parts)


def fit_general_only(data: GridDataset, target: np.ndarray, config: GridConfig) -> GridModel:
    """The R_g network of ``config`` alone, fitted by least squares to ``target`` (rows,).

    No R_s, no agent identity, no emphasis: a reference for diagnostics. Fitted to the
    true general reward it shows what any function of (s, a) of that size reaches (the
    ceiling); fitted to R_p it is the reward without disentangling. Same optimiser,
    epochs, batches, target standardisation and early stopping (held-out MSE) as ``fit``;
    returns a GridModel whose ``general_reward`` is the fitted function.
    """
    device = _device(config)
    with torch_threads(config.threads):
        torch.manual_seed(config.seed)
        model = GridModel(config, data.state_dim, 1, data.n_actions).to(device)
        y = np.array(target, dtype=np.float64).reshape(-1)
        train_rows, val_rows = data.split(config.val_fraction, config.seed)
        if config.normalise_targets:
            model.target_mean.fill_(float(y[train_rows].mean()))
            model.target_std.fill_(float(max(y[train_rows].std(), 1e-8)))
        yt = torch.as_tensor(y, dtype=torch.float32, device=device)
        yt = (yt - model.target_mean) / model.target_std
        s = torch.from_numpy(data.s).to(device)
        a = None if data.a is None else torch.from_numpy(data.a).to(device)
        optim = torch.optim.Adam(model.general.parameters(), lr=config.lr,
                                 fused=device.type in ("cpu", "cuda"))
        gen = torch.Generator().manual_seed(config.seed)
        tr = torch.from_numpy(train_rows).to(device)
        va = torch.from_numpy(val_rows).to(device)

        def mse(idx: torch.Tensor) -> torch.Tensor:
            pred = model.general_reward(s[idx], None if a is None else a[idx])
            return ((pred - yt[idx]) ** 2).mean()

        kept = FitState(config.resume_path, fit_key(config, device, data.s, data.a, y,
                                                     train_rows, val_rows))
        done = kept.resume(model, optim, gen)
        for epoch in range(done.epochs, 0 if done.stopped else config.epochs):
            kept.keep(model, optim, gen, done)
            model.train()
            order = tr[torch.randperm(len(tr), generator=gen).to(device)]
            for start in range(0, len(order), config.batch_size):
                loss = mse(order[start : start + config.batch_size])
                optim.zero_grad(set_to_none=True)
                loss.backward()
                optim.step()
            done.epochs = epoch + 1
            if len(va) == 0:
                continue
            with torch.no_grad():
                model.eval()
                done.judge(epoch, float(mse(va)), model, config.patience)
            if done.stopped:
                break
        kept.keep(model, optim, gen, done, now=True)  # the finished fit's: a rerun loads it
        if done.best_state is not None:
            model.load_state_dict(done.best_state)
        _hand_back(model, config)
        return model.eval()


class _Objective(torch.nn.Module):
    """Every loss term of one seed's model as one tensor, so torch.func can vmap it."""

    def __init__(self, model: GridModel, config: GridConfig):
        super().__init__()
        self.model = model
        self.config = config

    def forward(self, s: torch.Tensor, a: torch.Tensor | None, p: torch.Tensor,
                r: torch.Tensor) -> torch.Tensor:
        terms = loss_terms(self.model, _Batch(p=p, s=s, a=a, r=r), self.config)
        return torch.stack([terms[k] for k in (*LOSS_NAMES, "total")])


_HELD: GridDataset | None = None
"""The dataset of a ``fit_in_processes`` worker (sent once per process, not per fit)."""


def _hold(data: GridDataset) -> None:
    global _HELD
    _HELD = data


def _fit_held(fn: Callable[..., Any], args: tuple) -> Any:
    return fn(_HELD, *args)


def fit_in_processes(data: GridDataset, jobs: list[tuple[Callable[..., Any], tuple]],
                     workers: int = 0) -> list[Any]:
    """``fn(data, *args)`` for every ``(fn, args)`` of ``jobs`` (``fit``,
    ``fit_general_only``; ``args`` ends with the ``GridConfig``), in up to ``workers``
    processes (0: ``idle_cores()``); the results in the order of ``jobs``.

    Each fit is the computation it is in this process: one torch thread, the same seeded
    generators, so the results are bit-identical to running the jobs one after another
    at ``threads=1`` (``tests/test_grid_stage.py``), and two fits on two idle cores take
    the time of one. A job whose config asks for other than one thread, or a single
    idle core, runs the jobs here, one after another. Processes are spawned (a fork of a
    parent holding torch threads is unsafe) and get ``data`` once each."""
    workers = max(1, min(len(jobs), workers or idle_cores()))
    if workers == 1 or any(args[-1].threads != 1 for _, args in jobs):
        return [fn(data, *args) for fn, args in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    quiet = [(fn, (*args[:-1], replace(args[-1], progress=False))) for fn, args in jobs]
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                             initializer=_hold, initargs=(data,)) as pool:
        futures = [pool.submit(_fit_held, fn, args) for fn, args in quiet]
        return [f.result() for f in futures]


def fit_seeds(datasets: list[GridDataset], configs: list[GridConfig]) -> list[FittedGrid]:
    """Fit several seeds of one configuration at once; the same as ``fit`` per seed.

    ``configs`` differ only in ``seed``; ``datasets`` (one per seed, e.g. the basis task's
    own x per seed) have the same number of rows. Every seed keeps its own weights,
    embeddings, target standardisation, minibatch order and Adam state, initialised
    exactly as ``fit`` would; the seeds' weights are stacked (torch.func) so that one
    batched matmul serves them all, which keeps the cores busy where one seed's small
    matmuls cannot. Results equal the one-seed fits up to floating-point order. Without a
    held-out split only (``val_fraction`` 0): a per-seed early stop would end the batch.
    """
    from torch.func import functional_call, stack_module_state, vmap

    if len(datasets) != len(configs) or not configs:
        raise ValueError("fit_seeds needs one dataset per config, at least one")
    first = configs[0]
    if any(replace(c, seed=first.seed) != first for c in configs):
        raise ValueError("fit_seeds: the configs may differ only in their seed")
    if first.val_fraction > 0:
        raise ValueError("fit_seeds fits without a held-out split (val_fraction 0); "
                         "use fit() per seed for early stopping")
    n = len(datasets[0])
    if any(len(d) != n for d in datasets):
        raise ValueError("fit_seeds: every seed's dataset needs the same number of rows")
    device = _device(first)
    with torch_threads(first.threads):
        models, batches = [], []
        for data, config in zip(datasets, configs, strict=True):
            torch.manual_seed(config.seed)
            model = GridModel(config, data.state_dim, data.n_agents, data.n_actions)
            if config.normalise_targets:
                r = data.r.astype(np.float64)
                model.target_mean.fill_(float(r.mean()))
                model.target_std.fill_(float(max(r.std(), 1e-8)))
            model.to(device).train()
            b = _to_batch(data, np.arange(n), device)
            b.r = (b.r - model.target_mean) / model.target_std
            models.append(model)
            batches.append(b)
        objectives = [_Objective(m, first) for m in models]
        params, buffers = stack_module_state(objectives)
        specific = [k for k in params if k.startswith("model.specific.")]
        rest = [k for k in params if k not in specific]
        lr_s = first.lr if first.lr_specific is None else first.lr_specific
        optim = torch.optim.Adam(
            [{"params": [params[k] for k in rest], "lr": first.lr},
             {"params": [params[k] for k in specific], "lr": lr_s}],
            fused=device.type in ("cpu", "cuda"))
        template = objectives[0]
        no_action = batches[0].a is None

        def one_seed(prm, buf, s, a, p, r):
            return functional_call(template, (prm, buf), (s, None if no_action else a, p, r))

        batched = vmap(one_seed, in_dims=(0, 0, 0, None if no_action else 0, 0, 0))
        s_all = torch.stack([b.s for b in batches])
        p_all = torch.stack([b.p for b in batches])
        r_all = torch.stack([b.r for b in batches])
        a_all = None if no_action else torch.stack([b.a for b in batches])
        gens = [torch.Generator().manual_seed(c.seed) for c in configs]
        histories: list[list[dict]] = [[] for _ in configs]
        names = (*LOSS_NAMES, "total")
        bar = tqdm(range(first.epochs), desc=f"GRID x{len(configs)}",
                   disable=not first.progress, leave=False)
        for epoch in bar:
            order = torch.stack([torch.randperm(n, generator=g) for g in gens]).to(device)
            sums = torch.zeros(len(configs), len(names), device=device)
            for start in range(0, n, first.batch_size):
                idx = order[:, start : start + first.batch_size]
                take = idx.unsqueeze(-1)
                s = torch.gather(s_all, 1, take.expand(-1, -1, s_all.shape[2]))
                a = None if a_all is None else torch.gather(a_all, 1, idx)
                terms = batched(params, buffers, s, a, torch.gather(p_all, 1, idx),
                                torch.gather(r_all, 1, idx))
                optim.zero_grad(set_to_none=True)
                terms[:, -1].sum().backward()  # seeds share no weights: independent grads
                optim.step()
                sums += terms.detach() * idx.shape[1]
            for i, h in enumerate(histories):
                h.append({"epoch": epoch, **{f"train/{k}": float(sums[i, j]) / n
                                             for j, k in enumerate(names)}})
        bar.close()
        fitted = []
        for i, (model, b) in enumerate(zip(models, batches, strict=True)):
            state = {k.removeprefix("model."): v[i].detach().clone()
                     for k, v in {**params, **buffers}.items()}
            model.load_state_dict(state)
            model.eval()
            rescaling = Rescaling.fit(_general_on(model, b),
                                      tuple(first.rescale_percentiles))  # type: ignore[arg-type]
            _hand_back(model, first)
            fitted.append(FittedGrid(model=model, rescaling=rescaling, history=histories[i],
                                     best_epoch=first.epochs - 1))
        return fitted
