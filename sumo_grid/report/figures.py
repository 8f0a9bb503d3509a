"""The cross-simulator report's PNG figures, each drawn from the runs' own files.

Every function writes one PNG (atomically) and returns the markdown that embeds it, or a
sentence saying why it could not be drawn (missing inputs are normal while a study is
partial).
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.atomic import atomic_file
from sumo_grid.envs import SIMULATORS
from sumo_grid.rollout import metrics
from sumo_grid.rollout.runner import run_episodes
from sumo_grid.rollout.video import FilmingPool
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout

FONT = {"title": 11, "label": 10, "tick": 9, "legend": 9}
"""Font sizes (points) legible at the width the report shows a figure (about 900 px)."""
LINE_STYLES = (("o", "-"), ("s", "--"), ("^", "-."), ("D", ":"), ("v", "-"), ("P", "--"))
"""(marker, line style) per policy, so that lines that lie on top of each other show."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> str:
    with atomic_file(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    _plt().close(fig)
    return f"![{path.stem}]({path.name})"


def _sim_rank(sim: str) -> tuple[int, str]:
    """Known simulators first, in their order; any other after them, by name."""
    order = list(SIMULATORS)
    return (order.index(sim) if sim in order else len(order), sim)


def lane_occupancy_bars(frame: pd.DataFrame, scenario, path: Path) -> str:
    """Pooled lane occupancy (paper numbering) per method, greedy evaluation (sampled
    where a run has no greedy rows); a panel per (trained in, evaluated in)."""
    data = frame[frame["n_vehicles"] == (frame["n_vehicles"].max() if len(frame) else 0)]
    if "mode" in data and len(data):
        data = data[data["mode"] == ("greedy" if (data["mode"] == "greedy").any()
                                     else data["mode"].iloc[0])]
    pairs = sorted({(t, e) for t, e in zip(data["trained_in"], data["simulator"], strict=True)
                    if t != "none"}, key=lambda p: (_sim_rank(p[0]), p[0] != p[1], p[1]))
    if not pairs:
        return "(no learned policy evaluated)"
    plt = _plt()
    lanes = scenario.lanes
    fig, axes = plt.subplots(1, len(pairs), figsize=(5.2 * len(pairs), 3.8), squeeze=False)
    for ax, (trained, evaluated) in zip(axes[0], pairs, strict=True):
        here = data[(data["simulator"] == evaluated)
                    & data["trained_in"].isin([trained, "none"])]
        shown = [m.name for m in methods.of_kind("expert", "generalist")
                 if (here["method"] == m.name).any()]
        shown += ["random"] if (here["method"] == "random").any() else []
        width = 0.8 / max(1, len(shown))
        for i, m in enumerate(shown):
            occ = metrics.summarise_lanes(here[here["method"] == m],
                                          scenario)["lane_occupancy_paper"]
            ax.bar(np.arange(lanes) + (i - (len(shown) - 1) / 2) * width,
                   [np.nan if v is None else v for v in occ], width,
                   label=methods.label(m))
        ax.set_xticks(range(lanes), [f"lane {k}" for k in range(lanes)])
        ax.set_ylim(0, 1)
        ax.set_title(f"trained in {trained}, evaluated in {evaluated}")
        ax.set_xlabel("paper lane (0 = leftmost)")
    axes[0][0].set_ylabel("share of steps (pooled)")
    axes[0][0].legend(fontsize=FONT["legend"])
    fig.tight_layout()
    return _save(fig, path)


def finetune_curves(runs: list[Any], path: Path) -> str:
    """Held-out-lane absolute occupancy and general return against environment steps
    during fine-tuning (``DIR/finetune/curves.csv``), a row of two panels per run
    (``curve_rows``)."""
    curves = [(r, pd.read_csv(RunLayout(r.dir).finetune_curves)) for r in runs
              if RunLayout(r.dir).finetune_curves.is_file()]
    curves = [(f"{r.name} (trained in {r.simulator})", c) for r, c in curves if len(c)]
    if not curves:
        return "(no run has fine-tuning curves: DIR/finetune/curves.csv)"
    return curve_rows(curves, path)


def curve_rows(curves: list[tuple[str, pd.DataFrame]], path: Path) -> str:
    """Fine-tuning curves (``finetune/curves.csv`` frames), a row of two panels per
    (title, frame): held-out-lane absolute occupancy and general return against env
    steps, a line per policy with its ± s.e. band, a marker and line style per policy
    so that curves lying on each other stay visible. The fine-tuning stage's plot and
    the report's."""
    plt = _plt()
    fig, axes = plt.subplots(len(curves), 2, figsize=(9.5, 3.4 * len(curves) + 0.6),
                             squeeze=False)
    handles = {}
    for row, (title, c) in zip(axes, curves, strict=True):
        for k, (name, g) in enumerate(c.groupby("policy", sort=True)):
            g = g.sort_values("env_steps")
            marker, style = LINE_STYLES[k % len(LINE_STYLES)]
            for ax, col in zip(row, ("held_out_abs", "return"), strict=True):
                if col not in g:
                    continue
                x, y = g["env_steps"].to_numpy(), g[col].to_numpy(dtype=float)
                # Later lines thinner and with smaller markers: a curve drawn over an
                # earlier one leaves it showing around its edges.
                line, = ax.plot(x, y, marker=marker, linestyle=style,
                                lw=2.6 - 0.35 * k, ms=8 - k, alpha=0.9,
                                markerfacecolor="none" if k % 2 else None)
                if f"{col}_se" in g:
                    se = np.nan_to_num(g[f"{col}_se"].to_numpy(dtype=float))
                    ax.fill_between(x, y - se, y + se, color=line.get_color(), alpha=0.12)
                handles.setdefault(name, line)
        row[0].set_ylabel("held-out lane abs. occupancy", fontsize=FONT["label"])
        row[1].set_ylabel("general return", fontsize=FONT["label"])
        for ax in row:
            # Wrapped: a run's name is wider than its panel.
            ax.set_title(textwrap.fill(title, 48), fontsize=FONT["title"])
            ax.set_xlabel("environment steps", fontsize=FONT["label"])
            ax.tick_params(labelsize=FONT["tick"])
            ax.grid(alpha=0.3)
    fig.legend(list(handles.values()), [methods.finetune_label(n) for n in handles],
               loc="lower center", ncol=min(5, len(handles)), fontsize=FONT["legend"],
               frameon=False)
    fig.tight_layout(rect=(0, 0.1 if len(curves) == 1 else 0.05, 1, 1))
    return _save(fig, path)


def general_reward_vs_speed(runs: list[Any], path: Path) -> str:
    """Learned R_g (binned mean) against speed on each run's recordings, for each run's
    GRID model, beside the true general reward."""
    try:
        from sumo_grid.grid.diagnostics import as_rows, decompose
    except ImportError:
        return "(sumo_grid.grid.diagnostics is not available)"
    models = [r for r in runs if RunLayout(r.dir).grid_model.is_dir()]
    records = [r for r in runs if (RunLayout(r.dir).recordings / "manifest.json").is_file()]
    if not models or not records:
        return "(no run has both a GRID model and recordings)"
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    bins = np.arange(0, 42, 2.0)
    for rec in records:
        data = as_rows(RunLayout(rec.dir).recordings)
        speed = data.rows["speed"].to_numpy(float)
        idx = np.digitize(speed, bins)
        centres = [(bins[i - 1] + 1.0) for i in sorted(set(idx)) if 0 < i < len(bins)]
        truth = data.rows["general_reward"].to_numpy(float)
        ax.plot(centres, [truth[idx == i].mean() for i in sorted(set(idx)) if 0 < i < len(bins)],
                "k--", lw=1, alpha=0.6)
        for m in models:
            general = decompose(RunLayout(m.dir).grid_model, data)["general"]
            ax.plot(centres, [general[idx == i].mean() for i in sorted(set(idx))
                              if 0 < i < len(bins)], marker="o", ms=3,
                    label=f"R_g of {m.name} on {rec.simulator} recordings ({rec.name})")
    ax.set_xlabel("speed after the step (m/s)")
    ax.set_ylabel("mean reward in the speed bin")
    ax.set_title("learned R_g against speed (dashed: true general reward)")
    ax.legend(fontsize=FONT["legend"])
    fig.tight_layout()
    return _save(fig, path)


def transfer_heatmap(matrix: pd.DataFrame, path: Path) -> str:
    """Retained fraction of home return: methods (rows) by trained->evaluated pairs."""
    if not len(matrix):
        return "(no learned policy evaluated)"
    plt = _plt()
    matrix = matrix.assign(pair=matrix["trained_in"] + "→" + matrix["evaluated_in"])
    grid = matrix.pivot_table(index="method", columns="pair", values="retained",
                              aggfunc="first")
    sims = sorted(set(matrix["trained_in"]) | set(matrix["evaluated_in"]), key=_sim_rank)
    order = [f"{t}→{e}" for t in sims for e in (t, *[x for x in sims if x != t])]
    grid = grid.loc[sorted(grid.index, key=methods.rank),
                    [c for c in order if c in grid.columns]]
    values = grid.to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(1.5 * grid.shape[1] + 4.5, 0.4 * grid.shape[0] + 1.8))
    image = ax.imshow(values, cmap="RdYlGn", vmin=0, vmax=max(1.2, np.nanmax(values)),
                      aspect="auto")
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if np.isfinite(values[i, j]):
                ax.text(j, i, f"{values[i, j]:.2f}", ha="center", va="center")
    ax.set_xticks(range(grid.shape[1]), [c.replace("→", "\n→ ") for c in grid.columns])
    ax.set_yticks(range(grid.shape[0]), [methods.label(m, qualified=True) for m in grid.index])
    ax.set_title("return retained (share of home)", fontsize=10)
    ax.set_xlabel("trained in → evaluated in")
    fig.colorbar(image, ax=ax, fraction=0.046)
    fig.tight_layout()
    return _save(fig, path)


