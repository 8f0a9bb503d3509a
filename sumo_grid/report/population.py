"""How a population of vehicles drives, per agent: the markdown table and the Figure-10-like
occupancy heat map the rollout and ippo stages show (figures from ``rollout.metrics``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.atomic import atomic_file
from sumo_grid.rollout.metrics import format_figure


def own_lane_margin(summary: dict[str, Any], preferred: int) -> float | None:
    """Pooled occupancy of the agent's preferred lane minus the most occupied other lane."""
    occ = summary["lane_occupancy_sumo"]
    if not 0 <= preferred < len(occ) or occ[preferred] is None:
        return None
    return occ[preferred] - max(o for k, o in enumerate(occ) if k != preferred)


def lane_counts_table(episodes: pd.DataFrame, preferred: dict[str, int], lanes: int) -> str:
    """The paper's appendix table: per agent, steps in each lane summed over all its
    vehicle-episodes (``metrics.vehicle_episodes``), and the average episode length."""
    rows = []
    for agent, g in episodes.groupby("agent", sort=True):
        rows.append({"agent": agent, "preferred lane": preferred[agent],
                     **{f"lane {k}": int(g[f"steps_lane_{k}"].sum()) for k in range(lanes)},
                     "episodes": len(g), "average length": f"{g['length'].mean():.1f}"})
    return pd.DataFrame(rows).to_markdown(index=False)


def agent_table(per_policy: dict[str, dict[str, dict[str, Any]]], preferred: dict[str, int],
                lanes: int) -> str:
    """Markdown: one row per (policy, agent): pooled lane shares (SUMO numbering, the
    preferred lane in bold), normalised return, length, crash rate and mean speed."""
    rows = []
    for policy, agents in per_policy.items():
        for agent, m in agents.items():
            pref = preferred.get(agent, -1)
            occ = m["lane_occupancy_sumo"]
            rows.append({
                "policy": policy, "agent": agent, "preferred (SUMO)": pref,
                **{f"SUMO lane {k}": "-" if occ[k] is None else
                   (f"**{occ[k]:.2f}**" if k == pref else f"{occ[k]:.2f}")
                   for k in range(lanes)},
                "return": format_figure(m["return"], 1),
                "length": format_figure(m["length"], 1),
                "crash rate": format_figure(m["crash_rate"]),
                "mean speed": format_figure(m["mean_speed"], 1)})
    return pd.DataFrame(rows).to_markdown(index=False)


def plot_agent_occupancy(per_agent: dict[str, dict[str, Any]], preferred: dict[str, int],
                         lanes: int, path: Path, title: str) -> None:
    """Heat map: agents (rows) by SUMO lanes (columns), the preferred lane boxed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    agents = list(per_agent)
    grid = np.array([[np.nan if v is None else v for v in per_agent[a]["lane_occupancy_sumo"]]
                     for a in agents])
    fig, ax = plt.subplots(figsize=(1.4 * lanes + 1.5, 0.7 * len(agents) + 1.4))
    image = ax.imshow(grid, vmin=0, vmax=1, cmap="Blues")
    for i, a in enumerate(agents):
        for k in range(lanes):
            ax.text(k, i, f"{grid[i, k]:.2f}", ha="center", va="center",
                    color="white" if grid[i, k] > 0.5 else "black")
        pref = preferred.get(a, -1)
        if 0 <= pref < lanes:
            ax.add_patch(Rectangle((pref - 0.5, i - 0.5), 1, 1, fill=False, lw=2.5,
                                   ec="tab:red"))
    ax.set_xticks(range(lanes), [f"lane {k}" for k in range(lanes)])
    ax.set_yticks(range(len(agents)), agents)
    ax.set_xlabel("SUMO lane index (0 = rightmost); red box: the agent's preferred lane")
    ax.set_title(title)
    fig.colorbar(image, ax=ax, fraction=0.046, label="share of steps (pooled)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
