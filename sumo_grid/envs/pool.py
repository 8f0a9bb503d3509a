"""Driving environments in workers, one simulation each, stepped in lockstep.

libsumo runs one simulation per process and is not thread safe, so every worker is a
process of its own: a process of this machine (the ``local`` executor; started with
``spawn``, since forking a parent that already holds torch threads or a libsumo simulation
is unsafe) or a Ray actor, which Ray also runs in a process of its own, here or on another
node of a cluster (``executor=ray``). Both serve the same ``_Worker``, and the pool speaks
to them through one send/receive link, so the executor chooses where environments live
and nothing else.

Two ways to step. ``step``/``reset`` answer with the environments' own dicts (every info
key; the episode runner records them). ``step_arrays``/``reset_arrays`` are the training
loop's: one message per worker per step, and the answer in ``StepArrays``, fixed (n,
agents, ...) arrays of what training reads. For the local executor those arrays are numpy
views over one ``multiprocessing.shared_memory`` block that the workers write into, so a
step's message is a few bytes and nothing is pickled or rebuilt per step; a Ray actor
returns its row of the arrays (Ray keeps its own transport) and the pool copies it in.
``inline=True`` steps environment 0 in this process while the workers step the others
(on 2 cores: one worker process, and the learner's own core is not left idle).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import socket
import time
import traceback
from dataclasses import dataclass, field
from multiprocessing import shared_memory
from typing import Any

import numpy as np

from sumo_grid.envs.common import REWARD_COMPONENTS
from sumo_grid.executor import Executor, connect


@dataclass
class EnvSpec:
    """What a pool needs (picklable): the environment each worker builds, and where the
    workers run."""

    scenario: str
    simulator: str = "sumo"
    overrides: dict[str, Any] = field(default_factory=dict)
    """``make_env`` overrides (scenario settings, ``backend``)."""
    executor: Executor = field(default_factory=Executor)
    """Where the workers live (``sumo_grid.executor``); it changes no result."""


@dataclass
class StepResult:
    """One environment's answer to a lockstep step."""

    obs: dict[str, np.ndarray]
    rewards: dict[str, float]
    terminated: dict[str, bool]
    truncated: dict[str, bool]
    infos: dict[str, dict]
    done: bool
    """Every agent of the episode has finished."""
    seconds: float = 0.0
    """Time the worker spent inside ``env.step`` (the rest of a step's wall time is IPC
    and waiting)."""


