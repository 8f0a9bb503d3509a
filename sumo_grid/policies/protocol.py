"""The policy protocol every rollout uses, and its one sampling rule.

A policy maps a batch of raw Kinematics observations ``(N, vehicles, features)`` to ``N``
meta-actions. Stochastic choices use exactly one ``rng.random()`` draw per row, turned into
an action by the inverse CDF of the row's action probabilities (``sample_actions``). Learned
(``policies.folder``) and built-in (``policies.builtin``, ``policies.drivers``) policies
all draw through it, so an episode's actions depend only on its own generator, not on
which rows share a batch."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

Rng = np.random.Generator | Sequence[np.random.Generator] | None
"""One generator for a batch, one per row, or None (a fresh unseeded one)."""


@runtime_checkable
class Policy(Protocol):
    """Chooses one meta-action per observation row."""

    def act(self, obs: np.ndarray, *, deterministic: bool = True, rng: Rng = None
            ) -> np.ndarray:
        """(N,) int64 actions for ``obs`` (N, vehicles, features) float32.

        ``rng``: one generator for the batch or one per row; each stochastic row draws
        ``random()`` exactly once from it.
        """


def uniforms(rng: Rng, n: int) -> np.ndarray:
    """One ``random()`` draw per row: from row ``i``'s own generator when ``rng`` is a
    sequence, else ``n`` draws from the one generator (a fresh unseeded one for None)."""
    if rng is None:
        rng = np.random.default_rng()
    if isinstance(rng, np.random.Generator):
        return rng.random(n)
    if len(rng) != n:
        raise ValueError(f"got {len(rng)} generators for {n} observation rows")
    return np.array([g.random() for g in rng])


def sample_actions(probs: np.ndarray, *, deterministic: bool, rng: Rng) -> np.ndarray:
    """Actions from per-row probabilities (N, n_actions): the most likely one, or the
    inverse CDF at one uniform draw per row."""
    probs = np.asarray(probs, dtype=np.float64)
    if deterministic:
        return probs.argmax(axis=1).astype(np.int64)
    cdf = np.cumsum(probs, axis=1)
    u = uniforms(rng, len(probs)) * cdf[:, -1]
    return np.minimum((cdf <= u[:, None]).sum(axis=1), probs.shape[1] - 1).astype(np.int64)
