"""A run's bundle: what the cross-simulator report reads of a finished run, in ``RUN/bundle/``.

A study outlives the machine its runs ran on when each run leaves a small folder that
the report can be made from alone. The bundle is that folder: a miniature run folder
(the same relative paths, so ``RunLayout(bundle)`` reads it as the report reads a run)
holding exactly what ``sumo_grid.report`` reads and cannot recompute::

    run.json, population.csv             the resolved config, scenario and provenance
    <stage>/metrics.json, timing.json    every finished stage's figures and times (these
                                         and run.json without indentation)
    evaluate/results.parquet             every policy's vehicle-episodes in both simulators
    grid/model/                          GRID's fitted model (R_g, scored on other runs)
    grid/truth_response.json             the true general reward's response on all the
                                         run's recordings (the reward claims read it)
    record/                              the recordings of GRID's held-out episodes (what
                                         ``cross_pearson_general`` scores every R_g on)
    finetune/curves.csv                  the fine-tuning curves (a figure)
    generalist/policy/                   the GRID generalist (the report films it)
    manifest.json                        the format, the run's name, scenario, budget,
                                         stage fingerprints and ``run_digest``, each
                                         file's sha256 and size

No other stage's weights travel: the experts, controls and baselines are read by no
report. ``open_bundle`` checks every file against the manifest before anything is read
(``sumo_grid.integrity.ArtifactError`` names the file that changed) and refuses a bundle
of another format. A run folder is read through its bundle (``bundle_of``, which writes it
again where the run's stages changed since), so the report has one way in.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

from sumo_grid.integrity import ArtifactError, sha256_file
from sumo_grid.study.layout import STAGE_ORDER, RunLayout

BUNDLE_FORMAT = 1
"""The bundle format this code writes and reads; a bundle of another is refused."""

FOLDER = "bundle"
"""A run's bundle, inside its run folder."""

MANIFEST = "manifest.json"
"""The bundle's manifest (at its root)."""

TRUTH_RESPONSE = "grid/truth_response.json"
"""In a bundle: the true general reward's response on the run's whole recordings."""

STAGE_FILES = ("metrics.json", "timing.json")
"""The files of every finished stage a bundle carries."""


class BundleError(ArtifactError):
    """A bundle that cannot be used (no readable manifest, another format, a file that
    changed, is missing or is not listed): the message names the file and the remedy.
    Bundles that cannot join one report (another scenario version or budget) are the
    report's to refuse (``report.runs.load_runs``)."""


def is_bundle(path: str | Path) -> bool:
    """Whether ``path`` is a bundle (a folder whose manifest names a bundle format)."""
    manifest = Path(path) / MANIFEST
    if not manifest.is_file():
        return False
    try:
        return "bundle_format" in json.loads(manifest.read_text())
    except (OSError, ValueError, TypeError):
        return False


def is_run_folder(path: str | Path) -> bool:
    """Whether ``path`` is a run folder (``run.json``) that is not itself a bundle."""
    return RunLayout(path).run_json.is_file() and not is_bundle(path)


def finished_prints(run_dir: str | Path) -> dict[str, str]:
    """The fingerprint of every finished stage of a run folder (stage -> print)."""
    layout = RunLayout(run_dir)
    out = {}
    for name in STAGE_ORDER:
        path = layout.fingerprint(name)
        if path.is_file() and layout.metrics(name).is_file():
            out[name] = path.read_text().strip()
    return out


def run_digest(run_dir: str | Path) -> str:
    """What a run folder's bundle (and its own report, ``report.run_report``) is made
    from, as one sha256: the run's config and scenario (``run.json`` less its start time
    and provenance) and every stage's ``fingerprint`` and ``timing.json`` (a stage that
    ran again has a new timing). A bundle whose manifest holds another is stale."""
    run_dir = Path(run_dir)
    layout = RunLayout(run_dir)
    files = [*sorted(run_dir.glob("*/fingerprint")), *layout.timings()]
    parts = {str(f.relative_to(run_dir)): hashlib.sha256(f.read_bytes()).hexdigest()
             for f in files if f.is_file()}
    info = json.loads(layout.run_json.read_text())
    parts["run.json"] = [info.get("config"), info.get("scenario")]
    blob = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def _copied_files(layout: RunLayout) -> list[Path]:
    """The run folder's files a bundle carries as they are (held-out recordings and the
    truth response are made, not copied)."""
    files = [layout.run_json, layout.population_csv, layout.results, layout.finetune_curves]
    for name in STAGE_ORDER:
        files += [layout.stage(name) / f for f in STAGE_FILES]
    for folder in (layout.grid_model, layout.policy("generalist")):
        if folder.is_dir():
            files += sorted(p for p in folder.iterdir() if p.is_file()
                            and not p.name.startswith("."))
    return [f for f in files if f.is_file()]


