"""What the chosen reward range (``grid.reward_range``) pays for: the rewards the generalists
train on (GRID's R_g, the oracle's true general reward, the ceiling's and the pooled
regression's), each mapped onto the range, judged on every recorded row.

Per reward:

- ``negative_share``: the share of recorded rows whose rescaled reward is below 0;
- ``mean_crash``, ``mean_other``: its mean at crash rows and at every other row;
- ``by_speed``: its mean over the non-crash rows of each speed band (the row's speed after
  the step, m/s; bands cut at the scenario's ``speed_min``, the middle of its high-speed
  range and ``speed_max``);
- the discounted value of driving on against crashing now, at the moments the recorded
  drivers crashed. A crash ends the agent's episode (terminated: nothing follows), so
  crashing now is worth ``value_crash = mean_crash``. Driving on instead, at the ordinary
  rows' mean reward ``r_on = mean_other`` for every decision left before the time limit::

      value_on = mean over crash rows of  r_on * (1 - gamma ** n) / (1 - gamma),
      n = max(H - t, 1),

  with ``t`` the crash row's decision index, ``H`` the generalist's training episode in
  decisions (``generalist.duration`` or the scenario's, over its decision period) and
  ``gamma`` the generalist's PPO discount. ``n`` counts the crash step's own decision and
  the ones after it. Without crash rows, ``n`` is taken over every row. ``value_on_infinite
  = r_on / (1 - gamma)`` is the same without a time limit. ``value_on > value_crash``:
  under this range staying on the road pays more than a crash.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd


def speed_bands(speed_min: float, speed_max: float) -> list[tuple[str, float, float]]:
    """(label, low, high) of the speed bands: below ``speed_min``, the two halves of the
    high-speed range, and at or above ``speed_max``."""
    mid = 0.5 * (speed_min + speed_max)
    return [(f"< {speed_min:g}", -np.inf, speed_min),
            (f"{speed_min:g}-{mid:g}", speed_min, mid),
            (f"{mid:g}-{speed_max:g}", mid, speed_max),
            (f">= {speed_max:g}", speed_max, np.inf)]


def range_figures(rescaled: np.ndarray, rows: pd.DataFrame, bands: list[tuple[str, float, float]],
                  gamma: float, horizon: int) -> dict[str, Any]:
    """The figures above for one reward (``rescaled``: its value at every row of ``rows``,
    which carry ``speed``, ``crashed`` and ``t``)."""
    y = np.asarray(rescaled, dtype=np.float64)
    crashed = rows["crashed"].to_numpy(bool)
    speed = rows["speed"].to_numpy(np.float64)
    t = rows["t"].to_numpy(np.int64)

    def mean(mask: np.ndarray) -> float | None:
        return float(y[mask].mean()) if mask.any() else None

    r_on, r_crash = mean(~crashed), mean(crashed)
    by_speed = {}
    for label, lo, hi in bands:
        mask = ~crashed & (speed >= lo) & (speed < hi)
        by_speed[label] = {"mean": mean(mask), "rows": int(mask.sum())}
    at = t[crashed] if crashed.any() else t
    n = np.maximum(int(horizon) - at, 1).astype(np.float64)
    value_on = (None if r_on is None
                else float(np.mean(r_on * (1.0 - gamma ** n) / (1.0 - gamma))))
    return {"rows": len(y), "crash_rows": int(crashed.sum()),
            "negative_share": float(np.mean(y < 0)) if len(y) else None,
            "mean_crash": r_crash, "mean_other": r_on, "by_speed": by_speed,
            "value_on": value_on, "value_crash": r_crash,
            "value_on_infinite": None if r_on is None else r_on / (1.0 - gamma),
            "decisions_left_mean": float(n.mean()) if len(n) else None}


def range_markdown(reward_range: str, bounds: tuple[float, float], gamma: float, horizon: int,
                   figures: dict[str, dict[str, Any]]) -> str:
    """The figures of every reward as a markdown section of ``diagnostics.md``."""
    def f(v: float | None) -> str:
        return "-" if v is None else f"{v:+.3f}"

    bands = list(next(iter(figures.values()))["by_speed"]) if figures else []
    head = (["reward", "rows < 0", "crash rows", "other rows",
             *[f"speed {b} m/s" for b in bands], "drive on (value)", "crash now (value)",
             "drive on, no limit"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, m in figures.items():
        lines.append("| " + " | ".join([
            name, "-" if m["negative_share"] is None else f"{m['negative_share']:.2f}",
            f(m["mean_crash"]), f(m["mean_other"]),
            *[f(m["by_speed"][b]["mean"]) for b in bands],
            f(m["value_on"]), f(m["value_crash"]), f(m["value_on_infinite"])]) + " |")
    first = next(iter(figures.values()), None)
    rows = "" if first is None else (
        f" ({first['rows']} rows, {first['crash_rows']} of them crash rows; speed bands "
        f"over the non-crash rows)")
    return (f"\n## The reward range: `{reward_range}` ({list(bounds)})\n\n"
            f"Each reward a generalist trains on, mapped onto the range, on every recorded "
            f"row{rows}: the share of rows below 0, the mean at crash rows and at the others,"
            f" by speed band, and the discounted value of driving on against crashing now at "
            f"the recorded crashes (r_on * (1 - gamma^n) / (1 - gamma), n = decisions left "
            f"of H = {horizon}, gamma = {gamma:g}, against the crash row's reward; "
            f"`sumo_grid.grid.reward_range`).\n\n" + "\n".join(lines) + "\n")
