"""Driving environments in worker processes, one simulation each, stepped in lockstep.

libsumo runs one simulation per process and is not thread safe, so parallel environments
are processes. Workers are started with ``spawn``: forking a parent that already holds torch
threads or a libsumo simulation is unsafe.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class EnvSpec:
    """What a worker needs to build its environment (picklable)."""

    scenario: str
    simulator: str = "sumo"
    overrides: dict[str, Any] = field(default_factory=dict)
    """``make_env`` overrides (scenario settings, ``backend``)."""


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


def _worker(remote, spec: EnvSpec) -> None:
    import warnings

    warnings.filterwarnings("ignore")  # libsumo's pyarrow version notice (harmless here)
    from sumo_grid.envs import make_env

    env = None
    try:
        env = make_env(spec.scenario, simulator=spec.simulator, **spec.overrides)
        remote.send(("ok", (env.possible_agents, env.scenario)))
        while True:
            cmd, arg = remote.recv()
            if cmd == "reset":
                # A seed means one episode: placement never fails, so nothing is retried.
                remote.send(("ok", env.reset(seed=arg)))
            elif cmd == "step":
                started = time.perf_counter()
                obs, rew, term, trunc, infos = env.step(arg)
                remote.send(("ok", StepResult(obs, rew, term, trunc, infos, not env.agents,
                                              time.perf_counter() - started)))
            elif cmd == "close":
                remote.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown command {cmd!r}")
    except (KeyboardInterrupt, EOFError):
        pass
    except Exception:  # report to the parent instead of dying silently
        remote.send(("error", traceback.format_exc()))
    finally:
        if env is not None:
            env.close()


class EnvPool:
    """``n`` environments in ``n`` processes; every call addresses all of them at once."""

    def __init__(self, spec: EnvSpec, n: int) -> None:
        if n < 1:
            raise ValueError(f"an environment pool needs n >= 1 processes, got {n}")
        ctx = mp.get_context("spawn")
        self.n, self.spec, self.simulator = n, spec, spec.simulator
        self._remotes, self._procs = [], []
        for _ in range(n):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, spec), daemon=True)
            proc.start()
            child.close()
            self._remotes.append(parent)
            self._procs.append(proc)
        answers = self._gather(range(n))
        self.possible_agents, self.scenario = answers[0]

    def _gather(self, indices) -> list[Any]:
        out = []
        for i in indices:
            try:
                status, payload = self._remotes[i].recv()
            except EOFError:
                status, payload = "error", ("the process exited (a script that builds a "
                                            "pool needs an `if __name__ == '__main__':` guard)")
            if status == "error":
                self.close()
                raise RuntimeError(f"environment worker {i} failed:\n{payload}")
            out.append(payload)
        return out

    @property
    def pids(self) -> list[int]:
        """Process ids of the workers (for memory accounting)."""
        return [p.pid for p in self._procs if p.pid is not None]

    def reset(self, seeds: dict[int, int | None]) -> dict[int, tuple[dict, dict]]:
        """Reset the environments named in ``seeds`` (index -> seed or None to continue)."""
        for i, seed in seeds.items():
            self._remotes[i].send(("reset", seed))
        return dict(zip(seeds, self._gather(seeds), strict=True))

    def step(self, actions: dict[int, dict[str, int]]) -> dict[int, StepResult]:
        """Step the environments named in ``actions`` (index -> agent -> action)."""
        for i, act in actions.items():
            self._remotes[i].send(("step", act))
        return dict(zip(actions, self._gather(actions), strict=True))

    def close(self) -> None:
        """Stop every worker (idempotent)."""
        for remote in self._remotes:
            with contextlib.suppress(BrokenPipeError, OSError):
                remote.send(("close", None))
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        self._remotes, self._procs = [], []

    def __enter__(self) -> EnvPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
