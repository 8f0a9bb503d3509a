"""The cross-simulator report's PNG figures, each drawn from the runs' own files.

Every function writes one PNG (atomically) and returns the markdown that embeds it, or a
sentence saying why it could not be drawn (missing inputs are normal while a study is
partial).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.atomic import atomic_file
from sumo_grid.report import paper
from sumo_grid.rollout import metrics

SIMULATORS = ("sumo", "highway")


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


def lane_occupancy_bars(frame: pd.DataFrame, scenario, path: Path) -> str:
    """Pooled lane occupancy (paper numbering) per method; a panel per (trained in,
    evaluated in)."""
    data = frame[frame["n_vehicles"] == 3]
    pairs = sorted({(t, e) for t, e in zip(data["trained_in"], data["simulator"], strict=True)
                    if t != "none"}, key=lambda p: (SIMULATORS.index(p[0]), p[0] != p[1]))
    if not pairs:
        return "(no learned policy evaluated)"
    plt = _plt()
    lanes = scenario.lanes
    fig, axes = plt.subplots(1, len(pairs), figsize=(5.2 * len(pairs), 3.8), squeeze=False)
    for ax, (trained, evaluated) in zip(axes[0], pairs, strict=True):
        here = data[(data["simulator"] == evaluated)
                    & data["trained_in"].isin([trained, "none"])]
        methods = [m for m in ("ippo", "generalist", "bc", "airl", "random")
                   if (here["method"] == m).any()]
        width = 0.8 / max(1, len(methods))
        for i, m in enumerate(methods):
            occ = metrics.summarise(here[here["method"] == m], scenario)["lane_occupancy_paper"]
            ax.bar(np.arange(lanes) + (i - (len(methods) - 1) / 2) * width,
                   [np.nan if v is None else v for v in occ], width,
                   label=paper.LABELS.get(m, m))
        ax.set_xticks(range(lanes), [f"lane {k}" for k in range(lanes)])
        ax.set_ylim(0, 1)
        ax.set_title(f"trained in {trained}, evaluated in {evaluated}")
        ax.set_xlabel("paper lane (0 = leftmost)")
    axes[0][0].set_ylabel("share of steps (pooled)")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def finetune_curves(runs: list[Any], path: Path) -> str:
    """Held-out-lane absolute occupancy against environment steps during fine-tuning
    (``DIR/finetune/curves.csv``), one panel per run."""
    curves = [(r, pd.read_csv(r.dir / "finetune" / "curves.csv")) for r in runs
              if (r.dir / "finetune" / "curves.csv").is_file()]
    curves = [(r, c) for r, c in curves if len(c)]
    if not curves:
        return "(no run has fine-tuning curves: DIR/finetune/curves.csv)"
    plt = _plt()
    fig, axes = plt.subplots(1, len(curves), figsize=(5 * len(curves), 3.6), squeeze=False)
    for ax, (run, c) in zip(axes[0], curves, strict=True):
        for name, g in c.groupby("policy", sort=True):
            g = g.sort_values("env_steps")
            ax.plot(g["env_steps"], g["held_out_abs"], marker="o", ms=3,
                    label=paper.LABELS.get(f"finetune/{name}", name))
        ax.set_title(f"{run.dir.name} ({run.simulator})")
        ax.set_xlabel("environment steps")
        ax.set_ylabel("held-out lane absolute occupancy")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def general_reward_vs_speed(runs: list[Any], path: Path) -> str:
    """Learned R_g (binned mean) against speed on each run's recordings, for each run's
    GRID model, beside the true general reward."""
    try:
        from sumo_grid.grid.diagnostics import as_rows, decompose
    except ImportError:
        return "(sumo_grid.grid.diagnostics is not available)"
    models = [r for r in runs if (r.dir / "grid" / "model").is_dir()]
    records = [r for r in runs if (r.dir / "record" / "manifest.json").is_file()]
    if not models or not records:
        return "(no run has both a GRID model and recordings)"
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    bins = np.arange(0, 42, 2.0)
    for rec in records:
        data = as_rows(rec.dir / "record")
        speed = data.rows["speed"].to_numpy(float)
        idx = np.digitize(speed, bins)
        centres = [(bins[i - 1] + 1.0) for i in sorted(set(idx)) if 0 < i < len(bins)]
        truth = data.rows["general_reward"].to_numpy(float)
        ax.plot(centres, [truth[idx == i].mean() for i in sorted(set(idx)) if 0 < i < len(bins)],
                "k--", lw=1, alpha=0.6)
        for m in models:
            general = decompose(m.dir / "grid" / "model", data)["general"]
            ax.plot(centres, [general[idx == i].mean() for i in sorted(set(idx))
                              if 0 < i < len(bins)], marker="o", ms=3,
                    label=f"R_g of {m.dir.name} on {rec.simulator} recordings ({rec.dir.name})")
    ax.set_xlabel("speed after the step (m/s)")
    ax.set_ylabel("mean reward in the speed bin")
    ax.set_title("learned R_g against speed (dashed: true general reward)")
    ax.legend(fontsize=7)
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
    order = [f"{t}→{e}" for t in SIMULATORS for e in (t, *[x for x in SIMULATORS if x != t])]
    grid = grid.loc[sorted(grid.index, key=paper.rank),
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
    ax.set_yticks(range(grid.shape[0]), [paper.label(m, qualified=True) for m in grid.index])
    ax.set_title("return retained (share of home)", fontsize=10)
    ax.set_xlabel("trained in → evaluated in")
    fig.colorbar(image, ax=ax, fraction=0.046)
    fig.tight_layout()
    return _save(fig, path)


def frame_strip(runs: list[Any], scenario, path: Path, steps: tuple[int, ...] = (0, 4, 8)
                ) -> str:
    """The GRID generalist of the first run that has one, driving alone in each simulator:
    a few rendered frames per simulator (simulators without an RGB renderer are named)."""
    from sumo_grid.envs import make_env
    from sumo_grid.rollout.crosseval import policy_loader

    run = next((r for r in runs if (r.dir / "generalist" / "policy" / "policy.json").is_file()),
               None)
    load = policy_loader()
    if run is None or load is None:
        return "(no GRID generalist policy in these runs)"
    policy = load(run.dir / "generalist" / "policy")
    strips, missing = {}, []
    for sim in SIMULATORS:
        try:
            env = make_env(scenario, sim, agents=1, render_mode="rgb_array")
        except (ValueError, TypeError, NotImplementedError):
            missing.append(sim)
            continue
        frames = []
        try:
            obs, _ = env.reset(seed=int(run.seed) + 1_000_000)
            for t in range(max(steps) + 1):
                if t in steps:
                    frame = env.render()
                    if frame is not None:
                        frames.append(np.asarray(frame))
                agent = env.agents[0] if env.agents else None
                if agent is None:
                    break
                action = policy.act(obs[agent][None], deterministic=True)[0]
                obs, *_ = env.step({agent: int(action)})
        finally:
            env.close()
        if frames:
            strips[sim] = frames
        else:
            missing.append(sim)
    if not strips:
        return f"(no simulator could render RGB frames: {', '.join(missing)})"
    plt = _plt()
    cols = max(len(f) for f in strips.values())
    fig, axes = plt.subplots(len(strips), cols, figsize=(3.2 * cols, 1.6 * len(strips) + 0.6),
                             squeeze=False)
    for i, (sim, frames) in enumerate(strips.items()):
        for j in range(cols):
            ax = axes[i][j]
            ax.axis("off")
            if j < len(frames):
                ax.imshow(frames[j])
                ax.set_title(f"{sim}, t = {steps[j]} s", fontsize=8)
    fig.tight_layout()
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
