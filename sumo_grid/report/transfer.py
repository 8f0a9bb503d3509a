"""What carries over between simulators: the transfer matrix (each learned method's
return where it was trained and where it was evaluated, and the share of its home return
it keeps) and ``cross_pearson_general`` (each run's learned R_g scored on every run's
held-out recordings)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.report import statistics
from sumo_grid.report.runs import Run, simulators_in, team_size
from sumo_grid.report.statistics import estimate
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout


def _retained(cellframe: pd.DataFrame, at_home: pd.DataFrame, scenario) -> statistics.Estimate:
    """Return there / return at home: per run where several runs have both, else the
    ratio of the two means (one run)."""
    shared = sorted(set(cellframe["run"]) & set(at_home["run"]))
    if len(shared) > 1:
        there = statistics.per_run(cellframe, "return", scenario, shared)
        home_ = statistics.per_run(at_home, "return", scenario, shared)
        with np.errstate(divide="ignore", invalid="ignore"):
            return statistics.across_runs(np.where(home_ != 0, there / home_, np.nan))
    there, home_ = (estimate(f, "return", scenario).mean for f in (cellframe, at_home))
    ratio = there / home_ if home_ not in (None, 0) and there is not None else None
    return statistics.Estimate(ratio, None, None, 1, statistics.EPISODES)


def transfer_matrix(frame: pd.DataFrame, scenario, vehicles: int | None = None
                    ) -> pd.DataFrame:
    """Per learned method and mode: trained-in x evaluated-in mean return (with its
    interval or s.e.) and the retained fraction of its home performance (return there /
    return at home, per run where there are several), with ``vehicles`` controlled
    vehicles (default: the run's team)."""
    out = []
    vehicles = team_size(frame) if vehicles is None else vehicles
    sims = simulators_in(frame)
    learned = frame[(frame["trained_in"] != "none") & (frame["n_vehicles"] == vehicles)]
    for (method, mode), g in learned.groupby(["method", "mode"], sort=True):
        for trained in sims:
            at_home = g[(g["trained_in"] == trained) & (g["simulator"] == trained)]
            home_mean = estimate(at_home, "return", scenario).mean
            for evaluated in sims:
                cellframe = g[(g["trained_in"] == trained) & (g["simulator"] == evaluated)]
                if not len(cellframe):
                    continue
                e = estimate(cellframe, "return", scenario)
                kept = _retained(cellframe, at_home, scenario) if len(at_home) else None
                out.append({"method": method, "mode": mode, "trained_in": trained,
                            "evaluated_in": evaluated, "return": e.mean,
                            "return_se": e.se, "return_low": e.low, "return_high": e.high,
                            "home_return": home_mean,
                            "retained": None if kept is None else kept.mean,
                            "retained_low": None if kept is None else kept.low,
                            "retained_high": None if kept is None else kept.high,
                            "vehicle_episodes": len(cellframe),
                            "runs": cellframe["run"].nunique()})
    out.sort(key=lambda r: (methods.rank(r["method"]), r["method"], r["mode"],
                            r["trained_in"], r["evaluated_in"] != r["trained_in"]))
    return pd.DataFrame(out, columns=["method", "mode", "trained_in", "evaluated_in",
                                      "return", "return_se", "return_low", "return_high",
                                      "home_return", "retained", "retained_low",
                                      "retained_high", "vehicle_episodes", "runs"])


def _none(x: Any) -> float | None:
    return None if x is None or x != x else float(x)


def transfer_display(matrix: pd.DataFrame) -> pd.DataFrame:
    """One row per (method, trained in); a column per evaluated-in simulator."""
    rows = []
    groups = sorted(matrix.groupby(["method", "mode", "trained_in"], sort=True),
                    key=lambda item: (methods.rank(item[0][0]), item[0][2], item[0][1]))
    for (method, mode, trained), g in groups:
        row = {"method": methods.label(method, qualified=True), "mode": mode,
               "trained in": trained}
        for _, r in g.iterrows():
            retained = "" if r["retained"] is None or r["retained"] != r["retained"] else (
                f" ({100 * r['retained']:.0f}%)")
            e = statistics.Estimate(r["return"], _none(r["return_low"]),
                                    _none(r["return_high"]), int(r["runs"]),
                                    statistics.RUNS if r["runs"] > 1 else statistics.EPISODES,
                                    se=_none(r["return_se"]))
            row[f"in {r['evaluated_in']}"] = e.cell(1) + retained
        rows.append(row)
    evaluated = simulators_in(matrix.rename(columns={"evaluated_in": "simulator"}))
    columns = ["method", "mode", "trained in", *[f"in {s}" for s in evaluated]]
    return pd.DataFrame(rows, columns=columns).fillna("-")


def cross_pearson_general(runs: list[Run]) -> tuple[pd.DataFrame, str | None]:
    """R_g of each run's GRID model scored on every run's recordings (its own included):
    Pearson r with the true general reward. Returns (table, reason when skipped)."""
    try:
        from sumo_grid.grid.diagnostics import score_general
    except ImportError:
        return pd.DataFrame(), "sumo_grid.grid.diagnostics is not available"
    models = [r for r in runs if RunLayout(r.dir).grid_model.is_dir()]
    records = [r for r in runs if (RunLayout(r.dir).recordings / "manifest.json").is_file()]
    if not models:
        return pd.DataFrame(), "no run has a fitted GRID model (DIR/grid/model)"
    out = []
    for m in models:
        for rec in records:
            score = score_general(RunLayout(m.dir).grid_model, RunLayout(rec.dir).recordings)
            out.append({"model_run": m.name, "model_trained_in": m.simulator,
                        "recordings_run": rec.name, "recordings_from": rec.simulator,
                        # by path: two runs may share a folder name under different parents
                        "own_run": m.dir.resolve() == rec.dir.resolve(),
                        "pearson_general": score["pearson_general"], "rows": score["rows"]})
    return pd.DataFrame(out), None


def cross_pearson_summary(pearson: pd.DataFrame) -> pd.DataFrame:
    """``cross_pearson_general`` by (where R_g was learnt, where the recordings come from,
    own run or another): mean [min, max] over the pairs and their number."""
    frame = pearson.assign(recordings=np.where(pearson["own_run"].astype(bool), "own run",
                                               "other runs"))
    rows = []
    for (trained, source, which), g in frame.groupby(
            ["model_trained_in", "recordings_from", "recordings"], sort=True):
        r = g["pearson_general"].astype(float)
        rows.append({"R_g learnt in": trained, "recordings from": source, "recordings": which,
                     "pearson_general": f"{r.mean():.2f} [{r.min():.2f}, {r.max():.2f}]",
                     "pairs": len(g)})
    return pd.DataFrame(rows)


def transfer_sentences(matrix: pd.DataFrame) -> list[str]:
    """Plain statements of the transfer matrix, every number taken from it."""
    lines = []
    for _, r in matrix.iterrows():
        if r["trained_in"] == r["evaluated_in"] or r["retained"] is None or \
                r["retained"] != r["retained"]:
            continue
        lines.append(
            f"- {methods.label(r['method'], qualified=True)} trained in {r['trained_in']} "
            f"returns {r['return']:.1f} in {r['evaluated_in']} against {r['home_return']:.1f} "
            f"at home: {100 * r['retained']:.0f}% retained ({r['vehicle_episodes']} "
            f"vehicle-episodes, {r['runs']} run(s)).")
    return lines
