"""Populations drawn from distributions stated in the scenario XML.

A ``<group count="N" preferred_lane="drawn">`` gives its N agents preferred lanes drawn by
``lane_weights`` (one weight per lane of the route, 0 = rightmost; by default uniform over
the lanes other than the scenario's held-out lane), and ``<route preferred_route="R"
share="s"/>`` children give a share s of them route R (the rest of the shares: none).

The draw is part of the scenario, not of an episode: it happens once, when the scenario is
loaded, from the seed the XML states (the group's ``seed``, else the population's), so
every episode, every simulator and every worker process of a run has the same population.
It is a quota draw: each lane (route) gets ``round(N x share)`` agents by largest
remainder, ties broken by the seed, and a seeded permutation decides which agents, lanes
and routes drawn independently. So a group of 12 over lanes 1-3 holds exactly 4 of each,
where 12 independent draws leave some lane with 1 agent or none in about 1 seed of 6; the
stated shares hold to within one agent (``|count - N x share| < 1``).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence

import numpy as np

from sumo_grid.scenario.model import AgentSpec


def quota_counts(n: int, weights: Sequence[float], rng: np.random.Generator) -> np.ndarray:
    """Counts per category for ``n`` draws with shares ``weights`` (largest remainder).

    Every count is ``floor(n x share)`` or one more; the extra ones go to the largest
    remainders, equal remainders ordered by ``rng`` so that no category is favoured.
    """
    w = np.asarray(weights, dtype=float)
    exact = n * w / w.sum()
    counts = np.floor(exact).astype(np.int64)
    left = n - int(counts.sum())
    if left:
        frac = exact - counts
        order = np.lexsort((rng.random(len(w)), -frac))  # last key first: remainder, then tie
        counts[order[:left]] += 1
    return counts


def draw_labels(n: int, weights: Sequence[float], rng: np.random.Generator) -> np.ndarray:
    """``n`` category indices with the quota counts of ``weights``, in a seeded order."""
    counts = quota_counts(n, weights, rng)
    return rng.permutation(np.repeat(np.arange(len(counts)), counts))


def preference_key(agent: AgentSpec) -> str:
    """The name of an agent's preference: ``lane_<k>``, ``route_<edges>``, both joined by
    ``+``, or ``no_preference``. Agents with the same key share a preference group (the
    learner of ``ippo.learners=group``, the groups of the GRID embedding spread)."""
    parts = []
    if agent.preferred_lane is not None:
        parts.append(f"lane_{agent.preferred_lane}")
    if agent.preferred_route:
        parts.append("route_" + "-".join(agent.preferred_route))
    return "+".join(parts) or "no_preference"


def population_csv(agents: Sequence[AgentSpec]) -> str:
    """The resolved population as CSV (one row per agent), written beside a run's
    ``run.json`` as ``population.csv``."""
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(["agent", "index", "preferred_lane", "preferred_route", "start_lane",
                  "preference"])
    for a in agents:
        out.writerow([a.name, a.index, "" if a.preferred_lane is None else a.preferred_lane,
                      " ".join(a.preferred_route),
                      "" if a.start_lane is None else a.start_lane, preference_key(a)])
    return buf.getvalue()


__all__ = ["draw_labels", "population_csv", "preference_key", "quota_counts"]
