"""Resident memory of a training run per update, from its ``updates.csv``.

Every update restarts SUMO in each worker (one seeded reset per update and worker), so a
leak would grow with the update count. The training loop (``sumo_grid.rl.training``) logs
the learner's and the workers' RSS after each update; this writes a table and a plot::

    python -m sumo_grid.run stages=[ippo] ippo.updates=300 ippo.n_steps=8 \\
        ippo.batch_size=8 ippo.n_epochs=1 "ippo.checkpoints=[]" out=runs/rss
    python -m sumo_grid.analysis.training_memory runs/rss/ippo --out docs/results/ippo_memory
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from sumo_grid.atomic import atomic_file, write_text_atomic

COLUMNS = {"rss_learner_mb": "learner", "rss_workers_mb": "workers (sum)"}


def memory_report(updates: pd.DataFrame, settle: int = 20) -> str:
    """Markdown: RSS at a few updates, and the growth per update after ``settle``."""
    picks = sorted({1, 10, 50, 100, 200, 300, int(updates["update"].max())}
                   & set(updates["update"]))
    table = updates.set_index("update").loc[picks, list(COLUMNS)].rename(columns=COLUMNS)
    late = updates[updates["update"] > settle]
    lines = [table.to_markdown(floatfmt=".1f"), ""]
    if len(late) >= 2:
        for col, name in COLUMNS.items():
            slope = float(np.polyfit(late["update"], late[col], 1)[0])
            change = 100.0 * (late[col].iloc[-1] - late[col].iloc[0]) / late[col].iloc[0]
            lines.append(f"- {name}: {slope:+.4f} MiB per update after update {settle} "
                         f"(least squares), {change:+.2f}% from update {settle + 1} to "
                         f"{int(late['update'].iloc[-1])}")
    return "\n".join(lines) + "\n"


def plot(updates: pd.DataFrame, path: Path) -> None:
    """RSS of the learner and the workers against the update index."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for col, name in COLUMNS.items():
        ax.plot(updates["update"], updates[col], label=name)
    ax.set_xlabel("update")
    ax.set_ylabel("resident memory (MiB)")
    ax.set_ylim(0, None)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title("Training memory per update")
    fig.tight_layout()
    with atomic_file(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    """Command line: FOLDER (holding updates.csv) --out PREFIX (writes .md and .png)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path, help="a training folder, e.g. out/ippo")
    parser.add_argument("--out", type=Path, required=True, help="output prefix")
    parser.add_argument("--run-command", default="",
                        help="the command that trained the folder, quoted in the report")
    args = parser.parse_args(argv)
    csv = args.folder / "updates.csv"
    if not csv.is_file():
        parser.error(f"{csv} does not exist: give the folder a training run wrote "
                     "(it holds updates.csv)")
    updates = pd.read_csv(csv)
    text = (f"# Training memory, {len(updates)} updates\n\nFrom `{csv.name}` of one run "
            "(`python -m sumo_grid.analysis.training_memory FOLDER --out PREFIX`).\n\n"
            + (f"Training run: `{args.run_command}`\n\n" if args.run_command else "")
            + memory_report(updates) + f"\n![RSS per update]({args.out.name}.png)\n")
    write_text_atomic(args.out.with_suffix(".md"), text)
    plot(updates, args.out.with_suffix(".png"))
    print(text)


if __name__ == "__main__":
    main()
