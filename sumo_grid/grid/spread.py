"""How close the learnt embeddings w_p of agents with the same preference are
(``embedding_spread``), the agents grouped by preference as the recordings give it
(``preference_groups``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.inputs import ModelLike, as_model, as_rows


def preference_groups(data: GridDataset) -> dict[str, list[str]]:
    """Agents by preference, from the recorded rows: ``lane_<k>`` (and ``+route_<r>``
    where the recordings carry a ``preferred_route`` column), in agent order."""
    rows = as_rows(data).rows
    cols = [c for c in ("preferred_lane", "preferred_route") if c in rows.columns]
    first = rows.groupby("agent", sort=False)[cols].first()
    groups: dict[str, list[str]] = {}
    for name in data.agents:
        lane = first.loc[name, "preferred_lane"]
        key = "no_preference" if pd.isna(lane) or int(lane) < 0 else f"lane_{int(lane)}"
        route = first.loc[name, "preferred_route"] if "preferred_route" in cols else ""
        if isinstance(route, str) and route:
            key = ("" if key == "no_preference" else key + "+") + f"route_{route}"
        groups.setdefault(key, []).append(name)
    return groups


def _spread(w: np.ndarray, labels: np.ndarray) -> tuple[float | None, float | None]:
    """(within, between) of ``embedding_spread`` for embeddings ``w`` grouped by ``labels``."""
    def mean_pairwise(x: np.ndarray) -> float:
        d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=-1)
        return float(d[np.triu_indices(len(x), 1)].mean())

    groups = [w[labels == k] for k in np.unique(labels)]
    multi = [x for x in groups if len(x) > 1]
    within = float(np.mean([mean_pairwise(x) for x in multi])) if multi else None
    centroids = np.array([x.mean(axis=0) for x in groups])
    return within, (mean_pairwise(centroids) if len(groups) > 1 else None)


def embedding_spread(fitted: ModelLike, data: GridDataset, permutations: int = 2000
                     ) -> dict[str, Any]:
    """How close the learnt embeddings w_p of agents with the same preference are.

    ``within``: mean over preference groups of two or more agents of the mean pairwise
    Euclidean distance of their w_p; ``between``: mean pairwise distance of the groups'
    centroids; ``ratio`` = between / within (scale-free: w_p has no fixed scale or sign),
    larger when groups separate. Random embeddings give a ratio below 1 (a centroid of
    m agents varies 1/sqrt(m) as much), so the ratio is judged against ``permutations``
    random regroupings of the same agents into groups of the same sizes: ``null_ratio``
    is their median, ``p_value`` the share at or above the observed ratio (with the
    observed one counted). ``nearest_own``: share of agents (in groups of two or more)
    nearer the centroid of the rest of their group than any other group's centroid. Also
    every agent's w_p and the groups.
    """
    data = as_rows(data)
    w = as_model(fitted).embeddings.detach().cpu().double().numpy()
    index = {name: p for p, name in enumerate(data.agents)}
    groups = preference_groups(data)
    order = [index[a] for v in groups.values() for a in v]
    w = w[order]  # agents in group order
    labels = np.repeat(np.arange(len(groups)), [len(v) for v in groups.values()])
    within, between = _spread(w, labels)
    ratio = between / within if within and between is not None else None
    null, p_value = None, None
    if ratio is not None and permutations:
        rng = np.random.default_rng(0)
        draws = []
        for _ in range(permutations):
            a, b = _spread(w, rng.permutation(labels))
            draws.append(b / a if a else np.inf)
        null = float(np.median(draws))
        p_value = (1 + int(np.sum(np.asarray(draws) >= ratio))) / (1 + permutations)
    centroids = [w[labels == k].mean(axis=0) for k in range(len(groups))]
    hits, total = 0, 0
    for i, k in enumerate(labels):
        mine = np.flatnonzero(labels == k)
        if len(mine) < 2:
            continue
        own = w[mine[mine != i]].mean(axis=0)
        near = np.linalg.norm(w[i] - own)
        hits += int(all(near < np.linalg.norm(w[i] - c)
                        for j, c in enumerate(centroids) if j != k))
        total += 1
    return {
        "within": within, "between": between, "ratio": ratio, "null_ratio": null,
        "p_value": p_value, "nearest_own": hits / total if total else None,
        "groups": groups,
        "embeddings": {a: [float(v) for v in w[order.index(p)]] for a, p in index.items()},
    }
