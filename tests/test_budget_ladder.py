"""The budget ladder (``analysis.budget_ladder``): its choice rule and settling rule on toy
claims, the stages each axis reruns (the pipeline's own fingerprints), bad input answered
with one ``error:`` line, and the whole ladder climbed on the tiny drivers' run: its rung
folders, only the affected stages run again, its page, plots, CSV and preset, and a
second climb that reruns nothing."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from omegaconf import OmegaConf

from sumo_grid.analysis import budget_ladder as bl
from sumo_grid.launch import compose
from sumo_grid.report.claims import INCONCLUSIVE, REFUTED, REPRODUCED, Claim
from sumo_grid.report.statistics import EPISODES, Estimate

TINY = ["scenario=4lane", "simulator=sumo", "seed=0", "budget=tiny",
        "record.demonstrators=drivers", "record.epsilons=[1.0,0.0]"]
"""The ``tiny_drivers_run`` fixture's configuration."""


def est(mean: float, half: float = 1.0) -> Estimate:
    return Estimate(mean, mean - half, mean + half, 30, EPISODES)


def claim(name: str, verdict: str, grid: float, bc: float, mode: str = "greedy") -> Claim:
    return Claim(name, verdict, [], mode, "-", {"GRID": est(grid), "BC": est(bc)})


def test_a_verdict_that_flips_at_the_top_rung_picks_the_top_rung_unconfirmed():
    by_rung = {1: {("a", "greedy"): INCONCLUSIVE, ("b", "greedy"): REPRODUCED},
               4: {("a", "greedy"): INCONCLUSIVE, ("b", "greedy"): REPRODUCED},
               16: {("a", "greedy"): REPRODUCED, ("b", "greedy"): REPRODUCED}}
    choice = bl.choose(by_rung)
    assert (choice.multiple, choice.confirmed) == (16, False)
    assert choice.changes == ((4, 16, "a", "greedy", INCONCLUSIVE, REPRODUCED),)


def test_without_a_flip_the_cheapest_rung_is_chosen_and_confirmed():
    same = {("a", "greedy"): REFUTED, ("a", "sampled"): INCONCLUSIVE}
    choice = bl.choose({1: same, 4: dict(same), 16: dict(same)})
    assert (choice.multiple, choice.confirmed, choice.changes) == (1, True, ())
    alone = bl.choose({1: same})
    assert (alone.multiple, alone.confirmed) == (1, False)  # nothing above it says it holds


def test_a_flip_low_on_the_ladder_picks_the_rung_above_it():
    by_rung = {1: {("a", "greedy"): REFUTED}, 4: {("a", "greedy"): REPRODUCED},
               16: {("a", "greedy"): REPRODUCED}}
    assert (bl.choose(by_rung).multiple, bl.choose(by_rung).confirmed) == (4, True)
    # A claim the report has at one rung only counts as a change.
    missing = {1: {("a", "greedy"): REFUTED}, 4: {}}
    assert bl.choose(missing).changes[0][-1] == bl.NOT_ASSESSED


def test_an_axis_settles_where_no_verdict_changes_and_no_figure_leaves_its_interval():
    low = [claim("GRID above BC", INCONCLUSIVE, 10.0, 9.5)]
    near = [claim("GRID above BC", INCONCLUSIVE, 10.6, 9.0)]  # inside [9, 11], [8.5, 10.5]
    far = [claim("GRID above BC", INCONCLUSIVE, 12.0, 9.0)]  # GRID left its interval
    flipped = [claim("GRID above BC", REPRODUCED, 10.2, 9.4)]
    assert bl.settled(low, near)
    assert not bl.settled(low, far)
    assert bl.compared(low, far) == {"GRID above BC (greedy): GRID": True,
                                     "GRID above BC (greedy): BC": False}
    assert not bl.settled(low, flipped)
    # A figure without an interval (a reward claim of one run) cannot be judged: passed
    # over beside judged ones, and alone it settles nothing.
    no_interval = Claim("R_g rewards speed", INCONCLUSIVE, [], "recordings", "-",
                        {"R_g": Estimate(0.2, None, None, 1, "runs")})
    assert bl.settled([*low, no_interval], [*near, no_interval])
    assert bl.compared([no_interval], [no_interval]) == {}
    assert not bl.settled([no_interval], [no_interval])


