"""Episode traces for determinism tests, shared by the SUMO and highway-env tests."""

from __future__ import annotations

import numpy as np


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