def _held_out_recordings(layout: RunLayout, into: Path) -> None:
    """Write the recordings of GRID's held-out episodes (``grid/split.json``) as a
    recording folder (a shard per source shard, its manifest): every R_g of a study is
    scored on them, none was fitted on them."""
    import pandas as pd
    import pyarrow.parquet as pq

    from sumo_grid.atomic import write_json_atomic
    from sumo_grid.data.reader import verify_shards
    from sumo_grid.data.writer import write_shard_atomic

    source = layout.recordings
    manifest_file = source / "manifest.json"
    split_file = layout.stage("grid") / "split.json"
    if not (manifest_file.is_file() and split_file.is_file()):
        return
    manifest = json.loads(manifest_file.read_text())
    shards = [source / e["file"] for e in manifest.get("shards", [])]
    verify_shards(manifest_file, shards)
    held = pd.DataFrame(json.loads(split_file.read_text()).get("held_out_episodes", []))
    if not len(held):  # nothing held out (grid.held_out=0): no recordings to score on
        return
    keys = ["simulator", "checkpoint", "episode"]
    entries = []
    for entry, shard in zip(manifest["shards"], shards, strict=True):
        table = pq.read_table(shard)
        frame = table.select(keys).to_pandas()
        keep = frame.merge(held, on=keys, how="left", indicator=True)["_merge"] == "both"
        if not keep.any():
            continue
        kept = table.filter(keep.to_numpy())
        path = into / entry["file"]
        digest = write_shard_atomic(kept, path)
        episodes = sorted({int(e) for e in frame.loc[keep.to_numpy(), "episode"]})
        seeds = dict(zip(entry.get("episodes", []), entry.get("seeds", []), strict=False))
        entries.append({**entry, "episodes": episodes, "seeds": [seeds.get(e) for e in episodes],
                        "rows": kept.num_rows, "sha256": digest})
    if not entries:
        return
    write_json_atomic(into / "manifest.json", {
        **manifest, "shards": entries, "rows": sum(e["rows"] for e in entries),
        "written": len(entries), "planned": len(entries), "complete": True,
        "held_out_of": {"rows": manifest.get("rows"), "shards": len(shards)}})


def _truth_response(layout: RunLayout, into: Path) -> None:
    """The true general reward's speed and collision response on all the run's
    recordings (what the reward claims read beside GRID's figures)."""
    from sumo_grid.atomic import write_json_atomic

    if not (layout.recordings / "manifest.json").is_file():
        return
    from sumo_grid.grid.diagnostics import truth_response  # torch only when it is needed

    write_json_atomic(into / TRUTH_RESPONSE, truth_response(layout.recordings))


def _manifest(bundle: Path, run_dir: Path) -> dict[str, Any]:
    info = json.loads(RunLayout(bundle).run_json.read_text())
    files = file_entries(bundle)
    scenario = info.get("scenario", {})
    config = info.get("config", {})
    return {"bundle_format": BUNDLE_FORMAT, "run": run_dir.name,
            "scenario": {"name": scenario.get("name", config.get("scenario")),
                         "version": scenario.get("version")},
            "budget": config.get("budget"), "simulator": config.get("simulator"),
            "seed": config.get("seed"), "stages": finished_prints(run_dir),
            "run_digest": run_digest(run_dir),
            "files": files, "bytes": sum(f["bytes"] for f in files.values())}


