"""How a population drives: per-agent returns, crashes, speed and lane occupancy.

Computed from agent-step rows (``run_episodes``), the same rows the recordings hold. Lane
occupancy counts the steps an agent spent in each lane while on the road, as in the
paper's Figure 10.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def episode_table(rows: list[dict[str, Any]], lanes: int) -> pd.DataFrame:
    """One row per (episode, agent): return, length, crashed, mean speed, lane shares."""
    frame = pd.DataFrame(rows)
    out = []
    for (episode, agent), g in frame.groupby(["episode", "agent"], sort=True):
        on_road = g[~g["crashed"]]
        steps = np.bincount(on_road["lane"].to_numpy(int), minlength=lanes)[:lanes]
        occ = steps / max(1, len(on_road))
        out.append({"episode": episode, "agent": agent, "p": int(g["p"].iloc[0]),
                    "preferred_lane": int(g["preferred_lane"].iloc[0]),
                    "return": float(g["reward"].sum()),
                    "general_return": float(g["general_reward"].sum()),
                    "length": len(g), "crashed": float(g["crashed"].any()),
                    "mean_speed": float(on_road["speed"].mean()) if len(on_road) else 0.0,
                    **{f"lane_{k}": float(occ[k]) for k in range(lanes)},
                    **{f"steps_lane_{k}": int(steps[k]) for k in range(lanes)}})
    return pd.DataFrame(out)


def summarise(episodes: pd.DataFrame, lanes: int) -> dict[str, dict[str, Any]]:
    """Per-agent means over episodes, the return's standard error, lane occupancy (share
    of all on-road steps, so long episodes weigh more: time spent in each lane), and by
    how much the agent's own preferred lane leads the others."""
    out = {}
    for agent, g in episodes.groupby("agent", sort=True):
        steps = np.array([g[f"steps_lane_{k}"].sum() for k in range(lanes)], dtype=float)
        occ = [float(x) for x in steps / max(1.0, steps.sum())]
        pref = int(g["preferred_lane"].iloc[0])
        others = [o for k, o in enumerate(occ) if k != pref]
        out[agent] = {
            "episodes": len(g), "return": float(g["return"].mean()),
            "return_se": float(g["return"].std(ddof=1) / np.sqrt(len(g))) if len(g) > 1
            else 0.0,
            "general_return": float(g["general_return"].mean()),
            "length": float(g["length"].mean()), "crash_rate": float(g["crashed"].mean()),
            "mean_speed": float(g["mean_speed"].mean()), "preferred_lane": pref,
            "lane_occupancy": occ,
            "own_lane_margin": occ[pref] - max(others) if 0 <= pref < lanes else None,
        }
    return out


def occupancy_markdown(summaries: dict[str, dict[str, dict[str, Any]]], lanes: int) -> str:
    """Markdown: one row per (policy, agent) with its lane shares, crash rate and speed."""
    rows = []
    for policy, agents in summaries.items():
        for agent, m in agents.items():
            occ = m["lane_occupancy"]
            rows.append({"policy": policy, "agent": agent,
                         "preferred": m["preferred_lane"],
                         **{f"lane {k}": f"**{occ[k]:.2f}**" if k == m["preferred_lane"]
                            else f"{occ[k]:.2f}" for k in range(lanes)},
                         "return": f"{m['return']:.1f} ± {m['return_se']:.1f}",
                         "length": f"{m['length']:.1f}",
                         "crash rate": f"{m['crash_rate']:.2f}",
                         "mean speed": f"{m['mean_speed']:.1f}"})
    return pd.DataFrame(rows).to_markdown(index=False)


def plot_occupancy(summary: dict[str, dict[str, Any]], lanes: int, path: Path,
                   title: str) -> None:
    """A Figure-10-like heat map: agents (rows) by lanes (columns), preferred lane boxed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    agents = list(summary)
    grid = np.array([summary[a]["lane_occupancy"] for a in agents])
    fig, ax = plt.subplots(figsize=(1.4 * lanes + 1.5, 0.7 * len(agents) + 1.4))
    image = ax.imshow(grid, vmin=0, vmax=1, cmap="Blues")
    for i, a in enumerate(agents):
        for k in range(lanes):
            ax.text(k, i, f"{grid[i, k]:.2f}", ha="center", va="center",
                    color="white" if grid[i, k] > 0.5 else "black")
        pref = summary[a]["preferred_lane"]
        if 0 <= pref < lanes:
            ax.add_patch(Rectangle((pref - 0.5, i - 0.5), 1, 1, fill=False, lw=2.5,
                                   ec="tab:red"))
    ax.set_xticks(range(lanes), [f"lane {k}" for k in range(lanes)])
    ax.set_yticks(range(len(agents)), agents)
    ax.set_xlabel("SUMO lane index (0 = rightmost); red box: the agent's preferred lane")
    ax.set_title(title)
    fig.colorbar(image, ax=ax, fraction=0.046, label="share of steps")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def lane_counts_markdown(episodes: pd.DataFrame, lanes: int) -> str:
    """The paper's appendix table: per agent, on-road steps in each lane summed over all
    episodes, and the average episode length."""
    rows = []
    for agent, g in episodes.groupby("agent", sort=True):
        pref = int(g["preferred_lane"].iloc[0])
        rows.append({"agent": agent, "preferred": pref,
                     **{f"lane {k}": int(g[f"steps_lane_{k}"].sum()) for k in range(lanes)},
                     "episodes": len(g), "average length": f"{g['length'].mean():.1f}"})
    return pd.DataFrame(rows).to_markdown(index=False)
