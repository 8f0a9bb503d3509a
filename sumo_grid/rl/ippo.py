"""Independent PPO: one SB3 ``PPO`` learner per agent, stepped in lockstep.

Each learner has its own parameters and optimiser (no parameter sharing, unlike
SuperSuit's converter). All environments of an ``EnvPool`` advance together; at every
decision each learner acts for its agent in the environments where that agent is still
driving, and an agent that crashed or left adds nothing more until the next episode.

One update = ``n_steps`` lockstep decisions in each environment, then every learner runs
SB3's ``PPO.train`` on exactly the transitions it collected (see ``trajectory``). Each
update starts every environment from a seed derived from (run seed, worker, update), so an
update depends only on the learners' state: a run resumed from ``resume.pt`` finishes
identical to one that was never interrupted.
"""

from __future__ import annotations

import os
import shutil
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from tqdm import tqdm

from sumo_grid.envs.common import REWARD_COMPONENTS
from sumo_grid.rl import checkpoint as ckpt
from sumo_grid.rl.env_pool import EnvPool
from sumo_grid.rl.trajectory import Trajectories, policy_step, state_values
from sumo_grid.seeding import seed_everything, training_seed


def n_processes(requested: int | None) -> int:
    """Environment processes: the configured number, or the machine's CPU count."""
    return int(requested) if requested else max(1, os.cpu_count() or 1)


class ScaledFlatten(BaseFeaturesExtractor):
    """Flattens the observation after multiplying each feature column (the last axis) by
    a fixed factor: the policy sees rescaled inputs, the environment's observation stays
    as it is. The factors are a buffer, not parameters: nothing trains them."""

    def __init__(self, observation_space: spaces.Box, scale: list[float]) -> None:
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        factors = torch.as_tensor(np.asarray(scale, dtype=np.float32))
        if factors.shape != observation_space.shape[-1:]:
            raise ValueError(f"obs_scale has {factors.numel()} factors; the observation has "
                             f"{observation_space.shape[-1]} feature columns")
        self.register_buffer("scale", factors)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.flatten(observations * self.scale, start_dim=1)


def policy_kwargs(cfg: Any) -> dict[str, Any]:
    """The MlpPolicy's keyword arguments: hidden layers, and the scaling extractor when
    ``cfg.obs_scale`` is set."""
    kwargs: dict[str, Any] = {"net_arch": list(cfg.net_arch)}
    scale = getattr(cfg, "obs_scale", None)
    if scale is not None:
        kwargs |= {"features_extractor_class": ScaledFlatten,
                   "features_extractor_kwargs": {"scale": [float(x) for x in scale]}}
    return kwargs


def build_learner(cfg: Any, obs_space: spaces.Space, act_space: spaces.Space,
                  seed: int) -> PPO:
    """A PPO learner built from our config alone (no environment, no unpickling).

    SB3 wants an env only for its spaces; ours come from the ParallelEnv, and rollouts are
    collected here, so the model is set up from the spaces directly.
    """
    model = PPO(
        "MlpPolicy", env=None, learning_rate=cfg.learning_rate,
        # SB3 allocates an n_steps buffer up front; ours are sized per update instead.
        n_steps=cfg.batch_size, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
        gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
        ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
        policy_kwargs=policy_kwargs(cfg), seed=seed, device="cpu",
        _init_setup_model=False)
    model.observation_space, model.action_space, model.n_envs = obs_space, act_space, 1
    model._setup_model()
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def kept_checkpoints(cfg: Any) -> list[int]:
    """Update counts whose weights are kept: the configured ones up to ``updates``, and
    the final update."""
    return sorted({int(c) for c in cfg.checkpoints if 0 <= int(c) <= cfg.updates}
                  | {int(cfg.updates)})


@dataclass
class EpisodeStats:
    """One agent's finished episodes during an update, for TensorBoard and summaries."""

    returns: list[float] = field(default_factory=list)
    lengths: list[int] = field(default_factory=list)
    crashes: list[float] = field(default_factory=list)
    components: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    lanes: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    # the running episode
    ret: float = 0.0
    length: int = 0

    def step(self, reward: float, info: dict[str, Any], done: bool) -> None:
        """Count one transition; close the episode when ``done``."""
        self.ret += reward
        self.length += 1
        for k, v in info["reward_components"].items():
            self.components[k] += v
        if not info["crashed"]:
            self.lanes[int(info["lane"])] += 1
        if done:
            self.returns.append(self.ret)
            self.lengths.append(self.length)
            self.crashes.append(float(info["crashed"]))
            self.ret, self.length = 0.0, 0

    def scalars(self, lanes: int) -> dict[str, float]:
        """Per-episode means: return, length, crash rate, reward components, occupancy."""
        n = max(1, len(self.returns))
        steps = max(1, sum(self.lanes.values()))
        out = {"episode/return": float(np.mean(self.returns)) if self.returns else 0.0,
               "episode/length": float(np.mean(self.lengths)) if self.lengths else 0.0,
               "episode/crash_rate": float(np.mean(self.crashes)) if self.crashes else 0.0,
               "episode/count": float(len(self.returns))}
        out |= {f"reward/{k}": self.components[k] / n for k in REWARD_COMPONENTS}
        out |= {f"lane_occupancy/lane_{k}": self.lanes[k] / steps for k in range(lanes)}
        return out


