"""Cross-simulator report: runs trained in SUMO and in the highway-env twin, each
evaluated in both (the ``evaluate`` stage), combined into the paper's tables, the
transfer matrix, figures and ``report.md``.

``sumo-grid-crosssim RUN_DIR [RUN_DIR ...] --out REPORT_DIR`` (or the
``sumo-grid-crosssim`` command). Runs trained in the same simulator are aggregated PER
RUN: each figure is computed on each run's vehicle-episodes and reported as the mean over
runs with a 95% bootstrap interval across runs (``report.statistics``); a single run
gives the mean ± s.e. over its vehicle-episodes, marked as such. Both evaluation modes
(greedy and sampled, the ``mode`` column) are shown side by side, and the claims section
(``report.claims``) states each of the paper's claims with its verdict. Every number in
the report is computed here from the runs' files.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.envs import SIMULATORS
from sumo_grid.envs.common import to_highway_lane
from sumo_grid.integrity import ArtifactError
from sumo_grid.report import claims, sensitivity, statistics
from sumo_grid.report.tables import write_table
from sumo_grid.rollout.metrics import format_pm as cell
from sumo_grid.scenario import load_scenario
from sumo_grid.study import methods
from sumo_grid.study.layout import RunLayout, stage_rank
from sumo_grid.study.methods import METHODS, Method


class ReportError(ValueError):
    """A run directory the report cannot use (the message names the remedy)."""


@dataclass
class Run:
    """One run's evaluation and what it came from, read from its bundle
    (``sumo_grid.study.bundle``; ``dir`` is the bundle folder)."""

    dir: Path
    info: dict[str, Any]
    results: pd.DataFrame
    evaluation: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)
    """Wall seconds per stage (``timing.json``)."""
    cpu: dict[str, float] = field(default_factory=dict)
    """CPU seconds per stage, where recorded."""
    name: str = ""
    """The run's name (its run folder's), as the report shows it."""
    manifest: dict[str, Any] = field(default_factory=dict)
    """The bundle's manifest (format, scenario, budget, fingerprints, digests)."""

    def __post_init__(self) -> None:
        self.name = self.name or self.dir.name

    @property
    def simulator(self) -> str:
        """The simulator that trained the run's policies."""
        return str(self.info["config"]["simulator"])

    @property
    def seed(self) -> int:
        """The run's seed."""
        return int(self.info["config"]["seed"])

    @property
    def scenario(self) -> str:
        """The scenario name or path the run used."""
        return str(self.info["config"]["scenario"])

    @property
    def budget(self) -> str:
        """The budget preset the run was composed with."""
        return str(self.info["config"].get("budget", "?"))

    @property
    def scenario_version(self) -> Any:
        """The version of the scenario the run used, as its run.json records it."""
        return self.info.get("scenario", {}).get("version")


def load_run(path: str | Path) -> Run:
    """Read a run from its bundle: ``path`` is a run folder (read through its bundle,
    written first where missing or stale) or a bundle; ``ReportError`` when it has no
    evaluation, ``ArtifactError`` when a bundle file changed."""
    from sumo_grid.study import bundle as bundles

    path = Path(path)
    if bundles.is_run_folder(path) and not RunLayout(path).results.is_file():
        raise ReportError(f"{path} has no evaluate/results.parquet; run its evaluate stage: "
                          f"python -m sumo_grid.run out={path} stages=[evaluate] (with the "
                          "run's other settings)")
    if not (bundles.is_run_folder(path) or bundles.is_bundle(path)):
        raise ReportError(f"{path} is not a run directory (no run.json) nor a run bundle "
                          "(no manifest.json); pass the folder `python -m sumo_grid.run` "
                          "wrote (out=...), its bundle/, or a folder of bundles")
    folder = bundles.bundle_of(path)
    manifest = bundles.open_bundle(folder)
    layout = RunLayout(folder)
    info = json.loads(layout.run_json.read_text())
    timings, cpu = {}, {}
    for timing in layout.timings():
        record = json.loads(timing.read_text())
        timings[timing.parent.name] = float(record["wall_s"])
        if "cpu_s" in record:
            cpu[timing.parent.name] = float(record["cpu_s"])
    evaluation = json.loads(layout.metrics("evaluate").read_text())
    # A run folder is named as it is now (it may have been copied or renamed); a bundle
    # by the run folder that wrote it.
    name = path.name if folder != path else str(manifest.get("run") or folder.name)
    results = pd.read_parquet(layout.results).assign(run=name)
    if "mode" not in results:  # a run evaluated in one mode, before the modes
        results["mode"] = "greedy" if evaluation.get("deterministic") else "sampled"
    return Run(folder, info, results, evaluation, timings, cpu, name, manifest)