def frame_strip(runs: list[Any], scenario, path: Path, frames_per_sim: int = 3) -> str:
    """The GRID generalist of the first run that has one, driving alone in each simulator:
    the evaluate stage's first single-vehicle episode (its seed and episode length;
    greedy where the run evaluated greedily), replayed through the one runner,
    ``frames_per_sim`` frames spread over it. Simulators without an RGB renderer are named."""
    from omegaconf import OmegaConf

    from sumo_grid.envs import make_env
    from sumo_grid.envs.render import AGENT_COLOURS, OTHER
    from sumo_grid.policies.folder import load_policy
    from sumo_grid.rollout.evaluation import env_overrides

    run = next((r for r in runs if (RunLayout(r.dir).policy("generalist") / "policy.json"
                                    ).is_file()), None)
    if run is None:
        return "(no GRID generalist policy in these runs)"
    policy = load_policy(RunLayout(run.dir).policy("generalist"))
    cfg = OmegaConf.create(run.info["config"])
    duration = OmegaConf.select(cfg, "evaluate.duration", default=None)
    # Greedy where the run evaluated greedily (a picture of the policy's own choices).
    deterministic = "greedy" in run.evaluation.get("modes", ["greedy"])
    strips, missing = {}, []
    for sim in SIMULATORS:
        seeds = run.evaluation.get("seeds", {}).get(sim)
        if not seeds:
            missing.append(sim)
            continue
        try:
            env = make_env(scenario, sim, render_mode="rgb_array",
                           **env_overrides(cfg, sim, duration, agents=1))
        except (ValueError, TypeError, NotImplementedError):
            missing.append(sim)
            continue
        try:
            filming = FilmingPool(env)
            (agent,) = filming.possible_agents
            for _ in run_episodes(filming, {agent: policy}, seeds[:1],
                                  deterministic=deterministic):
                pass
        finally:
            env.close()
        if filming.frames:
            picks = np.unique(np.linspace(0, len(filming.frames) - 1, frames_per_sim
                                          ).round().astype(int))
            strips[sim] = (seeds[0], [(int(t), filming.frames[t]) for t in picks])
        else:
            missing.append(sim)
    if not strips:
        return f"(no simulator could render RGB frames: {', '.join(missing)})"
    plt = _plt()
    from matplotlib.patches import Patch

    panels = [(sim, seed, t, f) for sim, (seed, shots) in strips.items() for t, f in shots]
    height, width = panels[0][3].shape[:2]
    fig_w = 9.5
    row_h = fig_w * height / width + 0.35
    fig, axes = plt.subplots(len(panels), 1, figsize=(fig_w, row_h * len(panels) + 0.7),
                             squeeze=False)
    for ax, (sim, seed, t, frame) in zip(axes[:, 0], panels, strict=True):
        ax.imshow(frame, interpolation="nearest")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{sim}, t = {t * scenario.timing.decision_period:g} s "
                     f"(evaluation seed {seed})", fontsize=FONT["label"], loc="left",
                     pad=3)
    legend = [Patch(facecolor=np.array(AGENT_COLOURS[0]) / 255, edgecolor="black",
                    label="the GRID generalist's vehicle (agent 0)"),
              Patch(facecolor=np.array(OTHER) / 255, edgecolor="black",
                    label="background traffic"),
              Patch(facecolor="white", edgecolor="black",
                    label="arrow at the edge: a controlled vehicle off the picture")]
    fig.legend(handles=legend, loc="lower center", ncol=3, fontsize=FONT["legend"],
               frameon=False)
    fig.tight_layout(rect=(0, 0.6 / (row_h * len(panels) + 0.7), 1, 1), h_pad=0.4)
    note = f" (no RGB renderer: {', '.join(missing)})" if missing else ""
    return _save(fig, path) + note


def all_figures(runs: list[Any], frame: pd.DataFrame, matrix: pd.DataFrame, scenario,
                out: Path) -> list[tuple[str, str]]:
    """Every figure of the report: (title, markdown)."""
    return [
        ("Lane occupancy per method and simulator",
         lane_occupancy_bars(frame, scenario, out / "lane_occupancy.png")),
        ("Fine-tuning curves", finetune_curves(runs, out / "finetune_curves.png")),
        ("Learned R_g against speed",
         general_reward_vs_speed(runs, out / "general_reward_vs_speed.png")),
        ("Transfer matrix", transfer_heatmap(matrix, out / "transfer.png")),
        ("The GRID generalist in each simulator",
         frame_strip(runs, scenario, out / "frames.png")),
    ]
