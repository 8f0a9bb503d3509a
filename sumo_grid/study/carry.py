"""A run's carry: what a new machine needs to go on with a run, as a folder git can hold.

A run longer than one sitting on a machine that may not come back cannot wait for its
bundle (``study.bundle``: a finished run's figures, no weights). ``pack`` copies the run
folder less what no later stage and no resume reads into ``DIR/<run>/``; committed (e.g.
under ``docs/results/<study>/carry/``), it is ``unpack``-ed on the next machine into
``runs/<run>/``, and the run's own command (``python -m sumo_grid.run ... out=runs/<run>``)
goes on there: every finished stage is up to date, not rerun, and the stage under way
resumes from its resume state (each learner's ``training/resume.pt``, ``updates.csv``,
``learners.json``, kept checkpoints and the learners it already finished; the record
stage's written shards; ``timing.partial.json``, so the stage's time counts every sitting)::

    DIR/<run>/carry.json     the format, the run's name, each finished stage's fingerprint,
                             the stages under way, each file's sha256 and size
    DIR/<run>/run/           the run folder's files, at their paths in it

Everything in the run folder travels but ``DROPPED`` (each with why no stage and no resume
reads it): the run's bundle and report (written again when the run ends), its lock file
(this machine's writer; another host's lock would refuse the run) and the temporaries
of an interrupted write. TensorBoard's logs travel (no stage reads them, but the
analysis pages do: ``analysis.airl_training``, ``analysis.study_time`` on a stage under
way), about an eighth of a run folder. ``unpack`` checks every file against
the manifest before anything is written (``CarryError`` names the file that changed) and
writes the run folder once it is whole; a run folder already there that has the carry's
finished stages is kept (it is as far on, or further), and one whose finished stages differ
is refused. ``pack`` refuses a run still writing its folder (``run_lock.no_writer``):
its copy would be torn.

A study that outlives its machine keeps its carries beside its bundles
(``docs/results/<study>/carry/``): ``make study`` unpacks them before it runs and prunes,
after, the carries of runs whose published bundle has gone past them.

Command line::

    python -m sumo_grid.study.carry pack RUN... --into DIR [--unfinished] [--max-mib 64]
    python -m sumo_grid.study.carry unpack DIR/<run>... --into runs/
    python -m sumo_grid.study.carry prune DIR --bundles docs/results/<study>/runs
    python -m sumo_grid.study.carry list DIR

``pack`` and ``prune`` rewrite ``DIR/README.md``, the page of what is carried there.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from sumo_grid.integrity import ArtifactError
from sumo_grid.study import bundle
from sumo_grid.study.layout import STAGE_ORDER, RunLayout, stage_rank
from sumo_grid.study.run_lock import RunLockedError, no_writer

CARRY_FORMAT = 1
"""The carry format this code writes and reads; a carry of another is refused."""

MANIFEST = "carry.json"
"""The carry's manifest, at its root (beside ``RUN_FILES``, not in it: the run folder's
own files keep their names)."""

RUN_FILES = "run"
"""The carry's copy of the run folder."""

LISTING = "README.md"
"""The page of a carries' folder (``listing``): what is carried there and how to go on."""

MAX_BYTES = 64 * 2**20
"""The most a carry may hold: it is committed to git (``pack``'s ``limit``)."""

DROPPED: dict[str, str] = {
    f"{bundle.FOLDER}/": "the run's bundle: written again from the run folder when its "
                         "evaluate stage is done",
    "report/": "the run's own report: built again when the run ends",
    "run.lock": "the lock of this machine's writer; another host's lock file refuses the "
                "run (study.run_lock)",
    ".*": "the temporaries of an interrupted write (sumo_grid.atomic)",
}
"""What a carry leaves out of a run folder (a pattern -> why nothing that goes on reads
it); everything else travels."""


class CarryError(ArtifactError):
    """A carry that cannot be written or used: a run over the size bound,
    a carry whose manifest is missing or of another format, a file that changed, is
    missing or is not listed, a run folder it would replace. The message names the file
    and the remedy."""