def test_bad_input_is_one_error_line(capsys, tmp_path):
    out = str(tmp_path / "l.md")
    for argv, words in ((["--axes", "finetune,speed"], "unknown axis speed"),
                        (["--rungs", "0,4"], "at least 1"),
                        (["--rungs", "1,x"], "whole multiples"),
                        (["--axes", ""], "unknown axis")):
        assert bl.main([*argv, "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and words in err, err
        assert len(err.strip().splitlines()) == 1
    assert bl.main(["--plan", "--out", out, "budget=nosuch"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "budget=nosuch" in err
    assert not Path(out).exists()


def test_each_axis_reruns_the_stages_its_keys_feed(tmp_path):
    base = compose([*TINY, f"out={tmp_path / 'base'}"])
    expected = {
        "recorded": ["record", "grid", "generalist", "baselines", "finetune", "evaluate"],
        "generalist": ["generalist", "finetune", "evaluate"],
        "finetune": ["finetune", "evaluate"],
        "finetune_same": ["finetune", "evaluate"],
        "bc_demos": ["record", "grid", "generalist", "baselines", "finetune", "evaluate"],
        "airl": ["baselines", "finetune", "evaluate"]}
    assert list(expected) == list(bl.AXES)
    for name, stages in expected.items():
        rungs = bl.rungs_of(bl.AXES[name], base, [1, 4], tmp_path / "base", tmp_path / "l")
        assert rungs[0].base is not bl.AXES[name].control
        top = rungs[-1]
        assert top.out == tmp_path / "l" / f"base-{name}-x4"
        for key in bl.AXES[name].keys:
            assert top.settings[key] == 4 * OmegaConf.select(base, key)
        cfg = bl.compose_rung([*TINY, f"out={tmp_path / 'base'}"], top, None)
        assert bl.reruns(base, cfg) == stages, name
    control = bl.rungs_of(bl.AXES["finetune_same"], base, [1], tmp_path / "base",
                          tmp_path / "l")[0]
    # Every prior at the run's IPPO learning rate and one beta; the specialist keeps its own.
    assert {control.settings[f"finetune.{p}.learning_rate"]
            for p in ("grid", "bc", "airl", "wrong")} == {float(base.ippo.learning_rate)}
    assert len({control.settings[f"finetune.{p}.beta"] for p in ("grid", "bc", "airl",
                                                                  "wrong")}) == 1
    assert not any(k.startswith("finetune.right") for k in control.settings)


def timing(run: Path, stage: str) -> dict:
    return json.loads((run / stage / "timing.json").read_text())


def climb(base: Path, tmp_path: Path, axes: str) -> tuple[list[str], Path, Path]:
    """The ladder's command line over the tiny drivers' run (rungs 1 and 2)."""
    ladder_dir, out = tmp_path / "ladder", tmp_path / "docs" / "budget_ladder.md"
    return (["--scenario", "4lane", "--simulator", "sumo", "--seed", "0", "--axes", axes,
             "--rungs", "1,2", "--base", str(base), "--ladder-dir", str(ladder_dir),
             "--out", str(out), "--write-preset", str(tmp_path / "study.yaml"), *TINY[3:],
             "progress=false"], ladder_dir, out)


STAGES_RUN = {"finetune": {"finetune", "evaluate"},
              "airl": {"baselines", "finetune", "evaluate"}}


def check_ladder(base: Path, tmp_path: Path, axes: list[str], capsys) -> None:
    argv, ladder_dir, out = climb(base, tmp_path, ",".join(axes))
    assert bl.main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    rungs = {a: ladder_dir / f"{base.name}-{a}-x2" for a in axes}
    for axis, rung in rungs.items():
        assert (rung / "bundle" / "manifest.json").is_file(), axis
        assert f"[ladder] {axis} x2" in printed
        for stage in ("rollout", "record", "grid", "generalist", "baselines", "finetune",
                      "evaluate"):
            same = timing(rung, stage) == timing(base, stage)
            assert same is (stage not in STAGES_RUN[axis]), (axis, stage)  # copied, or run
    config = json.loads((rungs[axes[0]] / "run.json").read_text())["config"]
    if "finetune" in rungs:
        assert (config["finetune"]["ppo"]["updates"], config["finetune"]["curve_every"]) \
            == (4, 2)  # tiny's 2 and 1, doubled
    text = out.read_text()
    for part in ("# Budget ladder", "Regenerate with: `python -m sumo_grid.analysis."
                 "budget_ladder", "## Proposed `budget=study`", "| x1 ", "| x2 ",
                 "Every figure at every rung", "GRID's return is above BC's",
                 "training env steps"):
        assert part in text, part
    for axis in axes:
        assert f"## {bl.AXES[axis].label} (`{axis}`)" in text
        assert out.with_name(f"budget_ladder_{axis}.png").stat().st_size > 10_000
    rows = pd.read_csv(out.with_suffix(".csv"))
    assert set(rows["axis"]) == set(axes) and set(rows["rung"]) == {1, 2}
    assert set(rows["verdict"]) <= {REPRODUCED, REFUTED, INCONCLUSIVE}
    preset = OmegaConf.load(tmp_path / "study.yaml")
    assert preset.finetune.ppo.updates in (2, 4) and list(preset.grid.seeds) == [0, 1]
    # Climbed again: every rung is read from its bundle, nothing runs.
    before = {a: timing(r, "evaluate") for a, r in rungs.items()}
    assert bl.main(argv) == 0
    again = capsys.readouterr().out
    assert "running" not in again and again.count("not rerun") == len(axes)
    assert {a: timing(r, "evaluate") for a, r in rungs.items()} == before


def test_the_ladder_on_the_tiny_run(tiny_drivers_run, tmp_path, capsys):
    check_ladder(tiny_drivers_run[0], tmp_path, ["finetune"], capsys)


@pytest.mark.expensive
def test_two_axes_of_the_ladder_on_the_tiny_run(tiny_drivers_run, tmp_path, capsys):
    check_ladder(tiny_drivers_run[0], tmp_path, ["finetune", "airl"], capsys)


def test_the_plan_runs_nothing_and_names_each_rungs_stages(tiny_drivers_run, tmp_path, capsys):
    base, _ = tiny_drivers_run
    out = tmp_path / "plan.md"
    argv = ["--scenario", "4lane", "--axes", "generalist", "--rungs", "1,4", "--base",
            str(base), "--ladder-dir", str(tmp_path / "l"), "--out", str(out), "--plan",
            *TINY[3:]]
    assert bl.main(argv) == 0, capsys.readouterr().err
    text = out.read_text()
    assert "Not yet run" in text and "generalist.ppo.updates=8" in text
    assert "generalist, finetune, evaluate" in text
    assert not (tmp_path / "l").exists()
    # The projection scales the base's measured CPU time by the stages' work.
    minutes = bl.stage_minutes(base, compose([*TINY, "generalist.ppo.updates=8"]))
    assert minutes["generalist"][1] == "CPU"
    measured = timing(base, "generalist")["cpu_s"] / 60
    assert minutes["generalist"][0] == pytest.approx(4 * measured)
