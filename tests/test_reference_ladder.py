"""The reference ladder page on one real SUMO episode per reference: every built-in
reference, the crawler included, with the Sensitivity check's lines; bad input answered."""

from __future__ import annotations

import pandas as pd

from sumo_grid.analysis import reference_ladder


def test_one_seed_in_sumo_gives_every_reference_and_the_checks(tmp_path, capsys):
    out = tmp_path / "ladder.md"
    assert reference_ladder.main(["--scenario", "4lane_paper", "--episodes", "1",
                                  "--simulators", "sumo", "--out", str(out)]) == 0
    page = out.read_text()
    assert "high_speed 1, collision -0.5, lane_preference 0.1" in page
    for line in ("random < idle", "idle < overtaker", "careful lane keeper < overtaker",
                 "crawler's return at most 0.75 of the overtaker's",
                 "the demonstrators (rule-based drivers"):
        assert line in page
    assert "oracle" not in page.split("## sumo")[1]  # no oracle without a run
    episodes = pd.read_csv(out.with_suffix(".csv"))
    assert set(episodes["policy"]) == {"random", "idle", "crawler", "careful", "overtaking"}
    crawler = episodes[episodes["policy"] == "crawler"]
    # The crawler at the lowest target speed (20 m/s) survives every episode: 3 vehicles.
    assert len(crawler) == 3 and (crawler["crash_rate"] == 0).all()
    assert crawler["mean_speed"].between(19.5, 21.0).all()


def test_bad_simulator_is_one_error_line(tmp_path, capsys):
    assert reference_ladder.main(["--simulators", "carla", "--out",
                                  str(tmp_path / "x.md")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "carla" in err and len(err.splitlines()) == 1