def dropped(rel: str) -> str | None:
    """Why the run folder's file at ``rel`` (posix, relative to the run folder) does not
    travel (``DROPPED``), or None: it does."""
    parts = rel.split("/")
    layout = RunLayout(Path())
    if parts[0] in (bundle.FOLDER, layout.report.name) and len(parts) > 1:
        return DROPPED[f"{parts[0]}/"]
    if rel == layout.lock.name:
        return DROPPED["run.lock"]
    if any(p.startswith(".") for p in parts):
        return DROPPED[".*"]
    return None


def carried_files(run_dir: str | Path) -> list[Path]:
    """The run folder's files a carry holds (every file but those ``dropped``), sorted."""
    run_dir = Path(run_dir)
    return [p for p in sorted(run_dir.rglob("*"))
            if p.is_file() and dropped(p.relative_to(run_dir).as_posix()) is None]


def under_way(run_dir: str | Path) -> list[str]:
    """The stages with a folder in the run but not finished (the ones that resume)."""
    layout, done = RunLayout(run_dir), bundle.finished_prints(run_dir)
    return [s for s in STAGE_ORDER if layout.stage(s).is_dir() and s not in done]


def progress(run_dir: str | Path) -> dict[str, dict[str, int]]:
    """The updates each training of a stage under way has done (stage -> training ->
    updates, from its ``updates.csv``; the stage's own learner is named after the stage),
    what a carry's reader wants to know of how far a stage has gone."""
    layout, out = RunLayout(run_dir), {}
    for stage in under_way(run_dir):
        done = {}
        for log in sorted(layout.stage(stage).rglob("training/updates.csv")):
            owner = log.parent.parent
            name = stage if owner == layout.stage(stage) else owner.relative_to(
                layout.stage(stage)).as_posix()
            with log.open() as f:
                done[name] = max(0, sum(1 for _ in f) - 1)  # less the header
        if done:
            out[stage] = done
    return out


@contextlib.contextmanager
def _no_writer(run_dir: Path) -> Iterator[None]:
    """``run_lock.no_writer``, its refusal as a ``CarryError`` (one line on the CLI)."""
    try:
        with no_writer(run_dir):
            yield
    except RunLockedError as err:
        raise CarryError(run_dir, f"is being written by {err.holder}", "stop that run first "
                         "(Ctrl-C or SIGTERM: it resumes from where it stopped), then "
                         "retry") from None


def _mb(n: int) -> str:
    return f"{n / 1e6:.2f} MB"


def _pack_remedy(run_dir: Path) -> str:
    return (f"copy the run folder itself to the next machine (rsync -a {run_dir} ...), or "
            "raise the bound (--max-mib) if the repository can take the carry")


def is_carry(path: str | Path) -> bool:
    """Whether ``path`` is a carry (a folder whose manifest names a carry format)."""
    try:
        return "carry_format" in json.loads((Path(path) / MANIFEST).read_text())
    except (OSError, ValueError, TypeError):
        return False


def pack(run_dir: str | Path, into: str | Path, limit: int = MAX_BYTES) -> Path:
    """Write the carry of the run folder ``run_dir`` to ``into/<run>`` (replacing an older
    carry of that run once the new one is whole) and return it. Refuses a folder that is
    not a run folder, a run still writing it (stop it first: it resumes), a target that is
    not a carry, and a carry over ``limit`` bytes."""
    run_dir = Path(run_dir)
    name = run_dir.resolve().name
    if not bundle.is_run_folder(run_dir):
        raise CarryError(run_dir, "is not a run folder (no run.json)",
                         "pass the folder `python -m sumo_grid.run` wrote (its out=...)")
    target = Path(into) / name
    if target.resolve() == run_dir.resolve() or target.resolve().is_relative_to(
            run_dir.resolve()):
        raise CarryError(target, "is the run folder itself, or inside it",
                         "pack into another folder (--into DIR, e.g. "
                         "docs/results/<study>/carry)")
    if target.exists() and not is_carry(target):
        raise CarryError(target, "exists and is not a carry, so packing would replace it",
                         "pack into another folder (--into), or move that folder away")
    with _no_writer(run_dir):
        return _pack(run_dir, target, name, limit)


