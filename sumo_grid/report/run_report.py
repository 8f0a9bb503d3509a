"""A finished run's own report (``RUN/report/``) and the headline the run ends with.

The report is built again only when what it is built from changed: the run (its bundle's
``run_digest``: config, scenario, every stage's fingerprint and timing) or sumo_grid's
code; ``REPORT_INPUTS`` records both."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from sumo_grid.report.crosssim import build_report
from sumo_grid.report.paper_tables import paper_note, table1, vehicles_text
from sumo_grid.report.runs import Run, load_run, team_size
from sumo_grid.report.transfer import transfer_display, transfer_matrix
from sumo_grid.scenario import load_scenario
from sumo_grid.study.layout import RunLayout


def headline(run: Run) -> str:
    """The study's headline for one run: Table 1 in its home simulator and its transfer
    matrix (markdown)."""
    scenario = load_scenario(run.scenario)
    vehicles = team_size(run.results)
    display, _ = table1(run.results, run.simulator, scenario, vehicles, [run])
    matrix = transfer_matrix(run.results, scenario)
    parts = [f"Table 1 ({run.simulator}, {vehicles_text(vehicles)}"
             f"{paper_note(scenario, vehicles)}):",
             display.to_markdown(index=False) if len(display) else "(no generalist or "
             "fine-tuned policy in this run)", "",
             "Transfer (mean return; in brackets the share of the home return):",
             transfer_display(matrix).to_markdown(index=False) if len(matrix) else "(none)"]
    return "\n".join(parts)


REPORT_INPUTS = "inputs.json"
"""In a run's report folder: what it was built from (``report_inputs``)."""


def code_digest() -> str:
    """sha256 of sumo_grid's own code: a new version of the report rebuilds it."""
    code = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]
    for f in sorted(package.rglob("*.py")):
        code.update(str(f.relative_to(package)).encode() + b"\0" + f.read_bytes())
    return code.hexdigest()


def report_inputs(run_dir: str | Path) -> dict[str, str]:
    """What a run's own report is built from: the run, as its bundle's manifest records
    it (``study.bundle.run_digest``; the bundle is written again first where it is stale),
    and sumo_grid's code."""
    from sumo_grid.study.bundle import bundle_of, read_manifest

    manifest = read_manifest(bundle_of(run_dir))
    return {"run": str(manifest.get("run_digest")), "sumo_grid code": code_digest()}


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