class Population:
    """The learners of every agent and their lockstep training."""

    def __init__(self, cfg: Any, agents: list[str], obs_space: spaces.Space,
                 act_space: spaces.Space, seed: int) -> None:
        self.cfg, self.agents, self.seed = cfg, list(agents), seed
        torch.set_num_threads(max(1, int(cfg.torch_threads)))
        # Each learner seeds the global RNGs before building its networks: its initial
        # weights depend on (seed, agent index) only.
        self.learners = {a: build_learner(cfg, obs_space, act_space, seed * 1000 + p)
                         for p, a in enumerate(self.agents)}
        seed_everything(seed)
        self.updates_done = 0

    def policies(self) -> dict[str, dict[str, torch.Tensor]]:
        """Every learner's policy state_dict."""
        return {a: m.policy.state_dict() for a, m in self.learners.items()}

    def state(self, key: str) -> dict[str, Any]:
        """Everything ``resume.pt`` holds."""
        return {"key": key, "updates_done": self.updates_done, "rng": ckpt.rng_state(),
                "learners": {a: {"policy": m.policy.state_dict(),
                                 "optimizer": m.policy.optimizer.state_dict(),
                                 "num_timesteps": int(m.num_timesteps),
                                 "n_updates": int(m._n_updates)}
                             for a, m in self.learners.items()}}

    def load_state(self, state: dict[str, Any]) -> None:
        """Continue from a ``state`` written by ``state``."""
        for a, m in self.learners.items():
            s = state["learners"][a]
            m.policy.load_state_dict(s["policy"])
            m.policy.optimizer.load_state_dict(s["optimizer"])
            m.num_timesteps, m._n_updates = s["num_timesteps"], s["n_updates"]
        self.updates_done = int(state["updates_done"])
        ckpt.set_rng_state(state["rng"])

    def collect(self, pool: EnvPool, update: int) -> tuple[dict[str, Trajectories],
                                                          dict[str, EpisodeStats], int]:
        """``n_steps`` lockstep decisions in every environment: each learner's transitions."""
        cfg, n = self.cfg, pool.n
        traj = {a: Trajectories(n, cfg.gamma, cfg.gae_lambda) for a in self.agents}
        stats = {a: EpisodeStats() for a in self.agents}
        answers = pool.reset({w: training_seed(self.seed, w, update) for w in range(n)})
        obs = {w: answers[w][0] for w in range(n)}
        alive = {w: list(self.agents) for w in range(n)}
        for m in self.learners.values():
            m.policy.set_training_mode(False)
        steps = 0
        for _ in range(cfg.n_steps):
            actions: dict[int, dict[str, int]] = {w: {} for w in range(n)}
            chosen: dict[tuple[str, int], tuple[int, float, float]] = {}
            for agent in self.agents:
                workers = [w for w in range(n) if agent in alive[w]]
                if not workers:
                    continue
                batch = np.stack([obs[w][agent] for w in workers])
                acts, values, logps = policy_step(self.learners[agent].policy, batch)
                for i, w in enumerate(workers):
                    actions[w][agent] = int(acts[i])
                    chosen[(agent, w)] = (int(acts[i]), float(values[i]), float(logps[i]))
            results = pool.step(actions)
            steps += n
            # Truncated agents bootstrap from V(final observation): one batch per learner.
            final_values: dict[tuple[str, int], float] = {}
            for agent in self.agents:
                cut = [w for w in range(n) if agent in results[w].truncated
                       and results[w].truncated[agent] and not results[w].terminated[agent]]
                if cut:
                    v = state_values(self.learners[agent].policy,
                                     np.stack([results[w].obs[agent] for w in cut]))
                    final_values |= {(agent, w): float(x) for w, x in zip(cut, v, strict=True)}
            for w in range(n):
                res = results[w]
                for agent in alive[w]:
                    act, value, logp = chosen[(agent, w)]
                    term, trunc = bool(res.terminated[agent]), bool(res.truncated[agent])
                    traj[agent].add(w, obs[w][agent], act, value, logp,
                                    float(res.rewards[agent]), term, trunc,
                                    final_values.get((agent, w), 0.0))
                    stats[agent].step(float(res.rewards[agent]), res.infos[agent],
                                      term or trunc)
                alive[w] = [a for a in alive[w] if not (res.terminated[a] or res.truncated[a])]
                obs[w] = res.obs
            finished = [w for w in range(n) if results[w].done]
            if finished:  # the next episode continues the flowing traffic
                for w, (o, _) in pool.reset(dict.fromkeys(finished)).items():
                    obs[w], alive[w] = o, list(self.agents)
        # Episodes still running at the end of the rollout bootstrap from V(current obs).
        for agent in self.agents:
            workers = [w for w in range(n) if agent in alive[w]]
            if workers:
                v = state_values(self.learners[agent].policy,
                                 np.stack([obs[w][agent] for w in workers]))
                for w, x in zip(workers, v, strict=True):
                    traj[agent].set_last_value(w, float(x))
        return traj, stats, steps

    def learn(self, traj: dict[str, Trajectories]) -> dict[str, dict[str, float]]:
        """One PPO update of every learner on its own transitions; its training losses."""
        losses = {}
        for agent, model in self.learners.items():
            if not len(traj[agent]):
                losses[agent] = {}
                continue
            model.rollout_buffer = traj[agent].to_buffer(model)
            model.num_timesteps += len(traj[agent])
            model._current_progress_remaining = 1.0 - self.updates_done / max(1, self.cfg.updates)
            model.train()
            losses[agent] = {k.replace("train/", "losses/"): float(v)
                             for k, v in model.logger.name_to_value.items()}
            model.logger.dump()
        self.updates_done += 1
        return losses


