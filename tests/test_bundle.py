"""Run bundles (``sumo_grid.study.bundle``): what a finished tiny run's bundle holds, its
digests checked on load, bundles that cannot join a report refused, a folder of bundles
read as the run folders are, the report made from bundles equal to the one from run
folders, and a run whose published bundle matches its configuration not rerun."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from sumo_grid.integrity import ArtifactError, sha256_file
from sumo_grid.report.crosssim import ReportError, build_report, load_runs
from sumo_grid.study import bundle as bundles
from sumo_grid.study.layout import RunLayout

MB = 1_000_000


def copy_bundle(run: Path, into: Path) -> Path:
    """A copy of a run's bundle at ``into`` (a study's ``runs/<run>/``)."""
    return bundles.publish(run, into)


def resign(bundle: Path) -> None:
    """Record the files' current digests in the manifest: a bundle that another run
    wrote whole (not a damaged one), for the refusals that are not about digests."""
    manifest = json.loads((bundle / bundles.MANIFEST).read_text())
    for rel, entry in manifest["files"].items():
        entry["sha256"] = sha256_file(bundle / rel)
        entry["bytes"] = (bundle / rel).stat().st_size
    (bundle / bundles.MANIFEST).write_text(json.dumps(manifest))


def edit_run_json(bundle: Path, edit) -> None:
    path = RunLayout(bundle).run_json
    info = json.loads(path.read_text())
    edit(info)
    path.write_text(json.dumps(info))
    resign(bundle)


def test_a_finished_run_writes_a_bundle_of_what_the_report_reads(tiny_run):
    run, proc = tiny_run
    bundle = run / bundles.FOLDER
    manifest = bundles.open_bundle(bundle)
    assert f"[bundle] {bundle}" in proc.stdout
    files = set(manifest["files"])
    stages = [s for s in bundles.finished_prints(run)]
    assert manifest["stages"] == bundles.finished_prints(run) and "evaluate" in stages
    for name in stages:
        assert {f"{name}/metrics.json", f"{name}/timing.json"} <= files
    assert {"run.json", "population.csv", "evaluate/results.parquet", "finetune/curves.csv",
            "grid/model/grid.json", bundles.TRUTH_RESPONSE, "record/manifest.json",
            "generalist/policy/policy.json"} <= files
    # Weights of no other stage: only R_g's model and the generalist the report films.
    assert {f for f in files if f.endswith(".safetensors")} == {
        "grid/model/grid.safetensors", "generalist/policy/policy.safetensors"}
    assert not any(f.startswith(("ippo/policies", "baselines/airl", "record/expert"))
                   for f in files)
    # The recordings are GRID's held-out episodes, every one of them.
    split = json.loads((run / "grid" / "split.json").read_text())
    rows = pd.read_parquet(bundle / "record" / "shards")
    assert len(rows) == split["held_out_rows"] < split["rows"]
    held = {(e["simulator"], e["checkpoint"], e["episode"]) for e in split["held_out_episodes"]}
    assert set(zip(rows["simulator"], rows["checkpoint"], rows["episode"], strict=True)) == held
    # The truth response the claims read is the one on all the run's recordings.
    from sumo_grid.grid.diagnostics import truth_response

    recorded = json.loads((bundle / bundles.TRUTH_RESPONSE).read_text())
    assert recorded == pytest.approx(truth_response(run / "record"))
    # Its size, as the manifest records it and as the disk holds it; a tiny run's is small.
    on_disk = sum(p.stat().st_size for p in bundle.rglob("*") if p.is_file()
                  and p != bundle / bundles.MANIFEST)
    assert manifest["bytes"] == on_disk == bundles.size(bundle) < 2 * MB
    assert manifest["scenario"] == {"name": "4lane", "version": manifest["scenario"]["version"]}
    assert manifest["budget"] == "tiny" and manifest["run"] == run.name


def test_a_changed_missing_or_added_file_of_a_bundle_is_refused(tiny_run, tmp_path):
    bundle = copy_bundle(tiny_run[0], tmp_path / "runs" / "a")
    bundles.open_bundle(bundle)
    results = bundle / "evaluate" / "results.parquet"
    data = bytearray(results.read_bytes())
    data[len(data) // 2] ^= 0xFF
    results.write_bytes(bytes(data))
    with pytest.raises(ArtifactError, match=r"results\.parquet: its sha256 .* differs"):
        bundles.open_bundle(bundle)
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.report.crosssim", str(bundle),
                           "--out", str(tmp_path / "report")], capture_output=True, text=True,
                          check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: ")
    assert "results.parquet" in proc.stderr

    bundle = copy_bundle(tiny_run[0], tmp_path / "runs" / "b")
    (bundle / "grid" / "model" / "grid.json").unlink()
    with pytest.raises(ArtifactError, match=r"grid\.json: is missing"):
        bundles.open_bundle(bundle)
    bundle = copy_bundle(tiny_run[0], tmp_path / "runs" / "c")
    (bundle / "evaluate" / "extra.csv").write_text("a\n1\n")
    with pytest.raises(ArtifactError, match=r"extra\.csv: is not listed"):
        bundles.open_bundle(bundle)


def test_a_bundle_of_another_budget_scenario_version_or_format_is_named_and_refused(
        tiny_run, tmp_path):
    run = tiny_run[0]
    other = copy_bundle(run, tmp_path / "runs" / "other-budget")
    edit_run_json(other, lambda info: info["config"].update(budget="default"))
    with pytest.raises(ReportError, match=r"differ in budget.*other-budget"):
        load_runs([run, other])

    old = copy_bundle(run, tmp_path / "runs" / "old-scenario")
    edit_run_json(old, lambda info: info["scenario"].update(version=-1))
    with pytest.raises(ReportError, match=r"differ in scenario version .*old-scenario"):
        load_runs([run, old])
    with pytest.raises(ReportError, match=r"scenario file"):  # alone, too: not this code's
        load_runs([old])

    future = copy_bundle(run, tmp_path / "runs" / "future")
    manifest = json.loads((future / bundles.MANIFEST).read_text())
    (future / bundles.MANIFEST).write_text(json.dumps(manifest | {"bundle_format": 99}))
    with pytest.raises(ArtifactError, match=r"future.*bundle format 99"):
        load_runs([run, future])
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.report.crosssim", str(run),
                           str(tmp_path / "runs"), "--out", str(tmp_path / "report")],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("error: ") and "Traceback" not in proc.stderr


def test_a_folder_of_bundles_reads_as_the_run_folders_do(tiny_run, tmp_path):
    run = tiny_run[0]
    copy_bundle(run, tmp_path / "runs" / run.name)
    (from_folder,), (from_bundle,) = load_runs([run]), load_runs([tmp_path / "runs"])
    pd.testing.assert_frame_equal(from_folder.results, from_bundle.results)
    for field in ("info", "evaluation", "timings", "cpu", "name", "manifest"):
        assert getattr(from_folder, field) == getattr(from_bundle, field), field
    assert from_folder.dir == run / bundles.FOLDER  # a run folder is read through its bundle


def test_a_run_folder_whose_stages_changed_gets_its_bundle_written_again(tiny_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tiny_run[0], run)
    before = bundles.read_manifest(run / bundles.FOLDER)
    assert bundles.bundle_of(run) == run / bundles.FOLDER  # current: kept as it is
    assert bundles.read_manifest(run / bundles.FOLDER) == before
    (run / "evaluate" / "fingerprint").write_text("0123456789abcdef\n")  # evaluate ran again
    bundles.bundle_of(run)
    after = bundles.open_bundle(run / bundles.FOLDER)
    assert after["stages"]["evaluate"] == "0123456789abcdef" != before["stages"]["evaluate"]


@pytest.mark.expensive
def test_the_report_from_bundles_equals_the_report_from_the_run_folders(
        tiny_run, tiny_run_highway, tmp_path):
    folders = [tiny_run[0], tiny_run_highway[0]]
    for i, run in enumerate(folders):  # two runs named alike, as the fixtures' are
        copy_bundle(run, tmp_path / "runs" / f"{i}")
    first = build_report(folders, tmp_path / "from-folders").parent
    # A folder of bundles and a bundle beside a run folder: the same report.
    second = build_report([tmp_path / "runs"], tmp_path / "from-bundles").parent
    third = build_report([tiny_run[0], tmp_path / "runs" / "1"], tmp_path / "mixed").parent
    names = sorted(p.name for p in first.iterdir())
    assert names == sorted(p.name for p in second.iterdir()) and "frames.png" in names
    for other in (second, third):
        for name in names:
            a, b = (first / name).read_bytes(), (other / name).read_bytes()
            if name == "report.md":  # the generation time aside
                a, b = ([ln for ln in x.decode().splitlines()
                         if not ln.startswith("Generated by")] for x in (a, b))
            assert a == b, name


def test_a_run_whose_published_bundle_matches_is_not_rerun(tiny_run, tmp_path):
    from sumo_grid import launch
    from sumo_grid.launch import compose

    run = tiny_run[0]
    published = tmp_path / "study" / "runs"
    copy_bundle(run, published / run.name)
    out = tmp_path / "elsewhere" / run.name
    args = ["scenario=4lane", "simulator=sumo", "budget=tiny", f"bundles={published}"]
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.run", *args, f"out={out}",
                           "progress=false"], capture_output=True, text=True, check=False,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "holds this configuration's finished run; not rerun" in proc.stdout
    assert not out.exists()
    # Another seed has no bundle there: it would run.
    assert launch.current_bundle(compose([*args, f"out={out}", "seed=1"])) is None
    assert launch.current_bundle(compose([*args, f"out={out}"])) == published / run.name