def write_bundle(run_dir: str | Path) -> Path:
    """Write ``run_dir/bundle`` from a finished run folder (its evaluate stage done);
    the old bundle is replaced only once the new one is whole. Returns the bundle."""
    from sumo_grid.atomic import atomic_dir, write_json_atomic

    run_dir = Path(run_dir)
    layout = RunLayout(run_dir)
    if not layout.results.is_file():
        raise ArtifactError(layout.results, "is missing, so the run has no bundle yet",
                            f"finish the run: python -m sumo_grid.run out={run_dir} "
                            "(with the run's other settings)")
    target = run_dir / FOLDER
    with atomic_dir(target) as work:  # the old bundle goes once the new one is whole
        for path in _copied_files(layout):
            dest = work / path.relative_to(run_dir)
            dest.parent.mkdir(parents=True, exist_ok=True)
            if path.parent in (run_dir, *(layout.stage(n) for n in STAGE_ORDER)) \
                    and path.suffix == ".json":
                # A stage's figures without the indentation: half the bytes, same values.
                dest.write_text(json.dumps(json.loads(path.read_text()), sort_keys=True,
                                           separators=(",", ":")))
            else:
                shutil.copyfile(path, dest)
        _held_out_recordings(layout, work / "record")
        _truth_response(layout, work)
        write_json_atomic(work / MANIFEST, _manifest(work, run_dir))
    return target


def read_manifest(bundle: str | Path) -> dict[str, Any]:
    """A bundle's manifest, unchecked; ``BundleError`` when it is missing or unreadable."""
    path = Path(bundle) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except OSError:
        raise BundleError(path, "is missing: this folder is not a run bundle",
                          "pass a run folder (out=...) or the bundle/ folder a finished "
                          "run wrote") from None
    except ValueError as err:
        raise BundleError(path, f"is not readable JSON ({err})", _rewrite(bundle)) from None
    if not isinstance(manifest, dict) or "bundle_format" not in manifest:
        raise BundleError(path, "is not a bundle manifest (no bundle_format)",
                          _rewrite(bundle))
    return manifest


def _rewrite(bundle: str | Path) -> str:
    bundle = Path(bundle)
    if bundle.name == FOLDER and is_run_folder(bundle.parent):
        return (f"delete {bundle} and rerun the run's command (out={bundle.parent}): "
                "its bundle is written again")
    return ("copy the bundle again from its run folder (RUN/bundle), or rerun that run to "
            "write it")


def open_bundle(bundle: str | Path) -> dict[str, Any]:
    """Check a bundle before it is read: its format, and every file's sha256 and size
    against the manifest, none missing or unlisted. Returns the manifest."""
    bundle = Path(bundle)
    manifest = read_manifest(bundle)
    fmt = manifest["bundle_format"]
    if fmt != BUNDLE_FORMAT:
        raise BundleError(bundle / MANIFEST, f"bundle format {fmt}; this sumo_grid reads "
                          f"format {BUNDLE_FORMAT}", "write it again with this version "
                          "(rerun its run, or read it with the sumo_grid that wrote it)")
    verify_files(bundle, manifest.get("files", {}), _rewrite(bundle))
    return manifest


def file_entries(folder: str | Path, manifest: str = MANIFEST) -> dict[str, dict[str, Any]]:
    """What a manifest lists of ``folder``: every file under it but the manifest itself
    (path relative to ``folder`` -> its ``sha256`` and ``bytes``), by path. Bundles and run
    carries (``study.carry``) list their files so."""
    folder = Path(folder)
    files = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if rel != manifest:
            files[rel] = {"sha256": sha256_file(path), "bytes": path.stat().st_size}
    return files


def verify_files(folder: str | Path, listed: dict[str, dict[str, Any]], remedy: str,
                 manifest: str = MANIFEST, what: str = "bundle",
                 error: type[ArtifactError] = BundleError) -> None:
    """Refuse ``folder`` (an ``error`` naming the file, ending with ``remedy``) unless its
    files are exactly those ``listed`` (``file_entries`` as its ``manifest`` recorded
    them), each with its recorded sha256: none changed, missing or unlisted. Hidden files
    (an interrupted copy's temporaries) are passed over; ``what`` names the folder's kind
    in the message."""
    folder = Path(folder)
    listed = dict(listed)
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        rel = path.relative_to(folder).as_posix()
        if rel == manifest or path.name.startswith("."):
            continue
        entry = listed.pop(rel, None)
        if entry is None:
            raise error(path, f"is not listed in the {what}'s {manifest} (added "
                        f"after the {what} was written)", remedy)
        actual = sha256_file(path)
        if actual != entry.get("sha256"):
            raise error(path, f"its sha256 {actual[:16]}... differs from the "
                        f"{str(entry.get('sha256'))[:16]}... recorded in the {what}'s "
                        f"{manifest} (the file changed or is damaged)", remedy)
    if listed:
        missing = sorted(listed)
        raise error(folder / missing[0], f"is missing ({len(missing)} file(s) the "
                    f"{what}'s {manifest} lists are not there)", remedy)