def _pack(run_dir: Path, target: Path, name: str, limit: int) -> Path:
    from sumo_grid.atomic import atomic_dir, write_json_atomic

    files = carried_files(run_dir)
    total = sum(f.stat().st_size for f in files)
    if total > limit:
        big = max(files, key=lambda f: f.stat().st_size)
        raise CarryError(run_dir, f"run {name}'s carry would hold {_mb(total)} in "
                         f"{len(files)} files, over the {limit / 2**20:.3g} MiB a carry may "
                         f"hold (the largest: {big.relative_to(run_dir).as_posix()}, "
                         f"{_mb(big.stat().st_size)})", _pack_remedy(run_dir))
    with atomic_dir(target) as work:  # an older carry of the run goes once this is whole
        copy = work / RUN_FILES
        for path in files:
            dest = copy / path.relative_to(run_dir)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, dest)
        listed = bundle.file_entries(copy)  # the copy's bytes, not the source's
        write_json_atomic(work / MANIFEST, {
            "carry_format": CARRY_FORMAT, "run": name,
            "packed": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "stages": bundle.finished_prints(run_dir), "under_way": under_way(run_dir),
            "progress": progress(run_dir),
            "files": listed, "bytes": sum(f["bytes"] for f in listed.values())})
    return target


def _unpack_remedy(carry: Path) -> str:
    return (f"pack the run again on the machine that has it (python -m sumo_grid.study.carry "
            f"pack RUN --into {carry.parent}), or restore {carry} from git")


