"""Episode traces shared by the SUMO and highway-env tests: random ones for determinism
tests, scripted ones for the parity tests of the merge and exit scenarios."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

import sumo_grid
from sumo_grid.envs.common import Action


def random_trace(env, seed, steps, actions_seed=1) -> list[tuple]:
    """``reset(seed)`` then up to ``steps`` random joint actions: every returned tuple."""
    rng = np.random.default_rng(actions_seed)
    trace = [env.reset(seed=seed)]
    for _ in range(steps):
        if not env.agents:
            break
        trace.append(env.step({a: int(rng.integers(5)) for a in env.agents}))
    return trace


def assert_same(a, b) -> None:
    """Two traces are identical: same steps, same agents, equal arrays and values."""
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            assert u.keys() == v.keys()
            for k in u:
                if isinstance(u[k], np.ndarray):
                    np.testing.assert_array_equal(u[k], v[k])
                else:
                    assert u[k] == v[k]


def drive(scenario, sim: str, actions: Sequence[int], read: Callable, **overrides) -> list:
    """``read(env, step)`` after each step of agent_0 driven by ``actions`` (IDLE once they
    are used up) until its episode ends, on an empty road (``density=0`` unless
    ``overrides`` says otherwise); ``step`` is the step's (obs, rewards, terminations,
    truncations, infos)."""
    env = sumo_grid.make_env(scenario, sim, seed=0, **{"density": 0, **overrides})
    try:
        env.reset(seed=0)
        out = []
        for t in range(env.scenario.timing.max_steps):
            if "agent_0" not in env.agents:
                break
            action = actions[t] if t < len(actions) else Action.IDLE
            out.append(read(env, env.step({"agent_0": int(action)})))
        return out
    finally:
        env.close()
