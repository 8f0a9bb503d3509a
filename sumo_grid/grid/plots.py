"""GRID's diagnostic figures as PNGs (``plot_diagnostics``), drawn from the numbers of
``grid.diagnostics``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from sumo_grid.grid.dataset import GridDataset
from sumo_grid.grid.diagnostics import decompose
from sumo_grid.grid.inputs import ModelLike, as_rows


def plot_diagnostics(fitted: ModelLike, data: GridDataset, folder: str | Path,
                     title: str = "", ceiling: ModelLike | None = None) -> list[Path]:
    """Three PNGs in the manner of the paper's figures: learned R_g against speed beside
    the true general term, R_g on crash rows against elsewhere, and R_s per agent by lane
    beside the true preference. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")  # files only; never needs a display
    import matplotlib.pyplot as plt

    from sumo_grid.atomic import write_with_atomic

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    data = as_rows(data)
    rows = data.rows
    parts = decompose(fitted, data)
    general, specific = parts["general"], parts.get("specific")
    truth_g = rows["general_reward"].to_numpy(np.float64)
    crashed = rows["crashed"].to_numpy(bool)
    # R_g's constant offset is arbitrary: align its mean with the truth's on road rows.
    shift = np.mean(truth_g[~crashed]) - np.mean(general[~crashed])
    written = []

    def save(fig, name: str) -> None:
        path = folder / name
        fig.suptitle(title, fontsize=9)
        write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
        plt.close(fig)
        written.append(path)

    # 1. R_g against speed.
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    speed = rows["speed"].to_numpy()
    on = ~crashed
    bins = np.arange(np.floor(speed[on].min()), np.ceil(speed[on].max()) + 1.0, 1.0)
    idx = np.digitize(speed[on], bins)
    centres, g_mean, t_mean = [], [], []
    for k in np.unique(idx):
        m = idx == k
        if m.sum() >= 5:
            centres.append(float(speed[on][m].mean()))
            g_mean.append(float((general[on][m] + shift).mean()))
            t_mean.append(float(truth_g[on][m].mean()))
    ax.plot(centres, t_mean, color="k", lw=4, alpha=0.3, label="true general (speed term)")
    ax.plot(centres, g_mean, color="tab:blue", lw=1.5, marker="o", ms=3, label="learned R_g")
    ax.set_xlabel("speed after the step (m/s)")
    ax.set_ylabel("reward (R_g offset aligned)")
    ax.legend(fontsize=8)
    save(fig, "general_vs_speed.png")

    # 2. R_g at collisions.
    fig, ax = plt.subplots(figsize=(5.5, 4), constrained_layout=True)
    series = [("truth", truth_g), ("learned R_g", general + shift)]
    if ceiling is not None:
        c = decompose(ceiling, data)["general"]
        series.append(("ceiling R_g", c + np.mean(truth_g[on]) - np.mean(c[on])))
    for k, (_, v) in enumerate(series):
        if crashed.any():
            ax.boxplot([v[~crashed], v[crashed]], positions=[3 * k, 3 * k + 1], widths=0.7,
                       showfliers=False)
    ax.set_xticks([3 * k + j for k in range(len(series)) for j in (0, 1)],
                  [f"{name}\n{kind}" for name, _ in series for kind in ("road", "crash")],
                  fontsize=7)
    ax.set_ylabel("general reward (offset aligned)")
    ax.set_title(f"{int(crashed.sum())} crash rows of {len(crashed)}", fontsize=8)
    save(fig, "general_at_collisions.png")

    # 3. R_s per agent by lane.
    if specific is not None:
        lanes = sorted(set(rows["lane"]))
        names = list(data.agents or [str(p) for p in range(data.n_agents)])
        fig, axes = plt.subplots(1, len(names), figsize=(3.2 * len(names), 3.5),
                                 constrained_layout=True, sharey=True, squeeze=False)
        truth_s = rows["specific_reward"].to_numpy(np.float64)
        for p, ax in enumerate(axes[0]):
            mine = data.p == p
            by_lane = pd.DataFrame({"lane": rows["lane"][mine], "learned": specific[mine],
                                    "truth": truth_s[mine]}).groupby("lane").mean()
            by_lane = by_lane.reindex(lanes)
            learned = by_lane["learned"] - np.nanmean(by_lane["learned"])
            truth = by_lane["truth"] - np.nanmean(by_lane["truth"])
            x = np.arange(len(lanes))
            ax.bar(x - 0.2, truth, width=0.4, color="0.7", label="true (centred)")
            ax.bar(x + 0.2, learned, width=0.4, color="tab:green", label="R_s (centred)")
            ax.set_xticks(x, [str(k) for k in lanes])
            ax.set_xlabel("lane")
            ax.set_title(names[p], fontsize=9)
        axes[0][0].set_ylabel("mean specific reward in the lane")
        axes[0][0].legend(fontsize=7)
        save(fig, "specific_by_lane.png")
    return written
