"""Result tables in markdown, LaTeX (booktabs) and CSV, from ``summarise`` aggregates."""

from __future__ import annotations

from typing import Any

import pandas as pd

from sumo_grid.report.population import pm


def headline_table(policies: dict[str, dict[str, dict[str, Any]]],
                   simulators: list[str]) -> str:
    """Markdown: one row per (policy, simulator, vehicles): normalised return, length,
    crash rate, mean speed, entropy (bits) and held-out-lane absolute occupancy."""
    rows = []
    for name, by_sim in policies.items():
        for sim in simulators:
            for n, m in sorted(by_sim.get(sim, {}).items(), reverse=True):
                rows.append({
                    "policy": name, "evaluated in": sim, "vehicles": n,
                    "episodes": m["vehicle_episodes"], "return": pm(m["return"], 1),
                    "length": pm(m["length"], 1), "crash rate": pm(m["crash_rate"]),
                    "mean speed": pm(m["mean_speed"], 1),
                    "entropy (bits)": "-" if m["entropy_bits"]["mean"] is None
                    else f"{m['entropy_bits']['mean']:.2f}",
                    "held-out lane abs": pm(m["held_out_abs"], 3)})
    if not rows:
        return "(no policy was evaluated)"
    return pd.DataFrame(rows).to_markdown(index=False)


def cell(mean: float | None, se: float | None = None, digits: int = 1) -> str:
    """``mean ± se`` for display ('-' where the mean is undefined)."""
    if mean is None or mean != mean:  # None or NaN
        return "-"
    if se is None or se != se:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {se:.{digits}f}"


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
