"""Result tables in markdown, LaTeX (booktabs) and CSV, from ``summarise`` aggregates:
the evaluate stage's headline table, the stages' policy tables and the report's tables.
Every figure is printed by ``metrics.format_pm``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from sumo_grid.rollout.metrics import format_figure, format_pm


def headline_table(policies: dict[str, dict[str, dict[str, dict[str, Any]]]],
                   simulators: list[str], modes: list[str]) -> str:
    """Markdown: one row per (policy, simulator, vehicles, mode), the modes side by side:
    normalised return, length, crash rate, mean speed, entropy (bits) and held-out-lane
    absolute occupancy. ``policies``: ``{name: {mode: {simulator: {vehicles: summary}}}}``
    (``both_simulators.aggregate``)."""
    rows = []
    for name, by_mode in policies.items():
        for sim in simulators:
            counts = sorted({n for mode in modes for n in by_mode.get(mode, {}).get(sim, {})},
                            reverse=True)
            for n in counts:
                for mode in modes:
                    m = by_mode.get(mode, {}).get(sim, {}).get(n)
                    if m is None:
                        continue
                    rows.append({
                        "policy": name, "evaluated in": sim, "vehicles": n, "mode": mode,
                        "episodes": m["vehicle_episodes"],
                        "return": format_figure(m["return"], 1),
                        "length": format_figure(m["length"], 1),
                        "crash rate": format_figure(m["crash_rate"]),
                        "mean speed": format_figure(m["mean_speed"], 1),
                        "entropy (bits)": "-" if m["entropy_bits"]["mean"] is None
                        else f"{m['entropy_bits']['mean']:.2f}",
                        "held-out lane abs": format_figure(m["held_out_abs"], 3)})
    if not rows:
        return "(no policy was evaluated)"
    return pd.DataFrame(rows).to_markdown(index=False)


def to_latex(display: pd.DataFrame) -> str:
    """A booktabs ``tabular`` fragment (no float environment): text escaped, ``±`` as
    ``$\\pm$`` so the fragment compiles with plain pdflatex."""
    text = display.to_latex(index=False, escape=True, column_format="l" * display.shape[1])
    return text.replace("±", r"$\pm$")


def write_table(display: pd.DataFrame, numbers: pd.DataFrame, folder, name: str,
                title: str) -> dict[str, str]:
    """``name``.md (title + table), ``name``.tex (booktabs fragment) and ``name``.csv
    (the numbers behind it) in ``folder``; returns the three file names."""
    from sumo_grid.atomic import write_text_atomic

    md = f"{title}\n\n" + (display.to_markdown(index=False) if len(display) else "(no data)")
    write_text_atomic(folder / f"{name}.md", md + "\n")
    write_text_atomic(folder / f"{name}.tex", to_latex(display) if len(display) else "")
    write_text_atomic(folder / f"{name}.csv", numbers.to_csv(index=False))
    return {"md": f"{name}.md", "tex": f"{name}.tex", "csv": f"{name}.csv"}


def figures_table(summaries: dict[str, dict[str, Any]], lanes: int,
                  held_out: bool = False) -> str:
    """Markdown: one row per policy; return and length on the ground-truth general reward,
    lane entropy, occupancy per lane (the paper's numbering, 0 = leftmost), crash rate,
    mean speed, and (``held_out``) the held-out lane's absolute occupancy."""
    rows = []
    for name, s in summaries.items():
        occ = s["lane_occupancy_paper"]
        row = {"policy": name, "return": format_figure(s["return"], 1),
               "length": format_figure(s["length"], 1),
               "entropy (bits)": format_pm(s["entropy_bits"]["mean"], None, 2)}
        if held_out:
            row["held-out lane abs."] = format_figure(s["held_out_abs"], 3)
        row |= {f"paper lane {k}": format_pm(occ[k], None, 2) for k in range(lanes)}
        row |= {"crash rate": format_figure(s["crash_rate"], 2),
                "mean speed": format_figure(s["mean_speed"], 1)}
        rows.append(row)
    return pd.DataFrame(rows).to_markdown(index=False)


def publish_tables(folder: Path, summaries: dict[str, dict[str, Any]],
                   episodes: pd.DataFrame, lanes: int, caption: str,
                   held_out: bool = False) -> str:
    """Write ``folder/table.md`` (provenance, caption, ``figures_table``) and
    ``folder/table_episodes.csv``, print the table and return it."""
    from sumo_grid.atomic import write_text_atomic
    from sumo_grid.provenance import provenance_line

    table = figures_table(summaries, lanes, held_out=held_out)
    write_text_atomic(folder / "table.md", f"<!-- {provenance_line()} -->\n{caption}\n\n"
                                           f"{table}\n")
    write_text_atomic(folder / "table_episodes.csv", episodes.to_csv(index=False))
    print(table)
    return table
