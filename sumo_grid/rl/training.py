"""The one PPO training loop of sumo_grid: lockstep collection, learning beside it.

IPPO (one learner per agent), the GRID generalist, the BC-initialised AIRL generator,
KL-control fine-tuning and the specialists all train through ``train``: they differ only
in the ``LearnerMap`` (who learns for whom), the initial policies and the rewards learnt
from.

Two schedules (``cfg.overlap``):

- lockstep (``overlap=false``): collect rollout k with the weights of update k, learn on
  it, repeat; the environments wait while the learner learns and the learner waits while
  they step.
- overlap (``overlap=true``): while a learner thread runs the PPO epochs on rollout k,
  the environments collect rollout k + 1 with the weights before that update (one update
  of policy lag, as in IMPALA/APPO and Sample Factory). PPO's ratio is taken against the
  log-probabilities recorded at collection, so the lag enters as a slightly off-policy
  batch, which the clipping bounds. The collector samples from a generator of its own
  (``collection_generator``: seed and update only) and the learner thread alone draws from
  the global generators, so a run is as deterministic as in lockstep; ``resume.pt`` also
  holds the weights that collected the rollout not yet learnt from, which a resumed run
  collects again. The relabelling hook and ``after_update`` run in the collecting thread
  while no collection runs (before the learner starts, after it ends), so a hook may use
  the pool (e.g. a learning-curve evaluation) and sees the batch of the update it labels.

Entry point::

    train(cfg, pool, folder, *, seed, key, learners=None, relabel=None, init=None,
          trainer="ippo", progress=True, log=print, policy_dirs=None) -> summary

- ``cfg``: PPO and loop settings with ``IppoConfig``'s fields (``updates``, ``n_steps``,
  ``batch_size``, ``n_epochs``, ``learning_rate``, ``gamma``, ``gae_lambda``, ``ent_coef``,
  ``clip_range``, ``vf_coef``, ``max_grad_norm``, ``net_arch``, ``obs_scale``,
  ``torch_threads``, ``checkpoints``).
- ``learners``: a ``LearnerMap`` (default ``cfg.learners``, else one learner per agent).
- ``init``: learner name -> ``NeuralPolicy`` to warm-start from (its architecture and
  weights; the optimiser starts afresh). KL-control and AIRL start from their prior.
- ``key``: identifies the training inputs; ``folder/resume.pt`` is used only when it
  carries the same key, so a killed run continues where it stopped and ends identical to
  an uninterrupted one.

The relabelling hook. ``relabel(learner, batch) -> rewards`` is called once per update for
each learner with the ``RolloutBatch`` its agents collected (``rl.trajectory``), before
returns and advantages are computed; it returns the (T,) rewards to learn from. The
truncation bootstrap (gamma * V(final obs)) is added AFTER it, so hooks see and return
plain per-step rewards. The identity ``lambda name, b: b.rewards`` gives exactly the
update without a hook. Uses: the generalist's rescaled R_g, KL-control's
``r + beta * (log pi_prior - log pi)`` (``batch.log_probs`` is log pi of the behaviour
policy, i.e. the weights before this update), AIRL's ``log D - log(1 - D)``, the
fine-tuning task reward.

A hook object may also define (each optional):

- ``after_update(update, batches, policies) -> dict[str, float] | None``: called after
  every PPO update with the update count, each learner's ``RolloutBatch`` of that update
  and the live SB3 policies; e.g. AIRL's discriminator step. Returned scalars go to
  TensorBoard under ``hook/``.
- ``state_dict() -> dict`` / ``load_state_dict(state)``: saved into and restored from
  ``resume.pt`` (tensors and plain containers only), so a resumed AIRL run continues with
  its discriminator.

Outputs in ``folder``: ``learners.json``, ``checkpoints/update_NNNNNN/<learner>/`` (policy
folders, at ``cfg.checkpoints`` and the final update), the final policy of each learner
at ``policy_dirs[learner]`` (default ``folder/policies/<learner>/``), ``resume.pt``,
``updates.csv`` (per update: env steps, seconds, where the time went, resident memory of
the learner and of the workers), and ``tensorboard/`` with env steps on the x-axis.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from tqdm import tqdm

from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs import common
from sumo_grid.envs.pool import EnvPool
from sumo_grid.policies.drivers import records_drivers
from sumo_grid.policies.folder import NeuralPolicy, load_policy, save_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl import checkpoint as ckpt
from sumo_grid.rl.cohort import Cohort, Relabel


def n_processes(requested: int | None) -> int:
    """Environment processes: the configured number, or the machine's CPU count (the one
    rule for training, recording and evaluation pools)."""
    return int(requested) if requested else max(1, os.cpu_count() or 1)


def kept_checkpoints(cfg: Any) -> list[int]:
    """Update counts whose weights are kept: the configured ones up to ``updates``, and
    the final update."""
    return sorted({int(c) for c in cfg.checkpoints if 0 <= int(c) <= cfg.updates}
                  | {int(cfg.updates)})


def recorded_checkpoints(cfg: Any) -> list[int]:
    """The checkpoints to record: ``record.checkpoints``, or every one ``ippo`` kept."""
    chosen = [int(c) for c in cfg.record.checkpoints] or kept_checkpoints(cfg.ippo)
    kept = kept_checkpoints(cfg.ippo)
    missing = [c for c in chosen if c not in kept]
    if missing:
        raise ValueError(f"record.checkpoints {missing} are not kept by the ippo stage "
                         f"(kept: {kept}); add them to ippo.checkpoints")
    return sorted(set(chosen))


def recorded_levels(cfg: Any) -> list[int]:
    """The levels the record stage records: with ``record.demonstrators=drivers`` the
    indices of ``record.epsilons``, else the IPPO checkpoints (``recorded_checkpoints``)."""
    if records_drivers(cfg):
        return list(range(len(cfg.record.epsilons)))
    return recorded_checkpoints(cfg)


def rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` in MiB (Linux ``/proc``; NaN elsewhere)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def checkpoint_policies(folder: str | Path, update: int) -> dict[str, NeuralPolicy]:
    """The policy of every AGENT at checkpoint ``update`` of a training folder (agents
    sharing a learner share one ``NeuralPolicy``)."""
    folder = Path(folder)
    path = folder / "checkpoints" / ckpt.checkpoint_name(update)
    if not path.is_dir():
        raise FileNotFoundError(f"no checkpoint after {update} updates in {path.parent}; "
                                f"saved: {ckpt.saved_updates(path.parent)}")
    mapping = LearnerMap.from_json((folder / "learners.json").read_text())
    loaded = {name: load_policy(path / name) for name in mapping.learners}
    return {a: loaded[mapping[a]] for a in mapping.agents}


def _default_map(cfg: Any, pool: EnvPool) -> LearnerMap:
    kind = getattr(cfg, "learners", None) or "per_agent"
    mapping = LearnerMap.from_config(str(kind), pool.scenario)
    agents = list(pool.possible_agents)
    if mapping.agents != agents:  # scenario overrides may drop agents
        mapping = LearnerMap(tuple(p for p in mapping.pairs if p[0] in agents))
    return mapping


def train(cfg: Any, pool: EnvPool, folder: str | Path, *, seed: int, key: str,
          learners: LearnerMap | None = None, relabel: Relabel | None = None,
          init: dict[str, NeuralPolicy] | None = None, trainer: str = "ippo",
          progress: bool = True, log: Callable[[str], None] = print,
          policy_dirs: dict[str, Path] | None = None) -> dict[str, Any]:
    """Train ``cfg.updates`` lockstep PPO updates into ``folder`` (see the module
    docstring); resume when ``folder/resume.pt`` has the same ``key``. Returns a summary:
    updates, env steps, time, steps/s, kept checkpoints, final policy folders, the mean
    time breakdown per update and the last update's per-agent statistics."""
    from torch.utils.tensorboard import SummaryWriter

    folder = Path(folder)
    mapping = learners or _default_map(cfg, pool)
    mapping.check_covers(pool.possible_agents)
    lanes = pool.scenario.lanes
    trained_in = pool.simulator
    cohort = Cohort(cfg, mapping, common.observation_space(pool.scenario),
                    spaces.Discrete(len(common.Action)), seed, init)
    ck_root, resume = folder / "checkpoints", folder / "resume.pt"
    kept = kept_checkpoints(cfg)
    env_steps, rows, behaviour = 0, [], None
    if resume.is_file():
        state = ckpt.load_weights(resume)
        if state.get("key") == key and state["updates_done"] <= cfg.updates:
            cohort.load_state(state)
            env_steps = int(state.get("env_steps", 0))
            if relabel is not None and hasattr(relabel, "load_state_dict") and "hook" in state:
                relabel.load_state_dict(state["hook"])
            rows = _read_rows(folder / "updates.csv", cohort.updates_done)
            behaviour = state.get("behaviour")
            log(f"resuming after update {cohort.updates_done} of {cfg.updates} ({resume})")
        else:  # said, since a run that was meant to go on then costs a whole training
            why = (f"after {state['updates_done']} updates, more than the {cfg.updates} "
                   "asked" if state.get("key") == key else
                   f"for other training inputs (key {state.get('key')}, this run's {key}: "
                   "another config, its upstream stages, or an older sumo_grid's key rule)")
            log(f"not resuming {resume}: written {why}; training from update 0")
    if cohort.updates_done == 0:  # a fresh start: drop what another configuration left
        for stale in (ck_root, folder / "tensorboard", folder / "policies"):
            shutil.rmtree(stale, ignore_errors=True)
    write_text_atomic(folder / "learners.json", mapping.to_json() + "\n")

    def save_checkpoint(k: int) -> None:
        ckpt.save_checkpoint(ck_root, k, cohort.policies(), scenario=pool.scenario,
                             trained_in=trained_in, trainer=trainer)

    if cohort.updates_done == 0 and 0 in kept:
        save_checkpoint(0)
    writer = SummaryWriter(str(folder / "tensorboard"), purge_step=env_steps + 1)
    bar = tqdm(total=cfg.updates, initial=cohort.updates_done, desc=trainer, unit="update",
               disable=not progress)
    started = time.perf_counter()
    run_steps = 0
    last: dict[str, dict[str, float]] = {}
    after = getattr(relabel, "after_update", None)
    overlap = bool(getattr(cfg, "overlap", False))
    if overlap and behaviour is not None:
        # The rollout still to learn from is collected again by the weights that did.
        cohort.stack.load_weights(behaviour)
    learner_thread = ThreadPoolExecutor(1, thread_name_prefix="learner") if overlap else None
    pending = None
    try:
        while cohort.updates_done < cfg.updates:
            t0 = time.perf_counter()
            k = cohort.updates_done
            if not overlap:
                traj, stats, steps = cohort.collect(pool, k)
                timing = dict(cohort.timing)
                t_learn = time.perf_counter()
                losses, batches = cohort.learn(traj, relabel)
                timing["time/learn"] = time.perf_counter() - t_learn
                behaviour = None
            else:
                timing = {}
                if pending is None:  # the first update (of this run): nothing collected yet
                    pending = cohort.collect(pool, k, collection_generator(seed, k))
                    timing = dict(cohort.timing)
                    cohort.stack.refresh()  # a resumed run: back to the learners' weights
                traj, stats, steps = pending
                relabelled = cohort.relabelled(traj, relabel)
                batches = {name: b for name, (b, _) in relabelled.items()}
                learning = learner_thread.submit(_timed, cohort.train_on, traj, relabelled)
                pending = None
                if k + 1 < cfg.updates:  # the next rollout, with the weights of update k
                    pending = cohort.collect(pool, k + 1, collection_generator(seed, k + 1))
                    timing = _add(timing, cohort.timing)
                t_wait = time.perf_counter()
                losses, learn_seconds = learning.result()
                timing |= {"time/learn": learn_seconds,
                           "time/learn_wait": time.perf_counter() - t_wait}
                behaviour = cohort.stack.weights()  # what collected ``pending``
                cohort.finish_update()
            hook_scalars = after(cohort.updates_done, batches, cohort.policies()) \
                if after is not None else None
            env_steps += steps
            run_steps += steps
            k = cohort.updates_done
            last = {a: stats[a].scalars(lanes) for a in mapping.agents}
            for a in mapping.agents:
                for tag, value in last[a].items():
                    writer.add_scalar(f"{a}/{tag}", value, env_steps)
            for name in mapping.learners:
                for tag, value in losses[name].items():
                    writer.add_scalar(f"{name}/{tag}", value, env_steps)
            for tag, value in (hook_scalars or {}).items():
                writer.add_scalar(f"hook/{tag}", float(value), env_steps)
            seconds = time.perf_counter() - t0
            row = {"update": k, "env_steps": env_steps, "seconds": seconds,
                   **_timing_columns(timing, overlap), "rss_learner_mb": rss_mb(os.getpid()),
                   "rss_workers_mb": float(sum(rss_mb(p) for p in pool.pids))}
            rows.append(row)
            for tag, value in row.items():
                if tag.startswith(("time/", "rss_")):
                    writer.add_scalar(f"{'timing' if tag.startswith('time') else 'memory'}/"
                                      f"{tag.split('/')[-1]}", value, env_steps)
            writer.add_scalar("timing/env_steps_per_s", steps / seconds, env_steps)
            if k in kept:
                save_checkpoint(k)
            state = cohort.state(key) | {"env_steps": env_steps}
            if behaviour is not None:
                state["behaviour"] = behaviour
            if relabel is not None and hasattr(relabel, "state_dict"):
                state["hook"] = relabel.state_dict()
            ckpt.save_torch_atomic(resume, state)
            write_text_atomic(folder / "updates.csv", _csv(rows))
            bar.set_postfix({a: f"{last[a]['episode/return']:.1f}" for a in mapping.agents})
            bar.update()
    finally:
        if learner_thread is not None:
            learner_thread.shutdown(wait=True)
        bar.close()
        writer.close()
    seconds = time.perf_counter() - started
    finals = {}
    for name, policy in cohort.policies().items():
        target = Path(policy_dirs[name]) if policy_dirs and name in policy_dirs \
            else folder / "policies" / name
        finals[name] = str(save_policy(target, policy, scenario=pool.scenario,
                                       trained_in=trained_in, trainer=trainer,
                                       extra={"updates": cohort.updates_done,
                                              "env_steps": env_steps, "learner": name,
                                              "agents": mapping.agents_of(name)}))
    breakdown = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]
                 if k.startswith("time/")} if rows else {}
    return {"updates": cohort.updates_done, "env_steps": env_steps,
            "env_steps_this_run": run_steps, "seconds": seconds,
            "env_steps_per_s": run_steps / seconds if seconds > 0 and run_steps else 0.0,
            "checkpoints": ckpt.saved_updates(ck_root), "policies": finals,
            "learners": dict(mapping.pairs), "time_per_update": breakdown,
            "last_update": last}