class StepArrays:
    """The last reset or step of every environment of a pool, as (n, agents, ...) arrays.

    Column ``i`` is ``possible_agents[i]``. A row of an agent that was not live in that
    step (finished earlier in its episode) keeps stale values: the caller tracks who is
    live. With ``buffer`` the arrays are views over it (a shared-memory block); the
    layout depends only on (n, agents, observation shape).
    """

    def __init__(self, n: int, agents: int, obs_shape: tuple[int, ...],
                 buffer: Any = None) -> None:
        k = len(REWARD_COMPONENTS)
        self.shape = (n, agents, tuple(obs_shape))
        fields = [("actions", np.int64, (n, agents)), ("obs", np.float32, (n, agents, *obs_shape)),
                  ("rewards", np.float64, (n, agents)), ("general", np.float64, (n, agents)),
                  ("components", np.float64, (n, agents, k)), ("lane", np.int64, (n, agents)),
                  ("terminated", np.bool_, (n, agents)), ("truncated", np.bool_, (n, agents)),
                  ("crashed", np.bool_, (n, agents)), ("done", np.bool_, (n,)),
                  ("seconds", np.float64, (n,))]
        offset, spans = 0, []
        for name, dtype, shape in fields:
            size = int(np.prod(shape)) * np.dtype(dtype).itemsize
            spans.append((name, dtype, shape, offset))
            offset += -(-size // 8) * 8  # keep every field 8-byte aligned
        self.nbytes = offset
        if buffer is None:
            buffer = bytearray(max(1, offset))
        for name, dtype, shape, start in spans:
            setattr(self, name, np.ndarray(shape, dtype=dtype, buffer=buffer, offset=start))
        self.names = tuple(name for name, _, _ in fields)

    actions: np.ndarray
    """(n, agents) int64: the actions of the next step (written by the pool)."""
    obs: np.ndarray
    """(n, agents, vehicles, features) float32: the observation after the step/reset."""
    rewards: np.ndarray
    """(n, agents) float64: the environment's reward."""
    general: np.ndarray
    """(n, agents) float64: its general part (``info["general_reward"]``)."""
    components: np.ndarray
    """(n, agents, len(REWARD_COMPONENTS)) float64 (``info["rc_<name>"]``)."""
    lane: np.ndarray
    """(n, agents) int64 (``info["lane"]``)."""
    terminated: np.ndarray
    truncated: np.ndarray
    crashed: np.ndarray
    done: np.ndarray
    """(n,) bool: every agent of that episode has finished."""
    seconds: np.ndarray
    """(n,) float64: time the worker spent inside ``env.step``."""

    def row(self, w: int) -> dict[str, np.ndarray]:
        """Environment ``w``'s part of every array but the actions (copies)."""
        return {name: getattr(self, name)[w].copy() for name in self.names if name != "actions"}

    def set_row(self, w: int, row: dict[str, np.ndarray]) -> None:
        """Write a ``row`` answer into environment ``w``'s part."""
        for name, value in row.items():
            getattr(self, name)[w] = value


class _Worker:
    """One environment and the commands a pool sends it, in a worker process or actor."""

    def __init__(self, spec: EnvSpec) -> None:
        import warnings

        warnings.filterwarnings("ignore")  # libsumo's pyarrow version notice (harmless here)
        from sumo_grid.envs import make_env

        self.env = make_env(spec.scenario, simulator=spec.simulator, **spec.overrides)
        self.out: StepArrays | None = None
        self.row, self.shared = 0, False
        self._shm: shared_memory.SharedMemory | None = None

    def attach(self, out: StepArrays, row: int, shared: bool) -> None:
        """Answer array commands in row ``row`` of ``out``; ``shared``: the pool reads
        ``out`` itself (shared memory, or this process), so nothing is sent back."""
        self.out, self.row, self.shared = out, row, shared

    def _attach_shared(self, arg: tuple[str, int, int]) -> None:
        name, n, row = arg
        self._shm = shared_memory.SharedMemory(name=name)  # the pool owns and unlinks it
        shape = self.env.observation_space(self.env.possible_agents[0]).shape
        self.attach(StepArrays(n, len(self.env.possible_agents), shape, self._shm.buf),
                    row, shared=True)

    def _private(self) -> None:
        shape = self.env.observation_space(self.env.possible_agents[0]).shape
        self.attach(StepArrays(1, len(self.env.possible_agents), shape), 0, shared=False)

    def _write(self, obs: dict, rewards: dict | None = None, term: dict | None = None,
               trunc: dict | None = None, infos: dict | None = None, seconds: float = 0.0
               ) -> dict[str, np.ndarray] | None:
        out, w = self.out, self.row
        for i, agent in enumerate(self.env.possible_agents):
            if agent not in obs:
                continue
            out.obs[w, i] = obs[agent]
            if rewards is None:  # a reset
                out.rewards[w, i] = out.general[w, i] = 0.0
                out.components[w, i] = 0.0
                out.terminated[w, i] = out.truncated[w, i] = out.crashed[w, i] = False
                out.lane[w, i] = infos[agent]["lane"] if infos else -1
                continue
            info = infos[agent]
            out.rewards[w, i] = rewards[agent]
            out.general[w, i] = info["general_reward"]
            out.components[w, i] = [info[f"rc_{k}"] for k in REWARD_COMPONENTS]
            out.lane[w, i] = info["lane"]
            out.terminated[w, i] = term[agent]
            out.truncated[w, i] = trunc[agent]
            out.crashed[w, i] = info["crashed"]
        out.done[w] = not self.env.agents
        out.seconds[w] = seconds
        return None if self.shared else out.row(w)

    def handle(self, cmd: str, arg: Any) -> Any:
        """Answer one command (``hello``, ``reset``, ``step``, ``attach``, ``reset_arrays``,
        ``step_arrays``, ``where``, ``close``)."""
        env = self.env
        if cmd == "hello":
            return env.possible_agents, env.scenario, \
                env.observation_space(env.possible_agents[0]).shape
        if cmd == "reset":
            # A seed means one episode: placement never fails, so nothing is retried.
            return env.reset(seed=arg)
        if cmd == "step":
            started = time.perf_counter()
            obs, rew, term, trunc, infos = env.step(arg)
            return StepResult(obs, rew, term, trunc, infos, not env.agents,
                              time.perf_counter() - started)
        if cmd == "attach":
            return self._attach_shared(arg) if arg is not None else self._private()
        if cmd == "reset_arrays":
            obs, infos = env.reset(seed=arg)
            return self._write(obs, infos=infos)
        if cmd == "step_arrays":
            actions = self.out.actions[self.row] if arg is None else arg
            live = set(env.agents)
            started = time.perf_counter()
            result = env.step({a: int(actions[i]) for i, a in enumerate(env.possible_agents)
                               if a in live})
            return self._write(*result, seconds=time.perf_counter() - started)
        if cmd == "where":
            return socket.gethostname(), os.getpid()
        if cmd == "close":
            self.close()
            return None
        raise ValueError(f"unknown command {cmd!r}")

    def close(self) -> None:
        """Close the environment (idempotent)."""
        if self.env is not None:
            self.env.close()
            self.env = None
        if self._shm is not None:
            self.out = None  # the views must go before the block closes
            self._shm.close()
            self._shm = None


def _worker(remote, spec: EnvSpec) -> None:
    """A local worker process: answer the pool's commands over a pipe until ``close``."""
    from sumo_grid.signals import end_on_sigterm

    end_on_sigterm()  # SIGTERM: the same quiet end as Ctrl-C
    worker = None
    try:
        worker = _Worker(spec)
        while True:
            cmd, arg = remote.recv()
            remote.send(("ok", worker.handle(cmd, arg)))
            if cmd == "close":
                break
    except (KeyboardInterrupt, EOFError, BrokenPipeError, ConnectionResetError):
        pass  # interrupted, or the parent is gone: nobody to answer, nothing to print
    except Exception:  # report to the parent instead of dying silently
        with contextlib.suppress(OSError):
            remote.send(("error", traceback.format_exc()))
    finally:
        if worker is not None:
            worker.close()


class _ActorWorker:
    """A Ray actor serving a ``_Worker`` (wrapped with ``ray.remote`` when first used, so
    this module does not import Ray). A failure comes back as the ``("error", traceback)``
    answer a worker process gives."""

    def __init__(self, spec: EnvSpec) -> None:
        self.worker, self.failure = None, None
        try:
            self.worker = _Worker(spec)
        except Exception:
            self.failure = traceback.format_exc()

    def call(self, cmd: str, arg: Any) -> tuple[str, Any]:
        """``("ok", answer)`` or ``("error", traceback)``."""
        if self.failure is not None:
            return "error", self.failure
        try:
            return "ok", self.worker.handle(cmd, arg)
        except Exception:
            return "error", traceback.format_exc()


class _PipeLink:
    """A local worker process and the pipe to it."""

    def __init__(self, ctx: Any, spec: EnvSpec) -> None:
        self.remote, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, spec), daemon=True)
        self.proc.start()
        child.close()

    def send(self, cmd: str, arg: Any) -> None:
        self.remote.send((cmd, arg))

    def recv(self) -> tuple[str, Any]:
        try:
            return self.remote.recv()
        except EOFError:
            return "error", ("the process exited (a script that builds a pool needs an "
                             "`if __name__ == '__main__':` guard)")

    def stop(self) -> None:
        with contextlib.suppress(BrokenPipeError, OSError):
            self.remote.send(("close", None))
        self.proc.join(timeout=10)
        if self.proc.is_alive():
            self.proc.terminate()


