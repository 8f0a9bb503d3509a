"""The learners of one training run, collecting in lockstep and learning apart.

A ``Cohort`` holds one PPO learner per name of a ``LearnerMap``. All environments of an
``EnvPool`` advance together; at every decision every live agent of every environment
gets its action from its learner in ONE stacked forward pass (``rl.stacked``), and an
agent that crashed or left adds nothing more until the next episode. After ``n_steps``
decisions per environment each learner runs SB3's PPO epochs on exactly the transitions
its agents collected (``rl.trajectory``), after the run's relabelling hook (if any) has
chosen the rewards to learn from.

Each update starts every environment from a seed derived from (run seed, worker, update),
so an update depends only on the learners' state: a resumed run finishes identical to one
that was never interrupted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from gymnasium import spaces

from sumo_grid.envs.common import REWARD_COMPONENTS, Action
from sumo_grid.envs.pool import EnvPool
from sumo_grid.policies.folder import NeuralPolicy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl import checkpoint as ckpt
from sumo_grid.rl.episode_stats import EpisodeStats
from sumo_grid.rl.learners import build_learner
from sumo_grid.rl.stacked import StackedPolicies
from sumo_grid.rl.trajectory import RolloutBatch, Trajectories
from sumo_grid.seeding import seed_everything, training_seed

Relabel = Callable[[str, RolloutBatch], np.ndarray]


class Cohort:
    """Every learner of a run, their lockstep collection and their PPO updates."""

    def __init__(self, cfg: Any, learners: LearnerMap, obs_space: spaces.Space,
                 act_space: spaces.Space, seed: int,
                 init: dict[str, NeuralPolicy] | None = None) -> None:
        self.cfg, self.map, self.seed = cfg, learners, seed
        self.obs_space, self.act_space = obs_space, act_space
        self.agents = learners.agents
        self.names = learners.learners
        init = init or {}
        unknown = sorted(set(init) - set(self.names))
        if unknown:
            raise ValueError(f"initial policies for unknown learners {unknown}; "
                             f"learners: {self.names}")
        torch.set_num_threads(max(1, int(cfg.torch_threads)))
        # Each learner seeds the global RNGs before building its networks: its initial
        # weights depend on (seed, learner index) only.
        self.learners = {name: build_learner(cfg, obs_space, act_space, seed * 1000 + i,
                                             init.get(name))
                         for i, name in enumerate(self.names)}
        seed_everything(seed)
        self.stack = StackedPolicies([m.policy for m in self.learners.values()])
        self._index = {a: self.names.index(learners[a]) for a in self.agents}
        self.updates_done = 0
        self.timing: dict[str, float] = {}
        """Seconds spent in each part of the last update (see ``collect``/``learn``)."""

    def policies(self) -> dict[str, Any]:
        """Every learner's live SB3 policy."""
        return {name: m.policy for name, m in self.learners.items()}

    def state(self, key: str) -> dict[str, Any]:
        """Everything ``resume.pt`` holds."""
        return {"key": key, "updates_done": self.updates_done, "rng": ckpt.rng_state(),
                "learners": {name: m.state() for name, m in self.learners.items()}}

    def load_state(self, state: dict[str, Any]) -> None:
        """Continue from a ``state`` written by ``state``."""
        for name, m in self.learners.items():
            m.load_state(state["learners"][name])
        self.updates_done = int(state["updates_done"])
        ckpt.set_rng_state(state["rng"])
        self.stack.refresh()

    def collect(self, pool: EnvPool, update: int, generator: torch.Generator | None = None
                ) -> tuple[dict[str, Trajectories], dict[str, EpisodeStats], int]:
        """``n_steps`` lockstep decisions in every environment with the stacked policies
        (``self.stack``): each learner's transitions, each agent's episode statistics, and
        the env steps taken; actions are sampled with ``generator`` (None: torch's global
        generator, which the learners also draw from).

        The pool answers in arrays (``EnvPool.step_arrays``); live (environment, agent)
        rows are taken in environment order, then in the order of ``self.agents``. The
        seconds spent in each part go to ``self.timing``. Nothing here touches a learner,
        so a learner may train meanwhile in another thread (``rl.training``'s overlap)."""
        cfg, n = self.cfg, pool.n
        clock = {"policy": 0.0, "env": 0.0, "env_compute": 0.0, "reset": 0.0,
                 "bookkeeping": 0.0}
        t0 = time.perf_counter()
        traj = {name: Trajectories(cfg.gamma, cfg.gae_lambda) for name in self.names}
        stats = {a: EpisodeStats() for a in self.agents}
        col = np.array([pool.possible_agents.index(a) for a in self.agents])
        learner_of = np.array([self._index[a] for a in self.agents])
        names = [self.map[a] for a in self.agents]
        out = pool.reset_arrays({w: training_seed(self.seed, w, update) for w in range(n)})
        obs = out.obs[:, col].copy()  # (n, agents, V, F): each agent's current observation
        alive = np.ones((n, len(self.agents)), dtype=bool)
        actions = np.full((n, len(pool.possible_agents)), int(Action.IDLE), dtype=np.int64)
        clock["reset"] += time.perf_counter() - t0
        steps = 0
        for _ in range(cfg.n_steps):
            t = time.perf_counter()
            ws, ks = np.nonzero(alive)
            batch = obs[ws, ks]
            acts, values, logps = self.stack.step(batch, learner_of[ks], generator=generator)
            actions[ws, col[ks]] = acts
            t1 = time.perf_counter()
            out = pool.step_arrays(actions)
            t2 = time.perf_counter()
            compute = float(out.seconds.max())
            steps += n
            cols = col[ks]
            next_obs = out.obs[ws, cols]  # a copy (fancy indexing)
            term, trunc = out.terminated[ws, cols], out.truncated[ws, cols]
            rewards, general = out.rewards[ws, cols], out.general[ws, cols]
            lanes, crashed = out.lane[ws, cols], out.crashed[ws, cols]
            comps = out.components[ws, cols]
            # Truncated agents bootstrap from V(final observation): one batch for all.
            cut = np.flatnonzero(trunc & ~term)
            final = np.zeros(len(ws))
            if len(cut):
                final[cut] = self.stack.values(next_obs[cut], learner_of[ks[cut]])
            t3 = time.perf_counter()
            for i in range(len(ws)):
                w, k = int(ws[i]), int(ks[i])
                reward, done = float(rewards[i]), bool(term[i] or trunc[i])
                info = {"lane": int(lanes[i]), "general_reward": float(general[i]),
                        "crashed": bool(crashed[i]),
                        **{f"rc_{k}": v for k, v in zip(REWARD_COMPONENTS, comps[i].tolist(),
                                                        strict=True)}}
                traj[names[k]].add(w, self.agents[k], batch[i], acts[i], values[i], logps[i],
                                   reward, bool(term[i]), bool(trunc[i]), final[i],
                                   next_obs[i], info)
                stats[self.agents[k]].step(reward, info, done)
            alive[ws, ks] = ~(term | trunc)
            obs[ws, ks] = next_obs
            t4 = time.perf_counter()
            finished = np.flatnonzero(out.done)
            if len(finished):  # the next episode continues the flowing traffic
                out = pool.reset_arrays(dict.fromkeys(finished.tolist()))
                obs[finished] = out.obs[finished][:, col]
                alive[finished] = True
            t5 = time.perf_counter()
            clock["policy"] += (t1 - t) + (t3 - t2)
            clock["env"] += t2 - t1
            # The slowest worker's own stepping; the rest of "env" is IPC and waiting.
            clock["env_compute"] += compute
            clock["bookkeeping"] += t4 - t3
            clock["reset"] += t5 - t4
        # Episodes still running at the end of the rollout bootstrap from V(current obs).
        ws, ks = np.nonzero(alive)
        if len(ws):
            v = self.stack.values(obs[ws, ks], learner_of[ks])
            for w, k, x in zip(ws.tolist(), ks.tolist(), v, strict=True):
                traj[names[k]].set_last_value(w, self.agents[k], float(x))
        clock["collect"] = time.perf_counter() - t0
        self.timing = {f"time/{k}": v for k, v in clock.items()}
        return traj, stats, steps

    def relabelled(self, traj: dict[str, Trajectories], relabel: Relabel | None = None
                   ) -> dict[str, tuple[RolloutBatch, np.ndarray | None]]:
        """Each learner's ``RolloutBatch`` of ``traj`` and the rewards that
        ``relabel(learner, batch)`` returns for it (None without a hook: the
        environment's); learners that collected nothing are left out."""
        out: dict[str, tuple[RolloutBatch, np.ndarray | None]] = {}
        for name in self.names:
            tr = traj[name]
            if not len(tr):
                continue
            batch, rewards = tr.batch(), None
            if relabel is not None:
                rewards = np.asarray(relabel(name, batch), dtype=np.float64)
                if rewards.shape != (len(batch),) or not np.isfinite(rewards).all():
                    raise ValueError(f"the relabelling hook returned rewards of shape "
                                     f"{rewards.shape} (finite: {np.isfinite(rewards).all()})"
                                     f" for learner {name!r}; expected ({len(batch)},) finite")
            out[name] = batch, rewards
        return out

    def train_on(self, traj: dict[str, Trajectories],
                 relabelled: dict[str, tuple[RolloutBatch, np.ndarray | None]]
                 ) -> dict[str, dict[str, float]]:
        """One PPO update of every learner on its own transitions with the rewards of
        ``relabelled`` (``self.relabelled``); each learner's training losses. It changes
        the learners only (not ``self.stack``, nor ``updates_done``: ``finish_update``)."""
        losses: dict[str, dict[str, float]] = {}
        progress = 1.0 - self.updates_done / max(1, int(self.cfg.updates))
        for name, learner in self.learners.items():
            if name not in relabelled:
                losses[name] = {}
                continue
            batch, rewards = relabelled[name]
            buffer = traj[name].to_buffer(self.obs_space, self.act_space, rewards)
            losses[name] = learner.train_on(buffer, progress)
            losses[name]["rewards/learnt_mean"] = float(
                np.mean(rewards if rewards is not None else batch.rewards))
        return losses

    def finish_update(self) -> None:
        """Count the update and let the stacked policies act with the new weights."""
        self.updates_done += 1
        self.stack.refresh()

    def learn(self, traj: dict[str, Trajectories], relabel: Relabel | None = None
              ) -> tuple[dict[str, dict[str, float]], dict[str, RolloutBatch]]:
        """One PPO update of every learner on its own transitions, with the rewards that
        ``relabel(learner, batch)`` returns (None: the environment's), then
        ``finish_update``. Returns each learner's training losses and the batches it
        learnt from."""
        relabelled = self.relabelled(traj, relabel)
        losses = self.train_on(traj, relabelled)
        self.finish_update()
        return losses, {name: batch for name, (batch, _) in relabelled.items()}