def train_population(cfg: Any, pool: EnvPool, folder: Path, seed: int, key: str,
                     progress: bool = True, log: Callable[[str], None] = print
                     ) -> dict[str, Any]:
    """Train the population for ``cfg.updates`` updates into ``folder``; resume if possible.

    ``key`` identifies the training inputs: ``resume.pt`` is used only when it carries the
    same key. Returns a summary: updates, env steps, time, kept checkpoints, and the last
    update's per-agent statistics.
    """
    from torch.utils.tensorboard import SummaryWriter

    agents = list(pool.possible_agents)
    lanes = pool.scenario.lanes
    obs_space = _obs_space(pool)
    act_space = spaces.Discrete(5)
    pop = Population(cfg, agents, obs_space, act_space, seed)
    ck_root, resume = folder / "checkpoints", folder / "resume.pt"
    kept = kept_checkpoints(cfg)
    if resume.is_file():
        state = ckpt.load_weights(resume)
        if state.get("key") == key and state["updates_done"] <= cfg.updates:
            pop.load_state(state)
            log(f"resuming after update {pop.updates_done} of {cfg.updates} ({resume})")
    if pop.updates_done == 0:  # a fresh start: drop what another configuration left
        shutil.rmtree(ck_root, ignore_errors=True)
        shutil.rmtree(folder / "tensorboard", ignore_errors=True)
    if pop.updates_done == 0 and 0 in kept:
        ckpt.save_policies(ck_root, 0, pop.policies())
    writer = SummaryWriter(str(folder / "tensorboard"), purge_step=pop.updates_done + 1)
    bar = tqdm(total=cfg.updates, initial=pop.updates_done, desc="ippo", unit="update",
               disable=not progress)
    started, env_steps = time.perf_counter(), 0
    last: dict[str, dict[str, float]] = {}
    try:
        while pop.updates_done < cfg.updates:
            traj, stats, steps = pop.collect(pool, pop.updates_done)
            losses = pop.learn(traj)
            env_steps += steps
            k = pop.updates_done
            last = {a: stats[a].scalars(lanes) for a in agents}
            for a in agents:
                for tag, value in (last[a] | losses[a]).items():
                    writer.add_scalar(f"{a}/{tag}", value, k)
            if k in kept:
                ckpt.save_policies(ck_root, k, pop.policies())
            ckpt.save_torch_atomic(resume, pop.state(key))
            bar.set_postfix({a: f"{last[a]['episode/return']:.1f}" for a in agents})
            bar.update()
    finally:
        bar.close()
        writer.close()
    seconds = time.perf_counter() - started
    return {"updates": pop.updates_done, "env_steps": env_steps, "seconds": seconds,
            "env_steps_per_s": env_steps / seconds if seconds > 0 else 0.0,
            "checkpoints": ckpt.saved_updates(ck_root), "last_update": last}


def _obs_space(pool: EnvPool) -> spaces.Box:
    from sumo_grid.envs import common

    return common.observation_space(pool.scenario)


def load_policies(folder: Path, update: int, cfg: Any, agents: list[str],
                  obs_space: spaces.Space, act_space: spaces.Space) -> dict[str, Any]:
    """The policies of checkpoint ``update``: built from ``cfg``, then given their weights
    (read with ``weights_only=True``, nothing unpickled)."""
    path = folder / "checkpoints" / ckpt.checkpoint_name(update)
    if not path.is_dir():
        raise FileNotFoundError(f"no checkpoint after {update} updates in {path.parent}; "
                                f"saved: {ckpt.saved_updates(path.parent)}")
    out = {}
    for p, agent in enumerate(agents):
        model = build_learner(cfg, obs_space, act_space, p)
        model.policy.load_state_dict(ckpt.load_weights(path / f"{agent}.pt"))
        model.policy.set_training_mode(False)
        out[agent] = model.policy
    return out