class _ActorLink:
    """A Ray actor and the answers still owed by it (in the order they were asked)."""

    def __init__(self, ray: Any, actor_class: Any, spec: EnvSpec) -> None:
        # SPREAD: on a cluster the simulations go to every node, not the first one only.
        self.ray = ray
        self.actor = actor_class.options(scheduling_strategy="SPREAD").remote(spec)
        self.pending: list[Any] = []

    def send(self, cmd: str, arg: Any) -> None:
        self.pending.append(self.actor.call.remote(cmd, arg))

    def recv(self) -> tuple[str, Any]:
        try:
            return self.ray.get(self.pending.pop(0))
        except self.ray.exceptions.RayError as err:
            return "error", f"the Ray actor failed: {' '.join(str(err).split())[:2000]}"

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.ray.get(self.actor.call.remote("close", None), timeout=10)
        with contextlib.suppress(Exception):
            self.ray.kill(self.actor)  # frees its process: one libsumo simulation each


class _InlineLink:
    """An environment in this process: a command runs when its answer is asked for, so
    the pool's other workers step meanwhile. It is served like a Ray actor's worker (a
    failure becomes the ``("error", traceback)`` answer), without Ray."""

    def __init__(self, spec: EnvSpec) -> None:
        self.served = _ActorWorker(spec)
        self.pending: list[tuple[str, Any]] = []

    def send(self, cmd: str, arg: Any) -> None:
        self.pending.append((cmd, arg))

    def recv(self) -> tuple[str, Any]:
        return self.served.call(*self.pending.pop(0))

    def stop(self) -> None:
        if self.served.worker is not None:
            self.served.worker.close()
            self.served.worker = None


_Link = _PipeLink | _ActorLink | _InlineLink


def _links(spec: EnvSpec, n: int, inline: bool) -> list[_Link]:
    # The workers start first (they take seconds to import), the inline env meanwhile.
    remote = n - 1 if inline else n
    if spec.executor.is_ray:
        ray = connect(spec.executor)
        actor_class = ray.remote(_ActorWorker)
        links: list[_Link] = [_ActorLink(ray, actor_class, spec) for _ in range(remote)]
    else:
        ctx = mp.get_context("spawn")
        links = [_PipeLink(ctx, spec) for _ in range(remote)]
    return ([_InlineLink(spec)] if inline else []) + links


