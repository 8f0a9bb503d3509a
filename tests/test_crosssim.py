"""The cross-simulator report on tiny runs: tables in markdown/LaTeX/CSV (the LaTeX parsed
as a booktabs table fragment), the transfer matrix, figures, report.md, the CLI."""

from __future__ import annotations

import re
import subprocess
import sys

import pandas as pd
import pytest

from sumo_grid.report.runs import load_run, load_runs, pooled
from sumo_grid.report.transfer import transfer_matrix
from sumo_grid.scenario import load_scenario


def check_tabular(tex: str) -> int:
    """Parse a booktabs ``tabular`` fragment; return its body row count or fail."""
    text = tex.strip()
    head = re.match(r"\\begin\{tabular\}\{([lcr|]+)\}\n", text)
    assert head, text[:80]
    assert text.endswith(r"\end{tabular}")
    cols = len(head.group(1).replace("|", ""))
    assert text.count(r"\toprule") == text.count(r"\midrule") == text.count(r"\bottomrule") == 1
    depth = 0
    for ch in re.sub(r"\\[{}]", "", text):  # braces balance, escaped ones aside
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0
    assert depth == 0
    rows, body_started = 0, False
    for line in text.splitlines()[1:-1]:
        if line.strip() in (r"\toprule", r"\midrule", r"\bottomrule"):
            body_started |= line.strip() == r"\midrule"
            continue
        assert line.rstrip().endswith(r"\\"), line
        body = line.rstrip()[:-2]
        assert len(re.findall(r"(?<!\\)&", body)) == cols - 1, line
        assert not re.search(r"(?<!\\)[%#_]", body), line  # specials escaped
        assert body.count("$") % 2 == 0, line
        rows += body_started
    return rows


def test_report_from_one_run(tiny_run, tmp_path):
    run, _ = tiny_run
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.report.crosssim", str(run), "--out",
                           str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    report = (out / "report.md").read_text()
    for name in ("table1_sumo", "lanes_sumo", "finetune_sumo", "transfer"):
        tex = (out / f"{name}.tex").read_text()
        if tex:
            numbers = pd.read_csv(out / f"{name}.csv")
            if name == "transfer":  # long in the CSV: one row per (trained, evaluated) cell
                numbers = numbers.drop_duplicates(["method", "mode", "trained_in"])
            assert check_tabular(tex) == len(numbers), name
        assert (out / f"{name}.md").is_file()
    assert "## Transfer matrix" in report and "lane_occupancy.png" in report
    # Both modes side by side, the claims with their verdicts, the one-run statistics.
    assert {"greedy", "sampled"} <= set(pd.read_csv(out / "transfer.csv")["mode"])
    assert "## Claims" in report and "One run: figures are the mean ± s.e." in report
    claims = report.split("## Claims")[1].split("\n## ")[0]
    # 3 reward claims + 17 policy claims per mode, each with the paper's figure beside it.
    assert claims.count("(paper: ") == 3 + 2 * 17
    assert "(paper: 34.7 vs 29.8: +16.4%)" in claims
    # The Sensitivity check opens the report, before the runs, with the crawler in it.
    assert report.index("## Sensitivity") < report.index("## Runs")
    sensitivity = report.split("## Sensitivity")[1].split("\n## ")[0]
    assert "crawler's return at most 0.75 of the overtaker's" in sensitivity
    assert "fails the Sensitivity check" in sensitivity  # a tiny study cannot pass it
    assert "crawler" in (out / "table1_sumo.md").read_text()
    assert "(mode: greedy)" in claims and "(mode: sampled)" in claims
    # R_g's speed response is read beside the truth's, computed from the run's recordings.
    assert re.search(r"the true general reward's own: -?\d", claims), claims
    assert "were not trained in these runs" in claims or "whole gap" in claims
    assert (out / "lane_occupancy.png").stat().st_size > 5000
    assert (out / "transfer.png").stat().st_size > 5000
    # Every policy trained in SUMO has its home cell (retained 1) and its SUMO->highway cell.
    matrix = pd.read_csv(out / "transfer.csv")
    assert set(matrix["trained_in"]) == {"sumo"}
    assert set(matrix["evaluated_in"]) == {"sumo", "highway"}
    home = matrix[matrix["evaluated_in"] == "sumo"]
    assert (home["retained"] == 1.0).all()
    away = matrix[matrix["evaluated_in"] == "highway"]
    assert (away["retained"] - away["return"] / away["home_return"]).abs().max() < 1e-12
    lanes = (out / "lanes_sumo.md").read_text()
    assert "paper lane 0" in lanes
    # 4lane's reward is not the paper's (4lane_paper keeps it): no published figures here.
    table = pd.read_csv(out / "table1_sumo.csv")
    assert not any(c.startswith("paper_") for c in table.columns)
    assert "no paper columns: the paper describes 4lane_paper" in report


def test_verdicts_against_another_budgets_runs(tiny_run, tmp_path):
    """--against: each claim's verdict beside its verdict on other runs; against the same
    run every verdict agrees, and runs of another scenario are refused."""
    import types

    from sumo_grid.report.crosssim import ReportError, build_report, verdicts_against

    run = tiny_run[0]
    report = build_report([run], tmp_path / "report", against=[run]).read_text()
    claims = report.split("## Claims")[1].split("\n## ")[0]
    section = claims.split("### Across budgets (sumo)")[1]
    assert "budget=tiny (these runs)" in section and "budget=tiny (--against)" in section
    assert "those set against them (these; theirs): none." in claims
    rows = [line for line in section.splitlines() if line.startswith("| ")][1:]
    assert len(rows) == 3 + 2 * 17  # every claim, in every mode
    assert all(re.search(r" in both *\|", line) for line in rows), rows
    with pytest.raises(ReportError, match="scenario"):
        verdicts_against([], {}, load_runs([run]), types.SimpleNamespace(name="merge"))


