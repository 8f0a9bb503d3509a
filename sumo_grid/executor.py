"""Where a run's workers live: processes of this machine (``local``, the default) or Ray
actors and tasks (``ray``, the optional extra ``pip install "sumo_grid[ray]"``), on a local
Ray instance or a cluster.

The executor changes where work runs, never what it computes: an environment pool, the
evaluation seeds and a seed sweep give the same numbers under either. Ray is imported only
when it is asked for, so ``import sumo_grid`` never imports it.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import ModuleType
from typing import Any

EXECUTORS = ("local", "ray")

RAY_REMEDY = 'pip install "sumo_grid[ray]"'


class ExecutorError(ValueError):
    """An executor that cannot be used: unknown, or Ray asked for but not installed."""


@dataclass(frozen=True)
class Executor:
    """Where workers run (picklable; travels with an ``EnvSpec``)."""

    kind: str = "local"
    """``local``: processes of this machine; ``ray``: Ray actors and tasks."""
    address: str | None = None
    """Ray only: the cluster to join (``auto``, ``ray://HOST:10001``, ``HOST:6379``);
    None: the cluster named by ``RAY_ADDRESS``, else a new local Ray instance."""

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise ExecutorError(f"executor={self.kind}: use one of {', '.join(EXECUTORS)}")

    @property
    def is_ray(self) -> bool:
        """Workers are Ray actors and tasks."""
        return self.kind == "ray"


def from_config(cfg: Any) -> Executor:
    """The executor of a run config (``executor``, ``ray_address``); refuse Ray when it is
    not installed, before any work starts."""
    executor = Executor(str(cfg.executor), cfg.ray_address or None)
    if executor.is_ray:
        ray_module()
    return executor


def ray_module(asked: str = "executor=ray", instead: str = "executor=local") -> ModuleType:
    """``import ray``, or one line that names what asked for it and the remedy."""
    try:
        import ray
    except ImportError:
        raise ExecutorError(f"{asked} needs Ray, which is not installed. Fix: "
                            f"{RAY_REMEDY} (or {instead})") from None
    return ray


def connect(executor: Executor) -> ModuleType:
    """The ``ray`` module, connected to the executor's cluster (once per process; a Ray
    worker is connected already)."""
    ray = ray_module()
    if not ray.is_initialized():
        # No dashboard: it is a web server and a few processes a run does not need.
        ray.init(address=executor.address, include_dashboard=False,
                 logging_level="warning")
    return ray