def load_runs(paths: list[str | Path]) -> list[Run]:
    """The runs named by ``paths`` (run folders, bundles or folders of bundles, mixed),
    refused with a ``ReportError`` naming them where they cannot be combined: another
    scenario, scenario version or budget than the others (never averaged in)."""
    from sumo_grid.study.bundle import expand

    runs = [load_run(p) for p in expand(paths)]
    if not runs:
        raise ReportError("no run directories given")
    names = {r.scenario for r in runs}
    if len(names) > 1:
        raise ReportError(f"the runs use different scenarios ({', '.join(sorted(names))}); "
                          "combine runs of one scenario")
    current = load_scenario(runs[0].scenario).version
    for what, of in (("scenario version", lambda r: r.scenario_version),
                     ("budget", lambda r: r.budget)):
        groups: dict[str, list[str]] = {}
        for r in runs:
            groups.setdefault(str(of(r)), []).append(f"{r.name} ({r.dir})")
        if what == "scenario version" and str(current) not in groups:
            groups.setdefault(f"{current} (this code's scenario file)", [])
        if len(groups) > 1:
            shown = "; ".join(f"{what} {k}: {', '.join(v) or 'none of the runs'}"
                              for k, v in sorted(groups.items()))
            raise ReportError(f"the runs differ in {what} ({shown}); a report combines runs "
                              f"of one {what}: leave out the others or rerun them")
    return runs


def pooled(runs: list[Run]) -> pd.DataFrame:
    """Every run's vehicle-episodes in one frame (column ``run`` names the run)."""
    return pd.concat([r.results for r in runs], ignore_index=True)


def simulators_in(frame: pd.DataFrame) -> list[str]:
    """The simulators a frame's policies were evaluated in: the known ones in their order,
    then any other (a simulator the report does not know is shown, not dropped)."""
    seen = set(frame["simulator"]) if "simulator" in frame else set()
    return [s for s in SIMULATORS if s in seen] + sorted(seen - set(SIMULATORS))


def team_size(frame: pd.DataFrame) -> int:
    """The run's number of controlled vehicles: the largest team evaluated (a policy
    evaluated alone has ``n_vehicles`` 1 beside it)."""
    return int(frame["n_vehicles"].max()) if len(frame) else 0


def paper_columns(scenario, vehicles: int) -> bool:
    """Whether the paper's published figures describe this table: its scenario with its
    number of controlled vehicles."""
    return scenario.name == methods.PAPER_SCENARIO and vehicles == methods.PAPER_VEHICLES


def home(frame: pd.DataFrame, sim: str, vehicles: int) -> pd.DataFrame:
    """Vehicle-episodes of policies trained and evaluated in ``sim`` (plus the built-in
    references evaluated there), with ``vehicles`` controlled vehicles."""
    trained = frame["trained_in"].isin([sim, "none"])
    return frame[trained & (frame["simulator"] == sim) & (frame["n_vehicles"] == vehicles)]


def table1_rows() -> list[tuple[Method | None, Method | None]]:
    """Table 1's rows: (generalist, the method fine-tuned from it), each generalist with
    its fine-tuned counterpart (either may be None), then the specialists."""
    rows: list[tuple[Method | None, Method | None]] = []
    for gen in methods.of_kind("generalist"):
        rows.append((gen, methods.finetuned_from(gen.name)))
    paired = {t.name for _, t in rows if t is not None}
    rows += [(None, t) for t in methods.of_kind("finetune")
             if t.finetune_key and t.name not in paired]
    return rows


