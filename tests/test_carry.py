"""A run's carry (``sumo_grid.study.carry``): a finished tiny run packed, unpacked
elsewhere and rerun is up to date in every stage with the same metrics; a run stopped in
its generalist stage goes on from its carry to the uninterrupted run's weights and
figures; a changed, missing or added file, a run folder of other stages and a carry over
the size bound are refused in one line naming them, and so is a run still writing its
folder."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import run_pipeline

from sumo_grid.integrity import sha256_file
from sumo_grid.study import bundle as bundles
from sumo_grid.study import carry
from sumo_grid.study.layout import STAGE_ORDER, RunLayout

TINY = ("scenario=4lane", "simulator=sumo", "budget=tiny")
"""The tiny run's settings (``conftest.tiny_run``): its command, less out=."""


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sumo_grid.study.carry", *map(str, args)],
                          capture_output=True, text=True, check=False, timeout=120)


@pytest.fixture(scope="module")
def packed(tiny_run, tmp_path_factory) -> Path:
    """The finished tiny run's carry (read only by the tests)."""
    return carry.pack(tiny_run[0], tmp_path_factory.mktemp("carry"))


def test_a_carry_holds_what_goes_on_and_leaves_out_what_nothing_reads(tiny_run, packed):
    run = tiny_run[0]
    manifest = carry.read_carry(packed)
    files = set(manifest["files"])
    assert manifest["run"] == run.name and manifest["under_way"] == []
    assert manifest["stages"] == bundles.finished_prints(run) and "evaluate" in manifest["stages"]
    for name in manifest["stages"]:
        assert {f"{name}/metrics.json", f"{name}/fingerprint", f"{name}/upstream.json",
                f"{name}/timing.json"} <= files
    layout = RunLayout(Path())
    needed = [layout.run_json, layout.population_csv, layout.learners_json,
              layout.grid_model / "grid.safetensors", layout.results,
              layout.training("generalist") / "resume.pt",
              layout.training("generalist") / "updates.csv",
              layout.policy("generalist") / "policy.safetensors"]
    assert {p.as_posix() for p in needed} <= files
    assert any(f.startswith("ippo/checkpoints/") for f in files)  # the record stage reads them
    assert not [f for f in files if f.startswith(("bundle/", "report/")) or f == "run.lock"]
    assert (run / bundles.FOLDER).is_dir()
    # TensorBoard's logs travel: the analysis pages read them.
    assert any("events.out.tfevents" in f for f in files)
    assert manifest["bytes"] == sum(e["bytes"] for e in manifest["files"].values())


def test_a_finished_run_unpacked_elsewhere_is_up_to_date_in_every_stage(tiny_run, packed,
                                                                          tmp_path):
    run = tiny_run[0]
    proc = cli("unpack", packed, "--into", tmp_path / "runs")
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "runs" / run.name
    assert f"restored {out}" in proc.stdout
    again = run_pipeline(out, *TINY, timeout=900)
    assert again.returncode == 0, again.stderr[-3000:]
    for name in STAGE_ORDER:
        assert f"[{name}] up to date, not rerun" in again.stdout, name
    assert "running ->" not in again.stdout
    for name in STAGE_ORDER:
        layout, here = RunLayout(run), RunLayout(out)
        assert here.metrics(name).read_bytes() == layout.metrics(name).read_bytes(), name
    assert (out / bundles.FOLDER / bundles.MANIFEST).is_file()  # written again at the end


def _stopped_in_generalist(run: Path, into: Path) -> Path:
    """A copy of the finished tiny run as a kill inside its generalist stage leaves it:
    the generalist stage unfinished (no fingerprint, metrics or timing; its time so far in
    ``timing.partial.json``), its last control's final policy not yet written, and no
    stage after it begun."""
    from sumo_grid.pipeline import PARTIAL_TIMING

    stopped = into / run.name
    shutil.copytree(run, stopped, ignore=shutil.ignore_patterns(bundles.FOLDER, "report"))
    layout = RunLayout(stopped)
    print_ = layout.fingerprint("generalist").read_text().strip()
    for name in ("fingerprint", "metrics.json", "timing.json", "upstream.json"):
        (layout.stage("generalist") / name).unlink()
    (layout.stage("generalist") / PARTIAL_TIMING).write_text(json.dumps(
        {"wall_s": 100.0, "cpu_s": 90.0, "sittings": 1, "print": print_}))
    shutil.rmtree(layout.policy("pooled"))
    for name in STAGE_ORDER[STAGE_ORDER.index("generalist") + 1:]:
        shutil.rmtree(layout.stage(name), ignore_errors=True)
    return stopped