def read_carry(carry: str | Path) -> dict[str, Any]:
    """A carry's manifest, its format and run name checked (its files are not:
    ``unpack`` checks them); ``CarryError`` otherwise."""
    carry = Path(carry)
    path = carry / MANIFEST
    if not path.is_file():
        what = ("a run folder, not its carry" if bundle.is_run_folder(carry)
                else "not a carry")
        raise CarryError(path, f"is missing: {carry} is {what}",
                         "pass the folder `python -m sumo_grid.study.carry pack RUN --into "
                         "DIR` wrote (DIR/<run>)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise CarryError(path, f"is not readable JSON ({err})", _unpack_remedy(carry)) from None
    if not isinstance(manifest, dict) or "carry_format" not in manifest:
        raise CarryError(path, "is not a carry manifest (no carry_format)",
                         _unpack_remedy(carry))
    if manifest["carry_format"] != CARRY_FORMAT:
        raise CarryError(path, f"carry format {manifest['carry_format']}; this sumo_grid "
                         f"reads format {CARRY_FORMAT}", "unpack it with the sumo_grid that "
                         "packed it, or pack the run again with this one")
    name = manifest.get("run")
    if not isinstance(name, str) or name in ("", ".", "..") or Path(name).name != name:
        raise CarryError(path, f"names no plain run folder ({name!r})", _unpack_remedy(carry))
    return manifest


def passed(carried: dict[str, str], prints: dict[str, str]) -> bool:
    """Whether a run whose finished stages have the fingerprints ``prints`` has every
    stage the carry finished (``carried``), with the same fingerprint: it is as far on as
    the carry, or further."""
    return all(prints.get(stage) == p for stage, p in carried.items())


def kept_here(carry: str | Path, into: str | Path) -> bool:
    """Whether ``unpack`` keeps the run folder already at ``into/<run>`` (it has the
    carry's finished stages) instead of restoring the carry."""
    manifest = read_carry(carry)
    target = Path(into) / manifest["run"]
    return bundle.is_run_folder(target) and passed(manifest.get("stages", {}),
                                                   bundle.finished_prints(target))


def unpack(carry: str | Path, into: str | Path) -> Path:
    """Restore the carry ``carry`` as the run folder ``into/<run>`` and return it, every
    file checked against the manifest first. A run folder already there with the carry's
    finished stages (same fingerprints; more allowed) is kept as it is (``kept_here``); one
    with other finished stages, or anything else there, is refused."""
    from sumo_grid.atomic import atomic_dir

    carry = Path(carry)
    manifest = read_carry(carry)
    remedy = _unpack_remedy(carry)
    files = manifest.get("files", {})
    bundle.verify_files(carry / RUN_FILES, files, remedy, manifest=MANIFEST, what="carry",
                        error=CarryError)
    target = Path(into) / manifest["run"]
    keep = (f"unpack into another folder (--into), or delete {target} if what it holds "
            "is not needed")
    if bundle.is_run_folder(target):
        here, carried = bundle.finished_prints(target), manifest.get("stages", {})
        if passed(carried, here):
            return target  # as far on as the carry, or further: this machine's is kept
        differ = [s for s in STAGE_ORDER if here.get(s) != carried.get(s)]
        raise CarryError(target, f"holds run {manifest['run']} with other finished "
                         f"stages than the carry's (they differ in {', '.join(differ)})",
                         keep)
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise CarryError(target, "exists and is not a run folder", keep)
    with atomic_dir(target) as work:
        for rel in files:
            dest = work / rel
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(carry / RUN_FILES / rel, dest)
        # The copy checked too, before it replaces anything.
        bundle.verify_files(work, files, remedy, manifest=MANIFEST, what="carry",
                            error=CarryError)
    return target


def finished(run_dir: str | Path) -> bool:
    """Whether a run folder's own bundle is current: its every stage finished, as its
    bundle records (``bundle.matches``)."""
    return bundle.matches(Path(run_dir) / bundle.FOLDER, bundle.finished_prints(run_dir))


def carries(into: str | Path) -> list[tuple[Path, dict[str, Any]]]:
    """The carries in the folder ``into`` with their manifests, by name (other entries,
    such as its page, left out; none where the folder is missing)."""
    into = Path(into)
    found = sorted(p for p in into.iterdir() if is_carry(p)) if into.is_dir() else []
    return [(p, read_carry(p)) for p in found]


def _list_command(into: Path) -> str:
    """The command that prints the carries' page of ``into`` (the page names it)."""
    return f"python -m sumo_grid.study.carry list {into.as_posix()}"


def prune(into: str | Path, bundles: str | Path) -> list[Path]:
    """Delete the carries in ``into`` whose run's bundle in ``bundles`` (``<run>/``) has
    gone past them (it holds every stage the carry finished, with the same fingerprint:
    the run finished from the carry, here or on another machine); returns them. Other
    carries, and anything else in ``into``, are left."""
    gone = []
    for carry, manifest in carries(into):
        published = Path(bundles) / manifest["run"]
        if not bundle.is_bundle(published):
            continue
        try:
            stages = bundle.open_bundle(published).get("stages", {})
        except ArtifactError:
            continue  # a damaged bundle is the report's to name, and the carry may be needed
        if passed(manifest.get("stages", {}), stages):
            shutil.rmtree(carry)
            gone.append(carry)
    return gone


def listing(into: str | Path, command: str) -> str:
    """A markdown page of the carries in ``into``: each run, when it was packed, its
    size, its finished stages and the stages under way with each training's updates, and
    how a new machine goes on with them (``command``: the one that wrote the page)."""
    rows = []
    for _, m in carries(into):
        going = []
        for stage in m.get("under_way", []):
            done = m.get("progress", {}).get(stage, {})
            going.append(stage + (" (updates done: " + ", ".join(
                f"{k} {v}" for k, v in done.items()) + ")" if done else ""))
        rows.append(f"| `{m['run']}` | {m.get('packed', '-')} | "
                    f"{_mb(int(m.get('bytes', 0)))} | "
                    f"{', '.join(sorted(m.get('stages', {}), key=stage_rank)) or 'none'} | "
                    f"{'; '.join(going) or 'none'} |")
    table = ["| run | packed (UTC) | size | finished stages | under way |",
             "|:----|:-------------|-----:|:----------------|:----------|", *rows] if rows \
        else ["No run is carried here."]
    return "\n".join([
        "# Runs under way, carried", "",
        f"Written by `{command}`. Each folder here is a run's carry "
        "(`python -m sumo_grid.study.carry`, docs/usage.md \"Carrying a run to another "
        "machine\"): the run folder of a run that did not finish on the machine that "
        "started it, every file's sha256 in its `carry.json`.", "", *table, "",
        "The study's own command (`make study...`, `make ladder`) unpacks these before its "
        "runs go on (a run folder already as far on is kept) and prunes each carry whose "
        "run's published bundle has passed it. By hand: `python -m sumo_grid.study.carry "
        f"unpack {Path(into).as_posix()}/<run> --into runs/` (a ladder's rungs: "
        "`--into runs/ladder/`), then the run's own command with the same settings: "
        "finished stages are up to date, a stage under way resumes (a learner from its "
        "`resume.pt`, a GRID fit from its state in `grid/resume/`).", ""])


def write_listing(into: str | Path) -> Path | None:
    """Rewrite ``into/README.md``, the page of the carries there (``listing``), where the
    folder exists; ``pack`` and ``prune`` keep it current on the command line."""
    into = Path(into)
    if not into.is_dir():
        return None
    from sumo_grid.atomic import write_text_atomic

    path = into / LISTING
    write_text_atomic(path, listing(into, _list_command(into)))
    return path


def _describe(manifest: dict[str, Any]) -> str:
    done = sorted(manifest.get("stages", {}), key=stage_rank)  # the manifest sorts keys
    going = manifest.get("under_way", [])
    return (f"{_mb(int(manifest.get('bytes', 0)))} in {len(manifest.get('files', {}))} files;"
            f" finished: {', '.join(done) or 'none'}; under way: {', '.join(going) or 'none'}")


def main(argv: list[str] | None = None) -> int:
    """The command line: ``pack RUN... --into DIR``, ``unpack CARRY... --into RUNS``,
    ``prune DIR --bundles BUNDLES`` and ``list DIR``; bad input prints one ``error:`` line
    and exits 2."""
    parser = argparse.ArgumentParser(prog="python -m sumo_grid.study.carry",
                                     description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("pack", help="write each run folder's carry to DIR/<run>")
    p.add_argument("runs", type=Path, nargs="+", metavar="RUN",
                   help="a run folder (the run's out=)")
    p.add_argument("--into", type=Path, required=True,
                   help="where the carries go (e.g. docs/results/<study>/carry)")
    p.add_argument("--unfinished", action="store_true",
                   help="skip a run whose own bundle is current (finished: its bundle, "
                        "published, is the study's record)")
    p.add_argument("--max-mib", type=float, default=MAX_BYTES / 2**20,
                   help="refuse a carry larger than this (default: %(default)g)")
    u = sub.add_parser("unpack", help="restore each carry as the run folder RUNS/<run>")
    u.add_argument("carries", type=Path, nargs="+", metavar="CARRY",
                   help="a carry folder (DIR/<run>)")
    u.add_argument("--into", type=Path, required=True, help="the runs folder (e.g. runs/)")
    v = sub.add_parser("list", help="print the page of the carries in DIR (pack and prune "
                                    "keep DIR/README.md, the same page, current)")
    v.add_argument("into", type=Path, help="the carries' folder")
    r = sub.add_parser("prune", help="delete the carries whose run's published bundle has "
                                     "gone past them")
    r.add_argument("into", type=Path, help="the carries' folder")
    r.add_argument("--bundles", type=Path, required=True,
                   help="the study's published bundles (docs/results/<study>/runs)")
    args = parser.parse_args(argv)
    try:
        if args.command == "pack":
            for run in args.runs:
                if args.unfinished and bundle.is_run_folder(run) and finished(run):
                    print(f"not carried: {run} is finished (its bundle is the record)")
                    continue
                target = pack(run, args.into, int(args.max_mib * 2**20))
                print(f"carried {run} -> {target} ({_describe(read_carry(target))})")
            write_listing(args.into)
            print("next: commit the carries; on the next machine unpack them and rerun the "
                  "runs' command with the same settings (make study does both)")
        elif args.command == "unpack":
            for carry in args.carries:
                kept = kept_here(carry, args.into)
                target = unpack(carry, args.into)
                print(f"kept {target}: it has the carry's finished stages" if kept else
                      f"restored {target} ({_describe(read_carry(carry))})")
            print("next: rerun the runs' command with the same settings: finished stages "
                  "are up to date, a stage under way resumes")
        elif args.command == "list":
            print(listing(args.into, _list_command(args.into)), end="")
        else:
            for carry in prune(args.into, args.bundles):
                print(f"pruned {carry}: its run's bundle in {args.bundles} has gone past it")
            write_listing(args.into)
    except (ArtifactError, OSError) as err:  # the CLI's contract: one line, no traceback
        text = " ".join(str(err).split())
        if isinstance(err, OSError) and "Fix:" not in text:
            text += ". Fix: check the paths given and the space and permissions there"
        print(f"error: {text}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
