"""Driving environments in workers, one simulation each, stepped in lockstep.

libsumo runs one simulation per process and is not thread safe, so every worker is a
process of its own: a process of this machine (the ``local`` executor; started with
``spawn``, since forking a parent that already holds torch threads or a libsumo simulation
is unsafe) or a Ray actor, which Ray also runs in a process of its own, here or on another
node of a cluster (``executor=ray``). Both serve the same ``_Worker``, and the pool speaks
to them through one send/receive link, so the executor chooses where environments live
and nothing else.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import socket
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np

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


class _Worker:
    """One environment and the commands a pool sends it, in a worker process or actor."""

    def __init__(self, spec: EnvSpec) -> None:
        import warnings

        warnings.filterwarnings("ignore")  # libsumo's pyarrow version notice (harmless here)
        from sumo_grid.envs import make_env

        self.env = make_env(spec.scenario, simulator=spec.simulator, **spec.overrides)

    def handle(self, cmd: str, arg: Any) -> Any:
        """Answer one command (``hello``, ``reset``, ``step``, ``where``, ``close``)."""
        env = self.env
        if cmd == "hello":
            return env.possible_agents, env.scenario
        if cmd == "reset":
            # A seed means one episode: placement never fails, so nothing is retried.
            return env.reset(seed=arg)
        if cmd == "step":
            started = time.perf_counter()
            obs, rew, term, trunc, infos = env.step(arg)
            return StepResult(obs, rew, term, trunc, infos, not env.agents,
                              time.perf_counter() - started)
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


def _worker(remote, spec: EnvSpec) -> None:
    """A local worker process: answer the pool's commands over a pipe until ``close``."""
    worker = None
    try:
        worker = _Worker(spec)
        while True:
            cmd, arg = remote.recv()
            remote.send(("ok", worker.handle(cmd, arg)))
            if cmd == "close":
                break
    except (KeyboardInterrupt, EOFError):
        pass
    except Exception:  # report to the parent instead of dying silently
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


def _links(spec: EnvSpec, n: int) -> list[_PipeLink | _ActorLink]:
    if spec.executor.is_ray:
        ray = connect(spec.executor)
        actor_class = ray.remote(_ActorWorker)
        return [_ActorLink(ray, actor_class, spec) for _ in range(n)]
    ctx = mp.get_context("spawn")
    return [_PipeLink(ctx, spec) for _ in range(n)]


class EnvPool:
    """``n`` environments in ``n`` workers; every call addresses all of them at once."""

    def __init__(self, spec: EnvSpec, n: int) -> None:
        if n < 1:
            raise ValueError(f"an environment pool needs n >= 1 processes, got {n}")
        self.n, self.spec, self.simulator = n, spec, spec.simulator
        self._links = _links(spec, n)
        for link in self._links:
            link.send("hello", None)
        answers = self._gather(range(n))
        self.possible_agents, self.scenario = answers[0]
        for link in self._links:
            link.send("where", None)
        here = socket.gethostname()
        self._pids = [pid for host, pid in self._gather(range(n)) if host == here]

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

    def close(self) -> None:
        """Stop every worker (idempotent)."""
        for link in self._links:
            link.stop()
        self._links = []

    def __enter__(self) -> EnvPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