def test_a_run_stopped_in_a_stage_goes_on_from_its_carry_to_the_same_result(tiny_run,
                                                                              tmp_path):
    run = tiny_run[0]
    stopped = _stopped_in_generalist(run, tmp_path / "old")
    target = carry.pack(stopped, tmp_path / "carry")
    assert carry.read_carry(target)["under_way"] == ["generalist"]
    out = carry.unpack(target, tmp_path / "runs")
    upto = STAGE_ORDER[: STAGE_ORDER.index("generalist") + 1]
    proc = run_pipeline(out, *TINY, f"stages=[{','.join(upto)}]", timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in upto[:-1]:
        assert f"[{name}] up to date, not rerun" in proc.stdout, name
    learners = ["generalist", "oracle", "ceiling", "pooled"]
    # Every learner resumed from its carried state, none trained again from scratch.
    assert proc.stdout.count("resuming after update") == len(learners), proc.stdout[-3000:]
    here, there = RunLayout(out), RunLayout(run)
    for name in learners:
        w = here.policy(name) / "policy.safetensors"
        assert sha256_file(w) == sha256_file(there.policy(name) / "policy.safetensors"), name
    mine, theirs = (json.loads(lay.metrics("generalist").read_text()) for lay in (here, there))
    assert mine["evaluation"] == theirs["evaluation"]
    assert mine["training"]["env_steps"] == theirs["training"]["env_steps"]
    assert here.fingerprint("generalist").read_text() == there.fingerprint("generalist").read_text()
    timing = json.loads(here.timing("generalist").read_text())
    assert timing["sittings"] == 2 and timing["wall_s"] > 100.0  # the carried sitting counts


def test_a_changed_missing_or_added_file_of_a_carry_is_refused_naming_it(packed, tmp_path):
    for change in ("changed", "missing", "added"):
        copy = tmp_path / change / packed.name
        shutil.copytree(packed, copy)
        files = copy / carry.RUN_FILES
        victim = files / "generalist" / "training" / "resume.pt"
        if change == "changed":
            data = victim.read_bytes()
            victim.write_bytes(data[:-1] + bytes([data[-1] ^ 1]))  # one bit
        elif change == "missing":
            victim.unlink()
        else:
            victim = files / "grid" / "extra.json"
            victim.write_text("{}")
        runs = tmp_path / change / "runs"
        proc = cli("unpack", copy, "--into", runs)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, change
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {victim}"), (change, lines)
        assert "Fix: " in lines[0] and not runs.exists(), change  # nothing written


def test_a_run_folder_as_far_on_is_kept_and_one_of_other_stages_is_refused(packed,
                                                                              tmp_path):
    out = carry.unpack(packed, tmp_path)
    mark = RunLayout(out).stage("grid") / "written-here"
    mark.write_text("this machine's\n")
    assert carry.kept_here(packed, tmp_path)
    assert carry.unpack(packed, tmp_path) == out  # the same stages: this machine's kept
    assert mark.is_file()
    print_file = RunLayout(out).fingerprint("finetune")
    print_file.write_text("0123456789abcdef\n")
    with pytest.raises(carry.CarryError, match="differ in finetune"):
        carry.unpack(packed, tmp_path)
    assert print_file.read_text() == "0123456789abcdef\n"  # left as it was


def test_a_carry_over_the_size_bound_is_refused_with_its_size(tiny_run, tmp_path):
    run = tiny_run[0]
    proc = cli("pack", run, "--into", tmp_path, "--max-mib", "0.01")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    line = proc.stderr.strip()
    assert line.startswith(f"error: {run}: run {run.name}'s carry would hold ")
    assert "over the 0.01 MiB" in line and "Fix: " in line and "\n" not in line
    assert not (tmp_path / run.name).exists()


def test_bad_input_is_one_error_line(tiny_run, tmp_path):
    for args in (("pack", tmp_path / "nothing", "--into", tmp_path / "c"),
                 ("unpack", tiny_run[0], "--into", tmp_path / "runs")):
        proc = cli(*args)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, args
        assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1, args



def _fabricated_run(root: Path) -> Path:
    """A run folder with a stage under way, one of its trainings 3 updates in (what
    ``pack`` reads; no stage is run: these tests are about the lock, the carries' page and
    git, and a real run takes minutes)."""
    run = root / "4lane-sumo-seed0"
    (run / "grid").mkdir(parents=True)
    (run / "run.json").write_text('{"scenario": "4lane"}\n')
    (run / "grid" / "part.json").write_text("{}\n")
    log = run / "grid" / "oracle" / "training" / "updates.csv"  # 3 updates done
    log.parent.mkdir(parents=True)
    log.write_text("update,env_steps\n1,8\n2,16\n3,24\n")
    return run


def test_a_run_that_is_writing_its_folder_is_not_packed(tmp_path):
    from sumo_grid.study.run_lock import RunLockedError, hold_run_lock, no_writer

    run = _fabricated_run(tmp_path / "runs")
    with hold_run_lock(run, "cafe") as held:  # the run is writing (a real flock)
        proc = cli("pack", run, "--into", tmp_path / "carry")
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        line = proc.stderr.strip()
        assert line.startswith(f"error: {run}: is being written by process {held['pid']}")
        assert "Fix: stop that run first" in line and "\n" not in line
        assert not (tmp_path / "carry").exists()
    packed = carry.pack(run, tmp_path / "carry")  # the run stopped: packed
    # While a carry is packed, a run that starts is refused, and the lock file a dead run
    # left stays for that run's successor to take over.
    (run / "run.lock").write_text(json.dumps({"pid": 1, "host": socket.gethostname()}))
    with (no_writer(run), pytest.raises(RunLockedError, match="being written"),
          hold_run_lock(run, "cafe")):
        pass
    assert carry.pack(run, tmp_path / "carry") == packed
    assert json.loads((run / "run.lock").read_text())["pid"] == 1
    assert "run.lock" not in carry.read_carry(packed)["files"]


def test_a_study_packs_its_unfinished_runs_and_prunes_the_carries_its_bundles_passed(
        tiny_run, packed, tmp_path):
    """What ``make study`` and a session's end do with a study's carries: ``pack
    --unfinished`` carries the runs under way and not the finished one; ``prune`` deletes
    the carry whose run's published bundle has its finished stages, and keeps a carry the
    bundle has not passed; both keep the folder's page (README.md) current."""
    finished, under_way = tiny_run[0], _fabricated_run(tmp_path / "runs")
    into = tmp_path / "study" / "carry"
    proc = cli("pack", finished, under_way, "--into", into, "--unfinished")
    assert proc.returncode == 0, proc.stderr
    assert f"not carried: {finished} is finished" in proc.stdout
    assert sorted(p.name for p in into.iterdir()) == sorted([carry.LISTING, under_way.name])
    page = (into / carry.LISTING).read_text()  # the folder's page: what is carried, how far
    assert f"| `{under_way.name}` |" in page and "| grid (updates done: oracle 3) |" in page
    shutil.copytree(packed, into / packed.name)  # the finished run's carry, taken earlier
    published = tmp_path / "study" / "runs"
    bundles.publish(finished, published / finished.name)  # the study's published bundle
    proc = cli("prune", into, "--bundles", published)
    assert proc.returncode == 0, proc.stderr
    assert f"pruned {into / finished.name}" in proc.stdout
    assert sorted(p.name for p in into.iterdir()) == sorted([carry.LISTING, under_way.name])
    assert f"| `{finished.name}` |" not in (into / carry.LISTING).read_text()  # it follows
    # A carry whose finished stages the bundle does not have (another fingerprint) stays.
    shutil.copytree(packed, into / finished.name)
    manifest = into / finished.name / "carry.json"
    data = json.loads(manifest.read_text())
    data["stages"]["grid"] = "0123456789abcdef"
    manifest.write_text(json.dumps(data))
    assert carry.prune(into, published) == []


@pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")
def test_git_commits_every_file_of_a_carry(tmp_path):
    """A carry is committed to travel: none of its files may fall under the repository's
    ignore rules (TensorBoard logs and Parquet shards are ignored elsewhere)."""
    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "-C", root, "rev-parse"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    run = _fabricated_run(tmp_path / "runs")
    logs = run / "grid" / "oracle" / "training" / "tensorboard"
    logs.mkdir()
    (logs / "events.out.tfevents.1.host.2.0").write_bytes(b"\0")
    (run / "grid" / "part-0000.parquet").write_bytes(b"PAR1")
    packed = carry.pack(run, tmp_path / "carry")
    paths = [f"docs/results/study-x/carry/{packed.name}/{p.relative_to(packed).as_posix()}"
             for p in sorted(packed.rglob("*")) if p.is_file()]
    assert any("tfevents" in p for p in paths) and any(p.endswith(".parquet") for p in paths)
    ignored = subprocess.run(["git", "-C", root, "check-ignore", "--no-index", "--stdin"],
                             input="\n".join(paths), capture_output=True, text=True)
    assert ignored.returncode == 1 and not ignored.stdout, ignored.stdout  # 1: none ignored
