"""The oracle's learning-curve table on hand-made vehicle-episodes (its rule: the share
of the overtaker's return against the Sensitivity check's 0.9), and a run without the
grid stage refused with one error line. The curve itself is measured in
docs/results/oracle_curve_4lane_paper.md."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from sumo_grid.analysis import oracle_curve
from sumo_grid.scenario import load_scenario


def episodes(policy: str, mean: float, n: int = 12) -> pd.DataFrame:
    returns = mean + np.linspace(-1, 1, n)
    frame = pd.DataFrame({"policy": policy, "return": returns, "length": 40.0,
                          "crash_rate": 0.0, "mean_speed": 28.0})
    for k in range(4):
        frame[f"steps_lane_{k}"] = 10
    return frame


def test_the_first_rung_at_ninety_percent_of_the_overtaker():
    scenario = load_scenario("4lane_paper")
    frame = pd.concat([episodes("overtaking", 30.0), episodes("oracle@20", 18.0),
                       episodes("oracle@40", 26.0), episodes("oracle@80", 28.5)])
    rows = oracle_curve.table(frame, scenario, [20, 40, 80], 1024)
    assert rows["reaches"].tolist() == [False, False, True]  # 0.60, 0.87, 0.95
    assert rows["share_of_overtaker"].round(2).tolist() == [0.6, 0.87, 0.95]
    assert rows["env_steps"].tolist() == [20480, 40960, 81920]
    assert (rows["share_low"] < rows["share_of_overtaker"]).all()
    assert rows["entropy_bits"].tolist() == [2.0, 2.0, 2.0]  # 10 steps in each lane


def test_a_run_without_its_grid_stage_is_one_error_line(tmp_path, capsys):
    (tmp_path / "run.json").write_text(json.dumps({"config": {}}))
    assert oracle_curve.main(["--run", str(tmp_path), "--out", str(tmp_path / "c.md")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "stages=[record,grid]" in err
    assert len(err.strip().splitlines()) == 1
    assert oracle_curve.main(["--run", str(tmp_path), "--rungs", "0,x",
                              "--out", str(tmp_path / "c.md")]) == 2