def bundle_of(path: str | Path) -> Path:
    """The bundle to read for ``path``: a bundle is itself; a run folder's is
    ``RUN/bundle``, written again first where it is missing or the run changed since
    (its ``run_digest`` differs from the manifest's: a stage ran again, or the config
    or scenario changed)."""
    path = Path(path)
    if is_bundle(path):
        return path
    if not is_run_folder(path):
        raise BundleError(path, "is neither a run folder (no run.json) nor a run bundle "
                          f"(no {MANIFEST})", "pass the folder `python -m sumo_grid.run` "
                          "wrote (out=...), its bundle/, or a folder of bundles")
    target = path / FOLDER
    current = False
    if is_bundle(target):
        manifest = read_manifest(target)
        current = (manifest.get("bundle_format") == BUNDLE_FORMAT
                   and manifest.get("run_digest") == run_digest(path))
    return target if current else write_bundle(path)


def expand(paths: list[str | Path]) -> list[Path]:
    """The runs named by ``paths`` (run folders, bundles, or folders holding them), in the
    order given, a folder's runs by name; a report folder among them is passed over."""
    out: list[Path] = []
    for p in map(Path, paths):
        if is_bundle(p) or is_run_folder(p):
            out.append(p)
        elif p.is_dir() and not (p / "report.md").is_file():
            inner = sorted((c for c in p.iterdir() if c.is_dir()
                            and (is_bundle(c) or is_run_folder(c))), key=_study_order)
            out += inner if inner else [p]  # an empty folder: refused by bundle_of
        elif not (p / "report.md").is_file():
            out.append(p)
    return out


def _study_order(path: Path) -> tuple:
    """A folder's runs as a study lists them: by simulator (the registry's order), then
    seed, then name."""
    from sumo_grid.envs import SIMULATORS

    try:
        config = json.loads(RunLayout(path).run_json.read_text()).get("config", {})
    except (OSError, ValueError):
        config = {}
    sim = str(config.get("simulator"))
    rank = list(SIMULATORS).index(sim) if sim in SIMULATORS else len(SIMULATORS)
    return rank, sim, int(config.get("seed", 0) or 0), path.name


def matches(bundle: str | Path, prints: dict[str, str]) -> bool:
    """Whether the bundle at ``bundle`` is whole and made by a run whose every stage had
    the fingerprints ``prints`` (the configuration's, ``pipeline.stage_prints``)."""
    if not is_bundle(bundle):
        return False
    try:
        manifest = open_bundle(bundle)
    except ArtifactError:
        return False
    return manifest.get("stages") == prints


def publish(run_dir: str | Path, into: str | Path) -> Path:
    """Copy a run's bundle (written again if stale) to ``into`` (a study's
    ``runs/<run>/``), replacing what was there once the copy is whole."""
    return unpack(pack(bundle_of(run_dir)), into)


def pack(bundle: str | Path) -> dict[str, bytes]:
    """A whole bundle's files (path in the bundle -> bytes, the manifest among them),
    checked first: what a ``launcher=ray`` task sends back to the sweep's driver."""
    bundle = Path(bundle)
    manifest = open_bundle(bundle)
    return {rel: (bundle / rel).read_bytes() for rel in [*manifest["files"], MANIFEST]}


def unpack(files: dict[str, bytes], into: str | Path) -> Path:
    """Write a packed bundle to ``into``, replacing what was there once it is whole and
    checked; a bundle already there with the same bytes is kept as it is."""
    from sumo_grid.atomic import atomic_dir

    into = Path(into)
    if is_bundle(into) and (into / MANIFEST).read_bytes() == files.get(MANIFEST):
        with contextlib.suppress(ArtifactError):
            open_bundle(into)
            return into
    with atomic_dir(into) as work:
        for rel, data in files.items():
            dest = work / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
        open_bundle(work)
    return into


def size(bundle: str | Path) -> int:
    """A bundle's bytes, as its manifest records them."""
    return int(read_manifest(bundle).get("bytes", 0))
