"""The runs a report combines: each read from its bundle (``study.bundle``), refused
with a ``ReportError`` where runs cannot be combined, and their vehicle-episodes pooled
into one frame with the selections every table makes (home-trained, team size, modes,
simulators)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from sumo_grid.envs import SIMULATORS
from sumo_grid.scenario import load_scenario
from sumo_grid.study.layout import RunLayout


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
    """Every run's vehicle-episodes in one frame (column ``run`` names the run), each
    built-in reference's episode once: the references are not trained, so two runs on the
    same evaluation seeds (a study's SUMO and twin runs of one seed) give them the same
    rows, and counting both would count one measurement as two runs (a mean weighted
    towards the seeds run in both simulators, an interval too narrow). Of rows equal in
    every column but ``run``, the copy kept is that of a run trained in the simulator the
    row was evaluated in (where a per-run comparison pairs it with that run's trained
    policies, the oracle's share of the overtaker's return), else the first run's."""
    frame = pd.concat([r.results for r in runs], ignore_index=True)
    if "trained_in" not in frame or "simulator" not in frame:
        return frame
    trained = {r.name: r.simulator for r in runs}
    refs = frame[frame["trained_in"] == "none"]
    away = refs["run"].map(trained) != refs["simulator"]
    same = [c for c in frame.columns if c != "run"]
    ordered = refs.assign(_away=away).sort_values("_away", kind="stable")
    repeated = ordered[same].astype(str).duplicated()
    return frame.drop(index=repeated[repeated].index).reset_index(drop=True)


def simulators_in(frame: pd.DataFrame) -> list[str]:
    """The simulators a frame's policies were evaluated in: the known ones in their order,
    then any other (a simulator the report does not know is shown, not dropped)."""
    seen = set(frame["simulator"]) if "simulator" in frame else set()
    return [s for s in SIMULATORS if s in seen] + sorted(seen - set(SIMULATORS))


def team_size(frame: pd.DataFrame) -> int:
    """The run's number of controlled vehicles: the largest team evaluated (a policy
    evaluated alone has ``n_vehicles`` 1 beside it)."""
    return int(frame["n_vehicles"].max()) if len(frame) else 0


def home(frame: pd.DataFrame, sim: str, vehicles: int) -> pd.DataFrame:
    """Vehicle-episodes of policies trained and evaluated in ``sim`` (plus the built-in
    references evaluated there), with ``vehicles`` controlled vehicles."""
    trained = frame["trained_in"].isin([sim, "none"])
    return frame[trained & (frame["simulator"] == sim) & (frame["n_vehicles"] == vehicles)]


def modes_in(frame: pd.DataFrame) -> list[str]:
    """The evaluation modes of a frame, greedy first."""
    from sumo_grid.rollout.modes import MODES

    seen = set(frame["mode"]) if "mode" in frame else set()
    return [m for m in MODES if m in seen] + sorted(seen - set(MODES))


def stage_metrics(run: Run, stage: str) -> dict[str, Any]:
    """A stage's ``metrics.json`` in the run's bundle ({} where the stage did not run)."""
    path = RunLayout(run.dir).metrics(stage)
    return json.loads(path.read_text()) if path.is_file() else {}


def truth_response(run: Run) -> dict[str, float | None]:
    """The true general reward's speed and collision response on all the run's
    recordings, as its bundle records it (none where the run has no recordings)."""
    from sumo_grid.study.bundle import TRUTH_RESPONSE

    path = run.dir / TRUTH_RESPONSE
    return json.loads(path.read_text()) if path.is_file() else {}