class EnvPool:
    """``n`` environments in ``n`` workers; every call addresses all of them at once.

    ``inline``: environment 0 lives in this process (a libsumo simulation then runs here:
    no other may be open in this process meanwhile); the other ``n - 1`` in workers.
    ``shared``: the local executor's array answers travel through shared memory (False:
    pickled like a Ray actor's, the plain path the equivalence tests compare against).
    """

    def __init__(self, spec: EnvSpec, n: int, inline: bool = False,
                 shared: bool = True) -> None:
        if n < 1:
            raise ValueError(f"an environment pool needs n >= 1 processes, got {n}")
        self.n, self.spec, self.simulator = n, spec, spec.simulator
        self.inline = bool(inline)
        self._shm: shared_memory.SharedMemory | None = None
        self._links = _links(spec, n, self.inline)
        for link in self._links:
            link.send("hello", None)
        answers = self._gather(range(n))
        self.possible_agents, self.scenario, obs_shape = answers[0]
        self._attach(obs_shape, shared and not spec.executor.is_ray)
        for link in self._links:
            link.send("where", None)
        here = socket.gethostname()
        self._pids = [pid for i, (host, pid) in enumerate(self._gather(range(n)))
                      if host == here and not (self.inline and i == 0)]

    def _attach(self, obs_shape: tuple[int, ...], shared: bool) -> None:
        """Give every worker its row of the pool's ``StepArrays``."""
        agents = len(self.possible_agents)
        size = StepArrays(self.n, agents, obs_shape).nbytes
        if shared:
            self._shm = shared_memory.SharedMemory(create=True, size=max(1, size))
            self.arrays = StepArrays(self.n, agents, obs_shape, self._shm.buf)
        else:
            self.arrays = StepArrays(self.n, agents, obs_shape)
        self._copied = [True] * self.n
        for i, link in enumerate(self._links):
            if isinstance(link, _InlineLink):
                if link.served.worker is not None:
                    link.served.worker.attach(self.arrays, i, shared=True)
                self._copied[i] = False
                link.send("where", None)  # nothing to attach remotely; keeps answers paired
            elif shared:
                link.send("attach", (self._shm.name, self.n, i))
                self._copied[i] = False
            else:
                link.send("attach", None)
        self._gather(range(self.n))

    def _gather(self, indices) -> list[Any]:
        out = []
        for i in indices:
            status, payload = self._links[i].recv()
            if status == "error":
                self.close()
                raise RuntimeError(f"environment worker {i} failed:\n{payload}")
            out.append(payload)
        return out

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers on this machine (for memory accounting)."""
        return list(self._pids)

    def reset(self, seeds: dict[int, int | None]) -> dict[int, tuple[dict, dict]]:
        """Reset the environments named in ``seeds`` (index -> seed or None to continue)."""
        for i, seed in seeds.items():
            self._links[i].send("reset", seed)
        return dict(zip(seeds, self._gather(seeds), strict=True))

    def step(self, actions: dict[int, dict[str, int]]) -> dict[int, StepResult]:
        """Step the environments named in ``actions`` (index -> agent -> action)."""
        for i, act in actions.items():
            self._links[i].send("step", act)
        return dict(zip(actions, self._gather(actions), strict=True))

    def reset_arrays(self, seeds: dict[int, int | None]) -> StepArrays:
        """``reset`` with the answer in ``self.arrays`` (rows of the environments named)."""
        for i, seed in seeds.items():
            self._links[i].send("reset_arrays", seed)
        self._store(seeds)
        return self.arrays

    def step_arrays(self, actions: np.ndarray) -> StepArrays:
        """Step every environment with ``actions`` ((n, agents) ints, column i for
        ``possible_agents[i]``; an agent that is not live is ignored); the answer is in
        ``self.arrays`` until the next call."""
        self.arrays.actions[:] = actions
        for i, link in enumerate(self._links):  # the inline env steps when gathered,
            link.send("step_arrays",               # so after every worker has been sent
                      self.arrays.actions[i].copy() if self._copied[i] else None)
        self._store(range(self.n))
        return self.arrays

    def _store(self, indices) -> None:
        for i, row in zip(indices, self._gather(indices), strict=True):
            if self._copied[i]:
                self.arrays.set_row(i, row)

    def close(self) -> None:
        """Stop every worker (idempotent)."""
        for link in self._links:
            link.stop()
        self._links = []
        if self._shm is not None:
            self.arrays = None  # views into the block must go before it closes
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    def __enter__(self) -> EnvPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