def _metrics(run: Run, stage: str) -> dict[str, Any]:
    path = RunLayout(run.dir).metrics(stage)
    return json.loads(path.read_text()) if path.is_file() else {}


def _dig(d: Any, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


def training_budget(run: Run) -> dict[str, dict[str, int | None]]:
    """Per method: training env steps (PPO steps in the environment; fine-tuned methods:
    the fine-tuning steps on top of their prior) and demonstrations (episodes it learns
    from: ``recorded``, the record stage's episodes of every checkpoint, or ``expert``,
    its expert demonstrations), each where its ``study.methods`` record says its stage's
    ``metrics.json`` holds it. A method whose stage did not record a figure gets None."""
    rec = _metrics(run, "record")
    demos = {"recorded": (len(rec.get("rows_per_checkpoint", {}))
                          * int(rec["episodes_per_checkpoint"])
                          if "episodes_per_checkpoint" in rec else None),
             "expert": _dig(rec, "expert", "episodes"), None: 0}
    out = {}
    for m in METHODS.values():
        if m.stage is None:
            continue
        metrics = _metrics(run, m.stage)
        steps = (_dig(metrics, *m.env_steps) if m.env_steps is not None
                 else 0 if metrics.get(m.name) is not None else None)
        count = demos[m.demonstrations]
        out[m.name] = {"env_steps": None if steps is None else int(steps),
                       "demonstrations": None if count is None else int(count)}
    return out


def budget_cell(runs: list[Run], method: str, key: str) -> tuple[str, int | None]:
    """A method's training figure over ``runs``: the value (the same in every run of one
    study) or ``low-high`` where runs differ; '-' where none recorded it."""
    values = sorted({v for r in runs if (v := training_budget(r).get(method, {}).get(key))
                     is not None})
    if not values:
        return "-", None
    return (str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"), values[-1]


def modes_in(frame: pd.DataFrame) -> list[str]:
    """The evaluation modes of a frame, greedy first."""
    from sumo_grid.rollout.evaluation import MODES

    seen = set(frame["mode"]) if "mode" in frame else set()
    return [m for m in MODES if m in seen] + sorted(seen - set(MODES))


def _est(data: pd.DataFrame, figure: str, scenario) -> statistics.Estimate:
    return statistics.estimate(data, figure, scenario)


TABLE1_FIGURES: tuple[tuple[str, str, int], ...] = (
    ("return", "return", 1), ("length", "length", 1), ("crash_rate", "crash rate", 2),
    ("mean_speed", "speed (m/s)", 1))


def table1(frame: pd.DataFrame, sim: str, scenario, vehicles: int,
           runs: list[Run] | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The paper's Table 1 in ``sim``, one row per method and evaluation mode (the modes
    side by side): generalists (return, length, crash rate, speed, entropy, training env
    steps and demonstrations) with their fine-tuned counterparts (return, length,
    held-out-lane absolute, fine-tuning env steps), then the reference drivers (return,
    length, crash rate, speed; they ignore the mode: one row). Ours beside the paper's
    where the paper describes this scenario. Returns (display, numbers)."""
    data = home(frame, sim, vehicles)
    runs = [r for r in (runs or []) if r.simulator == sim]
    with_paper = paper_columns(scenario, vehicles)
    rows, numbers = [], []
    for gen, tuned in table1_rows():
        for mode in modes_in(data):
            here = data[data["mode"] == mode]
            g = here[here["policy"] == gen.name] if gen else here.iloc[:0]
            t = here[here["policy"] == tuned.name] if tuned else here.iloc[:0]
            if not len(g) and not len(t):
                continue
            pg = gen.published if gen else {}
            pt = tuned.published if tuned else {}
            label = (tuned or gen).label
            num = {"method": label, "mode": mode, "simulator": sim, "vehicles": vehicles}
            disp = {"method": label, "mode": mode}
            for fig, name, digits in TABLE1_FIGURES:
                e = _est(g, fig, scenario)
                disp[name] = e.cell(digits)
                num |= e.as_dict(f"generalist_{fig}")
                if with_paper and fig in ("return", "length"):
                    disp[f"{name} (paper)"] = cell(*pg.get(fig, (None, None)), digits)
                    num |= {f"paper_generalist_{fig}": pg.get(fig, (None, None))[0]}
            e = _est(g, "entropy_bits", scenario)
            disp["entropy (bits)"] = e.cell(2)
            num |= e.as_dict("generalist_entropy_bits")
            if with_paper:
                pe = pg.get("entropy_bits", (None, None))[0]
                disp["entropy (paper)"] = cell(pe, None, 2)
                num |= {"paper_generalist_entropy_bits": pe}
            for key, title in (("env_steps", "env steps"), ("demonstrations", "demos")):
                shown, value = budget_cell(runs, gen.name, key) if gen else ("-", None)
                disp[title] = shown
                num[f"generalist_{key}"] = value
            for fig, name, digits in (("return", "fine-tuned return", 1),
                                      ("length", "fine-tuned length", 1),
                                      ("held_out_abs", "fine-tuned held-out lane abs", 3)):
                e = _est(t, fig, scenario)
                disp[name] = e.cell(digits)
                num |= e.as_dict(f"fine-tuned_{fig}")
                if with_paper:
                    disp[f"{name} (paper)"] = cell(*pt.get(fig, (None, None)), digits)
                    num |= {f"paper_fine-tuned_{fig}": pt.get(fig, (None, None))[0]}
            shown, value = budget_cell(runs, tuned.name, "env_steps") if tuned else ("-", None)
            disp["fine-tuning env steps"] = shown
            num["fine-tuned_env_steps"] = value
            rows.append(disp)
            numbers.append(num)
    for ref in reference_methods(data):
        g = data[data["method"] == ref]
        first = modes_in(g)[:1]
        g = g[g["mode"].isin(first)]  # the references' rows are shared by every mode
        disp = {"method": methods.label(ref), "mode": "any (built-in)"}
        num = {"method": methods.label(ref), "mode": "any", "simulator": sim,
               "vehicles": vehicles}
        for fig, name, digits in TABLE1_FIGURES:
            e = _est(g, fig, scenario)
            disp[name] = e.cell(digits)
            num |= e.as_dict(f"generalist_{fig}")
        disp |= {"env steps": "0", "demos": "0"}
        rows.append(disp)
        numbers.append(num)
    display = pd.DataFrame(rows)
    return display.fillna("-") if len(display) else display, pd.DataFrame(numbers)


def reference_methods(frame: pd.DataFrame) -> list[str]:
    """The built-in references of a frame, in study order then by name."""
    refs = set(frame.loc[frame["trained_in"] == "none", "method"]) if len(frame) else set()
    return sorted(refs, key=lambda m: (methods.rank(m), m))


def lane_methods(frame: pd.DataFrame) -> list[str]:
    """The methods of the lane table: experts, generalists and references in study order,
    then references without a record."""
    named = [m.name for m in METHODS.values() if m.kind in ("expert", "generalist",
                                                            "reference")]
    refs = frame.loc[frame["trained_in"] == "none", "method"] if len(frame) else []
    return named + sorted(set(refs) - set(named))


def lane_table(frame: pd.DataFrame, sim: str, scenario) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Lane occupancy of the generalists, the experts and the references in ``sim``
    (home-trained), per mode (the references, which ignore it, once), with the run's
    team and alone: pooled per step within a run (averaged over runs where there are
    several), paper numbering in the display
    (lane 0 = leftmost), both numberings, labelled, in the numbers."""
    lanes = scenario.lanes
    full = team_size(frame)
    rows, numbers = [], []
    for method in lane_methods(frame):
        for vehicles in dict.fromkeys((full, 1)):
            data = home(frame, sim, vehicles)
            data = data[data["method"] == method]
            builtin = bool(len(data)) and (data["trained_in"] == "none").all()
            for mode in modes_in(data)[:1] if builtin else modes_in(data):
                here = data[data["mode"] == mode]
                if not len(here):
                    continue
                if builtin:  # the references' rows are shared by every mode
                    mode = "any (built-in)"
                occ = [_est(here, f"occupancy_paper_{k}", scenario).mean for k in range(lanes)]
                ent = _est(here, "entropy_bits", scenario)
                row = {"method": methods.label(method), "vehicles": vehicles, "mode": mode,
                       **{f"paper lane {k}": cell(occ[k], None, 2) for k in range(lanes)},
                       "entropy (bits)": ent.cell(2)}
                if paper_columns(scenario, full):
                    published = METHODS[method].published if method in METHODS else {}
                    row["paper entropy"] = cell(published.get("entropy_bits", (None,))[0],
                                                None, 2)
                rows.append(row)
                numbers.append({"method": method, "simulator": sim, "vehicles": vehicles,
                                "mode": mode,
                                **{f"paper_lane_{k}": occ[k] for k in range(lanes)},
                                **{f"sumo_lane_{k}": occ[to_highway_lane(k, lanes)]
                                   for k in range(lanes)},
                                **ent.as_dict("entropy_bits"),
                                "vehicle_episodes": len(here)})
    return pd.DataFrame(rows), pd.DataFrame(numbers)


def finetune_table(frame: pd.DataFrame, sim: str, scenario
                   ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The fine-tuned policies in ``sim`` with the run's team, per mode: return, length,
    crash rate, held-out-lane absolute occupancy, with the paper's where it describes
    them."""
    vehicles = team_size(frame)
    data = home(frame, sim, vehicles)
    with_paper = paper_columns(scenario, vehicles)
    rows, numbers = [], []
    for method in methods.of_kind("finetune"):
        if not method.finetune_key:
            continue
        mine = data[data["policy"] == method.name]
        for mode in modes_in(mine):
            here = mine[mine["mode"] == mode]
            pub = method.published if with_paper else {}
            disp = {"method": method.label, "mode": mode}
            num = {"method": method.name, "simulator": sim, "mode": mode}
            for fig, digits in (("return", 1), ("length", 1), ("crash_rate", 2),
                                ("held_out_abs", 3)):
                e = _est(here, fig, scenario)
                disp[fig.replace("_", " ")] = e.cell(digits)
                num |= e.as_dict(fig)
                if fig in pub:
                    disp[f"{fig.replace('_', ' ')} (paper)"] = cell(*pub[fig], digits)
                    num |= {f"paper_{fig}": pub[fig][0], f"paper_{fig}_se": pub[fig][1]}
            rows.append(disp)
            numbers.append(num)
    return pd.DataFrame(rows), pd.DataFrame(numbers)


def _retained(cellframe: pd.DataFrame, at_home: pd.DataFrame, scenario) -> statistics.Estimate:
    """Return there / return at home: per run where several runs have both, else the
    ratio of the two means (one run)."""
    shared = sorted(set(cellframe["run"]) & set(at_home["run"]))
    if len(shared) > 1:
        there = statistics.per_run(cellframe, "return", scenario, shared)
        home_ = statistics.per_run(at_home, "return", scenario, shared)
        with np.errstate(divide="ignore", invalid="ignore"):
            return statistics.across_runs(np.where(home_ != 0, there / home_, np.nan))
    there, home_ = (_est(f, "return", scenario).mean for f in (cellframe, at_home))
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
            home_mean = _est(at_home, "return", scenario).mean
            for evaluated in sims:
                cellframe = g[(g["trained_in"] == trained) & (g["simulator"] == evaluated)]
                if not len(cellframe):
                    continue
                e = _est(cellframe, "return", scenario)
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


def _sentences(matrix: pd.DataFrame) -> list[str]:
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


def _provenance() -> str:
    from sumo_grid.provenance import provenance_line

    return provenance_line()


def build_report(run_dirs: list[str | Path], out: str | Path, command: str | None = None
                 ) -> Path:
    """Write every table, figure and ``report.md`` into ``out``; return report.md.
    ``command``: the one command that regenerates the report (runs included), named at
    its top."""
    from sumo_grid.atomic import write_text_atomic
    from sumo_grid.report import figures

    runs = load_runs(run_dirs)
    scenario = load_scenario(runs[0].scenario)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frame = pooled(runs)
    trained = sorted({r.simulator for r in runs})
    vehicles = team_size(frame)
    lines = [f"# Cross-simulator report: scenario `{scenario.name}`", "",
             f"Generated by {_provenance()}.", "",
             *([f"Regenerate with `{command}`.", ""] if command else []),
             *sensitivity.section(runs, {s: home(frame, s, vehicles) for s in trained},
                                  scenario),
             "## Runs", "", _runs_table(runs).to_markdown(index=False), ""]
    written: dict[str, Any] = {}
    for sim in trained:
        n_runs = sum(r.simulator == sim for r in runs)
        lines += [f"## {sim}: {n_runs} run(s)", "", statistics.describe(n_runs), ""]
        for name, (display, numbers), title in (
                (f"table1_{sim}", table1(frame, sim, scenario, vehicles, runs),
                 f"Table 1 ({sim}, trained and evaluated there, {_vehicles(vehicles)}"
                 f"{_paper_note(scenario, vehicles)}; greedy and sampled evaluation; env "
                 "steps: training steps in the environment, demos: demonstration episodes "
                 "learnt from)"),
                (f"lanes_{sim}", lane_table(frame, sim, scenario),
                 f"Lane occupancy ({sim}; pooled per step; paper numbering, lane 0 = "
                 "leftmost; the CSV also has SUMO numbering)"),
                (f"finetune_{sim}", finetune_table(frame, sim, scenario),
                 f"Fine-tuning ({sim}; held-out lane = paper lane "
                 f"{_paper_lane(scenario)})")):
            written[name] = write_table(display, numbers, out, name, f"### {title}")
            lines += [f"### {title}", "",
                      display.to_markdown(index=False) if len(display) else "(no data)", ""]
    matrix = transfer_matrix(frame, scenario)
    unknown = [sim for sim in simulators_in(frame) if sim not in SIMULATORS]
    if unknown:
        lines += [f"Simulator(s) {', '.join(unknown)}: not in the simulator registry "
                  f"(`sumo_grid.envs.SIMULATORS`: {', '.join(SIMULATORS)}); shown after "
                  "the known ones.", ""]
    written["transfer"] = write_table(transfer_display(matrix), matrix, out, "transfer",
                                      "### Transfer matrix")
    lines += ["## Transfer matrix", "",
              f"Mean return per vehicle-episode ({_vehicles(vehicles)}) by where the policy "
              "was trained "
              "and where it was evaluated; in brackets the share of its home return.", "",
              transfer_display(matrix).to_markdown(index=False) if len(matrix) else "(no data)",
              "", *_sentences(matrix), ""]
    lines += claims_section(runs, frame, scenario, vehicles)
    pearson, why = cross_pearson_general(runs)
    lines += ["## cross_pearson_general", ""]
    if why:
        lines += [f"Skipped: {why}.", ""]
    else:
        write_table(pearson, pearson, out, "cross_pearson_general", "### cross_pearson_general")
        summary = cross_pearson_summary(pearson)
        write_table(summary, summary, out, "cross_pearson_summary",
                    "### cross_pearson_general by simulator")
        lines += ["Pearson r of each run's learned R_g with the true general reward, by where "
                  "R_g was learnt and where the recordings come from, on each run's held-out "
                  "episodes (GRID's held-out split, which no R_g was fitted on): another "
                  "run's (what generalises) and its own run's; mean [min, max] over the "
                  "pairs:", "",
                  summary.to_markdown(index=False), "", "Every pair:", "",
                  pearson.to_markdown(index=False), ""]
    lines += ["## Run configurations", ""]
    for r in runs:
        lines += [f"<details><summary>{r.name}: config and scenario</summary>", "",
                  "```json", json.dumps({"config": r.info.get("config"),
                                         "scenario": r.info.get("scenario")}, indent=1,
                                        sort_keys=True), "```", "", "</details>", ""]
    lines += ["## Figures", ""]
    shown = matrix[matrix["mode"] == modes_in(matrix)[0]] if len(matrix) else matrix
    for title, made in figures.all_figures(runs, frame, shown, scenario, out):
        lines += [f"### {title}", "", made, ""]
    report = out / "report.md"
    write_text_atomic(report, "\n".join(lines) + "\n")
    return report


def claims_section(runs: list[Run], frame: pd.DataFrame, scenario, vehicles: int
                   ) -> list[str]:
    """The claims section of report.md: per simulator that trained runs, each claim of
    the paper with its verdict (``report.claims``) and the gap decomposition; with runs
    of several simulators, the verdicts side by side and where each claim holds."""
    budgets = sorted({str(r.info["config"].get("budget", "?")) for r in runs})
    lines = ["## Claims", "",
             "Each claim of the paper with its verdict on these runs: reproduced / refuted "
             "where the intervals separate, inconclusive where they overlap (or where one "
             f"run gives no interval across runs). Budget: {', '.join(budgets)}.", ""]
    found_in, text = claims_by_simulator(runs, frame, scenario, vehicles)
    lines += text
    if len(found_in) > 1:
        lines += claims.side_by_side(found_in)
    return lines


def claims_by_simulator(runs: list[Run], frame: pd.DataFrame, scenario, vehicles: int
                        ) -> tuple[dict[str, list[claims.Claim]], list[str]]:
    """Per simulator that trained runs: its claims, and the markdown of them and of the
    gap decomposition."""
    found_in: dict[str, list[claims.Claim]] = {}
    lines: list[str] = []
    for sim in sorted({r.simulator for r in runs}):
        mine = [r for r in runs if r.simulator == sim]
        data = home(frame, sim, vehicles)
        modes = modes_in(data)
        lines += [f"### Trained and evaluated in {sim} ({len(mine)} run(s))", "",
                  statistics.describe(len(mine)), ""]

        def get(policy: str, figure: str, mode: str, data=data) -> statistics.Estimate:
            named = (data["policy"] == policy) | (data["method"] == policy)
            here = data[named & (data["mode"] == mode)]
            return statistics.estimate(here, figure, scenario)

        grid = [_metrics(r, "grid") | _truth_response(r) for r in mine]
        demos = sensitivity.demonstrators_of(mine[0].info["config"])
        found = found_in[sim] = claims.reward_claims(grid) + claims.policy_claims(
            get, modes, demos, scenario.lanes)
        lines += [c.markdown() for c in found] + [""]
        for mode in modes:
            lines += [f"Gap decomposition ({mode}; return per vehicle-episode):", "",
                      *claims.gap_decomposition(data, scenario, mode), ""]
    return found_in, lines


def _truth_response(run: Run) -> dict[str, float | None]:
    """The true general reward's speed and collision response on all the run's
    recordings, as its bundle records it (none where the run has no recordings)."""
    from sumo_grid.study.bundle import TRUTH_RESPONSE

    path = run.dir / TRUTH_RESPONSE
    return json.loads(path.read_text()) if path.is_file() else {}


def _vehicles(n: int) -> str:
    return "1 vehicle" if n == 1 else f"{n} vehicles"


def _paper_note(scenario, vehicles: int) -> str:
    """Where the paper's columns come from, or why there are none."""
    if paper_columns(scenario, vehicles):
        return "; paper: highway-env"
    return (f"; no paper columns: the paper describes {methods.PAPER_SCENARIO} with "
            f"{methods.PAPER_VEHICLES} vehicles")


def _paper_lane(scenario) -> str:
    from sumo_grid.envs.common import to_highway_lane

    held = scenario.held_out_lane
    return "-" if held is None else f"{to_highway_lane(held, scenario.lanes)} (SUMO lane {held})"


def _runs_table(runs: list[Run]) -> pd.DataFrame:
    rows = []
    for r in runs:
        scen = r.info.get("scenario", {})
        prov = r.info.get("provenance", {})
        rows.append({
            "run": r.name, "trained in": r.simulator, "seed": r.seed,
            "scenario": f"{scen.get('name', r.scenario)} v{scen.get('version', '?')}",
            "version": prov.get("version", "-"),
            "commit": (prov.get("commit") or "-")[:10],
            "wall time (min)": f"{sum(r.timings.values()) / 60:.1f}",
            "CPU time (min)": f"{sum(r.cpu.values()) / 60:.1f}" if r.cpu else "-",
            "stages (wall s)": ", ".join(f"{k} {r.timings[k]:.0f}" for k in
                                         sorted(r.timings, key=stage_rank)),
            "eval seeds": ", ".join(f"{k}: {len(v)}" for k, v in
                                    r.evaluation.get("seeds", {}).items())})
    return pd.DataFrame(rows)


def headline(run: Run) -> str:
    """The study's headline for one run: Table 1 in its home simulator and its transfer
    matrix (markdown)."""
    scenario = load_scenario(run.scenario)
    vehicles = team_size(run.results)
    display, _ = table1(run.results, run.simulator, scenario, vehicles, [run])
    matrix = transfer_matrix(run.results, scenario)
    parts = [f"Table 1 ({run.simulator}, {_vehicles(vehicles)}"
             f"{_paper_note(scenario, vehicles)}):",
             display.to_markdown(index=False) if len(display) else "(no generalist or "
             "fine-tuned policy in this run)", "",
             "Transfer (mean return; in brackets the share of the home return):",
             transfer_display(matrix).to_markdown(index=False) if len(matrix) else "(none)"]
    return "\n".join(parts)


REPORT_INPUTS = "inputs.json"
"""In a run's report folder: the digests it was built from (``report_inputs``)."""


def report_inputs(run_dir: str | Path) -> dict[str, str]:
    """What a run's own report is built from, as sha256 digests: the run's config and
    scenario (``run.json`` less its start time), every stage's fingerprint and timing (a
    stage that ran again has a new timing) and sumo_grid's own code (a new version of the
    report rebuilds it)."""
    import hashlib

    run_dir = Path(run_dir)
    layout = RunLayout(run_dir)
    files = [*sorted(run_dir.glob("*/fingerprint")), *layout.timings()]
    out = {str(f.relative_to(run_dir)): hashlib.sha256(f.read_bytes()).hexdigest()
           for f in files if f.is_file()}
    info = json.loads(layout.run_json.read_text())
    out["run.json"] = hashlib.sha256(json.dumps(
        [info.get("config"), info.get("scenario")], sort_keys=True).encode()).hexdigest()
    code = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    for f in sorted(package.rglob("*.py")):
        code.update(str(f.relative_to(package)).encode() + b"\0" + f.read_bytes())
    out["sumo_grid code"] = code.hexdigest()
    return out


def finish_run(run_dir: str | Path) -> str:
    """Build ``run_dir/report`` for one finished run, unless it is already built from the
    same inputs (``report_inputs``: a rerun whose stages were all up to date, with the same
    code, keeps it); the headline and where the report is."""
    from sumo_grid.atomic import write_json_atomic

    run_dir = Path(run_dir)
    folder = RunLayout(run_dir).report
    inputs, stamp = report_inputs(run_dir), folder / REPORT_INPUTS
    report = folder / "report.md"
    try:
        current = report.is_file() and json.loads(stamp.read_text()) == inputs
    except (OSError, ValueError):
        current = False
    note = ""
    if current:
        note = "\n(up to date: built from these stages' output and this code)"
    else:
        stamp.unlink(missing_ok=True)  # written last: an interrupted build is rebuilt
        build_report([run_dir], folder)
        write_json_atomic(stamp, inputs)
    return f"{headline(load_run(run_dir))}\n\nreport: {report}{note}"


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    parser = argparse.ArgumentParser(prog="sumo-grid-crosssim",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path,
                        help="run directories (out=...), run bundles, or folders of bundles")
    parser.add_argument("--out", type=Path, default=Path("runs/crosssim"),
                        help="report folder (default runs/crosssim)")
    parser.add_argument("--command", default=None,
                        help="the command that regenerates runs and report, named at the top")
    args = parser.parse_args(argv)
    try:
        report = build_report(args.runs, args.out, args.command)
    except (ReportError, ArtifactError, FileNotFoundError) as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(f"report: {report}")
    return 0


__all__ = ["Run", "build_report", "cross_pearson_general", "finetune_table", "lane_table",
           "load_run", "main", "table1", "transfer_matrix"]


if __name__ == "__main__":
    sys.exit(main())