TIMING = ("time/policy", "time/env", "time/env_compute", "time/reset", "time/bookkeeping",
          "time/collect", "time/learn")
"""The per-update timing columns of ``updates.csv`` (seconds); an overlapped run adds
``time/learn_wait``, the collector's wait for the learner after its rollout."""


def collection_generator(seed: int, update: int) -> torch.Generator:
    """The generator an overlapped run samples the actions of update ``update``'s rollout
    from: it depends on (seed, update) only, so the rollout does not depend on what the
    learner thread draws meanwhile, and a resumed run collects it again identically."""
    state = np.random.SeedSequence([int(seed), int(update)]).generate_state(2, np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


def _timed(fn: Callable[..., Any], *args: Any) -> tuple[Any, float]:
    started = time.perf_counter()
    return fn(*args), time.perf_counter() - started


def _add(a: dict[str, float], b: dict[str, float]) -> dict[str, float]:
    return {k: a.get(k, 0.0) + b.get(k, 0.0) for k in a.keys() | b.keys()}


def _timing_columns(timing: dict[str, float], overlap: bool) -> dict[str, float]:
    """``timing`` in the fixed column order (a part that did not run: 0 s)."""
    keys = TIMING + (("time/learn_wait",) if overlap else ())
    return {k: float(timing.get(k, 0.0)) for k in keys}


def _csv(rows: list[dict[str, Any]]) -> str:
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(rows[0]))
    w.writeheader()
    w.writerows(rows)
    return out.getvalue()


def _read_rows(path: Path, upto: int) -> list[dict[str, Any]]:
    """The rows of ``updates.csv`` for updates 1..``upto`` (a resumed run keeps them)."""
    if not path.is_file():
        return []
    with path.open() as fh:
        rows = [{k: int(v) if k in ("update", "env_steps") else float(v)
                 for k, v in r.items()} for r in csv.DictReader(fh)]
    return [r for r in rows if r["update"] <= upto]
