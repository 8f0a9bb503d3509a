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