def test_paper_figures_stand_beside_ours_in_the_papers_scenario(tiny_run, tmp_path,
                                                                 monkeypatch):
    """The paper's published numbers beside ours, for the run of the paper's scenario (the
    tiny run's 4lane stands in for 4lane_paper: same road, team and lanes)."""
    from sumo_grid.report.crosssim import build_report
    from sumo_grid.study import methods

    monkeypatch.setattr(methods, "PAPER_SCENARIO", "4lane")
    out = build_report([tiny_run[0]], tmp_path / "report")
    table = pd.read_csv(out.parent / "table1_sumo.csv")
    grid = table[table["method"] == "GRID"]
    assert grid["paper_generalist_return"].iloc[0] == pytest.approx(34.7)


def test_bad_run_directory_is_one_error_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.report.crosssim", str(tmp_path),
                           "--out", str(tmp_path / "r")], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "run.json" in lines[0]


# The twin-trained tiny study (``tiny_run_highway``) and a report over both runs: about four
# minutes on 2 loaded cores. The default suite keeps the parts at less cost: the SUMO run's
# matrix cells into the twin (test_report_from_one_run), a third simulator's rows
# (test_study_methods), IPPO trained in the twin (test_ippo::test_highway_twin_smoke).
@pytest.mark.expensive
def test_transfer_matrix_on_a_sumo_and_a_highway_run(tiny_run, tiny_run_highway, tmp_path):
    runs = [load_run(tiny_run[0]), load_run(tiny_run_highway[0])]
    frame = pooled(runs)
    matrix = transfer_matrix(frame, load_scenario("4lane"))
    for method in ("ippo", "generalist"):
        cells = matrix[matrix["method"] == method]
        assert {(t, e) for t, e in zip(cells["trained_in"], cells["evaluated_in"],
                                       strict=True)} == {
            ("sumo", "sumo"), ("sumo", "highway"), ("highway", "sumo"),
            ("highway", "highway")}
        for trained in ("sumo", "highway"):
            for mode in ("greedy", "sampled"):
                mine = cells[(cells["trained_in"] == trained)
                             & (cells["mode"] == mode)].set_index("evaluated_in")
                assert mine.loc[trained, "retained"] == pytest.approx(1.0)
                other = "highway" if trained == "sumo" else "sumo"
                assert mine.loc[other, "retained"] == pytest.approx(
                    mine.loc[other, "return"] / mine.loc[trained, "return"])
    out = tmp_path / "both"
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.report.crosssim", str(tiny_run[0]),
                           str(tiny_run_highway[0]), "--out", str(out)],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    for sim in ("sumo", "highway"):
        check_tabular((out / f"lanes_{sim}.tex").read_text())
    report = (out / "report.md").read_text()
    assert "cross_pearson_general" in report and "retained" in report
    across = report.split("### Across simulators", 1)[1].split("## ", 1)[0]
    assert "| highway" in across and "| sumo" in across
    assert across.count("Generalist pretraining beats the Right Specialist") >= 2  # per mode
    pearson = pd.read_csv(out / "cross_pearson_general.csv")
    assert set(pearson["recordings_from"]) == {"sumo", "highway"}
    summary = pd.read_csv(out / "cross_pearson_summary.csv")
    # Each R_g on its own run's recordings and on the other simulator's run's.
    assert sorted(zip(summary["R_g learnt in"], summary["recordings from"],
                      summary["recordings"], strict=True)) == [
        ("highway", "highway", "own run"), ("highway", "sumo", "other runs"),
        ("sumo", "highway", "other runs"), ("sumo", "sumo", "own run")]


def test_runs_of_one_simulator_are_aggregated_per_run(tiny_run, tmp_path):
    import shutil

    from sumo_grid.report.paper_tables import lane_table

    one = load_run(tiny_run[0])
    twin = tmp_path / "copy-of-run"
    shutil.copytree(tiny_run[0], twin)
    both = pooled([one, load_run(twin)])
    # The trained policies' episodes twice; the references' once (the copy evaluated them
    # on the same seeds: one measurement, counted once).
    refs = one.results["trained_in"] == "none"
    assert len(both) == 2 * (~refs).sum() + refs.sum() and both["run"].nunique() == 2
    scenario = load_scenario("4lane")
    _, single = lane_table(one.results, "sumo", scenario)
    _, double = lane_table(both, "sumo", scenario)
    built_in = single["mode"] == "any (built-in)"
    assert built_in.any() and (~built_in).any()
    times = built_in.map({True: 1, False: 2})
    assert (double["vehicle_episodes"] == times * single["vehicle_episodes"]).all()
    # The same episodes twice: each run's occupancy is the one run's, and so their mean.
    cols = [c for c in single.columns if c.startswith("paper_lane_")]
    pd.testing.assert_frame_equal(single[cols], double[cols])
    assert (single["entropy_bits_over"] == "vehicle-episodes").all()
    trained = double[~built_in]
    assert (trained["entropy_bits_over"] == "runs").all()
    assert (trained["entropy_bits_n"] == 2).all()
    assert (double.loc[built_in, "entropy_bits_over"] == "vehicle-episodes").all()
