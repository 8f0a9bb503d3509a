"""The report's statistics across runs, the claim verdicts and the speed-matched
collision response, on hand-made frames (no simulator: the rules are arithmetic)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from sumo_grid.grid.diagnostics import collision_gap, collision_gap_matched
from sumo_grid.report import claims, statistics
from sumo_grid.report.statistics import Estimate
from sumo_grid.scenario import load_scenario


def toy_runs() -> pd.DataFrame:
    """Three runs of one policy, vehicle-episodes with returns whose run means are 10,
    12 and 17 (the runs have 2, 3 and 1 vehicle-episodes: a pooled mean would be 12.0)."""
    rows = [("r0", 9.0), ("r0", 11.0), ("r1", 10.0), ("r1", 12.0), ("r1", 14.0),
            ("r2", 17.0)]
    frame = pd.DataFrame(rows, columns=["run", "return"])
    frame["length"] = 40.0
    for k in range(4):
        frame[f"steps_lane_{k}"] = 10
    return frame


def test_across_runs_is_the_mean_of_run_means_with_scipys_interval_and_the_iqm():
    scenario = load_scenario("4lane")
    frame = toy_runs()
    e = statistics.estimate(frame, "return", scenario)
    assert e.over == statistics.RUNS and e.n == 3
    assert e.mean == pytest.approx((10 + 12 + 17) / 3)  # not the pooled 12.17
    res = stats.bootstrap((np.array([10.0, 12.0, 17.0]),), np.mean, confidence_level=0.95,
                          method="percentile", n_resamples=statistics.RESAMPLES,
                          rng=np.random.default_rng(statistics.SEED))
    assert (e.low, e.high) == (pytest.approx(res.confidence_interval.low),
                               pytest.approx(res.confidence_interval.high))
    # By hand: the resample means of 3 values lie between the smallest and the largest.
    assert 10.0 <= e.low < e.mean < e.high <= 17.0
    assert e.iqm == pytest.approx(e.mean)  # 3 values: the 25%-trimmed mean trims none
    four = statistics.across_runs([1.0, 2.0, 3.0, 100.0])
    assert four.iqm == pytest.approx(2.5)  # the middle two, by hand
    assert four.cell(1).endswith("(IQM 2.5)") and "IQM" not in e.cell(1)
    assert statistics.estimate(frame, "return", scenario) == e  # seeded: the same table
    assert e.cell(1) == f"13.0 [{e.low:.1f}, {e.high:.1f}]"


def test_one_run_is_the_mean_and_se_over_vehicle_episodes():
    scenario = load_scenario("4lane")
    frame = toy_runs()
    one = frame[frame["run"] == "r1"].assign(
        crash_rate=0.0, raw_return=0.0, mean_speed=20.0, held_out_abs=0.25)
    e = statistics.estimate(one, "return", scenario)
    assert e.over == statistics.EPISODES and e.n == 3
    assert e.mean == pytest.approx(12.0)
    assert e.se == pytest.approx(np.std([10, 12, 14], ddof=1) / np.sqrt(3))
    assert e.cell(1) == "12.0 ± 1.2"


def test_entropy_is_computed_per_run_then_averaged():
    scenario = load_scenario("4lane")
    frame = toy_runs()
    # r2 all in one lane (0 bits); r0 and r1 uniform (2 bits).
    frame.loc[frame["run"] == "r2", ["steps_lane_1", "steps_lane_2", "steps_lane_3"]] = 0
    e = statistics.estimate(frame, "entropy_bits", scenario)
    assert e.mean == pytest.approx((2 + 2 + 0) / 3)


def est(low: float, high: float) -> Estimate:
    return Estimate((low + high) / 2, low, high, 3, statistics.RUNS)


def test_an_ordering_only_where_the_intervals_separate():
    assert claims.compare(est(5, 6), est(3, 4)) == claims.REPRODUCED
    assert claims.compare(est(3, 4), est(5, 6)) == claims.REFUTED
    assert claims.compare(est(3, 5), est(4, 6)) == claims.INCONCLUSIVE
    one_run = Estimate(5.0, None, None, 1, statistics.RUNS)
    assert claims.compare(one_run, est(1, 2)) == claims.INCONCLUSIVE
    assert claims.against(est(1.92, 1.98), 1.9) == claims.REPRODUCED
    assert claims.against(est(-0.2, -0.1), 0.0, above=False) == claims.REPRODUCED
    assert claims.combine([claims.REPRODUCED, claims.INCONCLUSIVE]) == claims.INCONCLUSIVE
    assert claims.combine([claims.REPRODUCED, claims.REFUTED]) == claims.REFUTED
    assert claims.combine([claims.REPRODUCED] * 2) == claims.REPRODUCED


def test_policy_claims_on_toy_estimates():
    table = {("generalist", "return"): est(33, 35), ("bc", "return"): est(28, 30),
             ("airl", "return"): est(34, 36),  # overlaps GRID: inconclusive
             ("generalist", "length"): est(38, 40), ("bc", "length"): est(30, 33),
             ("airl", "length"): est(39.5, 41),  # overlaps GRID
             ("overtaking", "length"): est(35, 36),  # the drivers: GRID outlives them
             ("generalist", "entropy_bits"): est(1.5, 1.6),  # below 1.9 bits ...
             ("oracle", "entropy_bits"): est(1.2, 1.4),  # ... above the oracle's
             ("finetune/grid", "held_out_abs"): est(0.3, 0.4),
             ("finetune/bc", "held_out_abs"): est(0.1, 0.2),
             ("finetune/airl", "held_out_abs"): est(0.05, 0.1),
             ("finetune/right", "held_out_abs"): est(0.15, 0.25),  # overlaps BC
             ("finetune/wrong", "held_out_abs"): est(0.21, 0.29),
             ("finetune/grid", "return"): est(20, 22), ("finetune/right", "return"): est(25, 30),
             ("finetune/grid", "length"): est(30, 32), ("finetune/bc", "length"): est(20, 22)}
    # BC in paper lane 1 most; AIRL in paper lane 2, its lane 1 wholly below.
    for k, (bc, airl) in enumerate([(0.1, 0.1), (0.5, 0.1), (0.2, 0.7), (0.2, 0.1)]):
        table[("bc", f"occupancy_paper_{k}")] = est(bc - 0.05, bc + 0.05)
        table[("airl", f"occupancy_paper_{k}")] = est(airl - 0.05, airl + 0.05)
    missing = Estimate(None, None, None, 0, statistics.RUNS)

    def get(policy, figure, mode):
        return table.get((policy, figure), missing)

    found = {c.claim: c for c in claims.policy_claims(
        get, ["greedy"], ("overtaking", "rule-based drivers"), lanes=4)}
    verdict = {k: c.verdict for k, c in found.items()}
    R, F, I = claims.REPRODUCED, claims.REFUTED, claims.INCONCLUSIVE  # noqa: E741
    assert verdict == {
        "GRID's return is above BC's": R, "GRID's return is above AIRL's": I,
        "GRID's episodes are longer than BC's": R, "GRID's episodes are longer than AIRL's": I,
        "GRID's episodes are longer than the demonstrators'": R,
        "GRID's lane entropy is near 2 bits": F,
        "GRID's lane entropy is at least the oracle's": R,
        "BC's most-occupied lane is paper lane 1": R,
        "AIRL's most-occupied lane is paper lane 1": F,
        "AIRL's return is below BC's": F,
        "GRID fine-tunes to the held-out lane best": R,
        "GRID's return after fine-tuning is the highest": F,  # below the Right Specialist
        "GRID's episodes after fine-tuning are the longest": R,  # only BC measured
        "GRID and BC, fine-tuned, beat the Right Specialist on the held-out lane": I,
        "The Wrong Specialist is a better prior than BC and AIRL (held-out lane)": R,
        "The Wrong Specialist is a worse prior than GRID (held-out lane)": R,
        "Generalist pretraining beats the Right Specialist": F}
    assert all(c.mode == "greedy" for c in found.values())
    # The paper's figure beside each: the headline as percentages, the lane bias as a share.
    assert found["GRID's return is above BC's"].paper == "34.7 vs 29.8: +16.4%"
    assert found["GRID's return is above AIRL's"].paper == "34.7 vs 28.8: +20.5%"
    assert found["GRID's episodes are longer than BC's"].paper == "37.9 vs 31.7: +19.6%"
    assert found["GRID's episodes are longer than AIRL's"].paper == "37.9 vs 30.4: +24.7%"
    assert found["BC's most-occupied lane is paper lane 1"].paper == "lane 1, 36.1% of the steps"
    assert found["AIRL's most-occupied lane is paper lane 1"].paper == \
        "lane 1, 37.5% of the steps"
    assert "37.9 vs the IPPO experts' 33.0" in found[
        "GRID's episodes are longer than the demonstrators'"].paper
    # The ratio with its interval beside the paper's: 34 / 29 between 33 / 30 and 35 / 28.
    line = found["GRID's return is above BC's"].markdown()
    assert "GRID / BC return: 1.172 (95% interval [1.100, 1.250]" in line
    assert "the paper's 1.164 is inside it" in line
    assert "most occupied: paper lane 2 (0.700)" in found[
        "AIRL's most-occupied lane is paper lane 1"].markdown()
    beats = found["Generalist pretraining beats the Right Specialist"]
    assert "GRID 21.0 (95% interval [20.0, 22.0], 3 runs)" in beats.markdown()
    # Without the demonstrators' rows (drivers recorded with random actions) it is open.
    again = {c.claim: c for c in claims.policy_claims(get, ["sampled"], None)}
    assert again["GRID's episodes are longer than the demonstrators'"].verdict == I


def test_reward_claims_from_three_runs_grid_metrics():
    grid = [{"pearson_speed": s, "collision_gap_matched": g, "collision_gap": -0.5,
             "collision_gap_matched_truth": -0.9, "pearson_specific": 0.9,
             "lane_bias": 0.1, "pooled_lane_bias": b}
            for s, g, b in ((0.8, -0.3, 0.9), (0.7, -0.2, 0.8), (0.9, -0.25, 0.85))]
    speed, collisions, lanes = claims.reward_claims(grid)
    assert speed.verdict == collisions.verdict == lanes.verdict == claims.REPRODUCED
    grid[0]["collision_gap_matched"] = 0.4  # one run's response has the wrong sign
    speed, collisions, _ = claims.reward_claims(grid)
    assert speed.verdict == claims.REPRODUCED and collisions.verdict == claims.INCONCLUSIVE
    for run in grid:  # R_g falls with speed in every run
        run["pearson_speed"] = -run["pearson_speed"]
    assert claims.reward_claims(grid)[0].verdict == claims.REFUTED


def test_gap_decomposition_says_when_the_controls_are_missing():
    scenario = load_scenario("4lane")
    frame = toy_runs().assign(policy="generalist", mode="greedy")
    (line,) = claims.gap_decomposition(frame, scenario, "greedy")
    assert "were not trained" in line
    oracle = frame.assign(policy="oracle", **{"return": frame["return"] + 5})
    lines = claims.gap_decomposition(pd.concat([frame, oracle]), scenario, "greedy")
    assert any(x.startswith("- whole gap (oracle - GRID): 5.0 (95% interval [5.0, 5.0]")
               for x in lines)


def test_speed_matched_collision_response_by_hand():
    # Band 0-2 m/s: crash rows 1.0, 1.0 vs other 3.0 -> -2 (2 crash rows).
    # Band 20-22 m/s: crash row 5.0 vs others 4.0, 6.0 -> 0 (1 crash row).
    # Band 30-32 m/s: no crash rows (left out).
    values = np.array([1.0, 1.0, 3.0, 5.0, 4.0, 6.0, 9.0])
    crashed = np.array([1, 1, 0, 1, 0, 0, 0], bool)
    speed = np.array([0.5, 1.5, 1.0, 21.0, 20.5, 21.9, 31.0])
    assert collision_gap_matched(values, crashed, speed) == pytest.approx((2 * -2 + 0) / 3)
    # The raw gap mixes in speed: crash rows are slower here.
    assert collision_gap(values, crashed) == pytest.approx(7 / 3 - 22 / 4)
    assert collision_gap_matched(values, np.zeros(7, bool), speed) is None
    no_band_with_both = np.array([1, 1, 0, 0, 0, 0, 0], bool)
    assert collision_gap_matched(values, no_band_with_both, speed + np.array(
        [0, 0, 10, 0, 0, 0, 0])) is None


def test_speed_before_is_the_previous_rows_speed_in_the_same_vehicle_episode():
    from sumo_grid.grid.diagnostics import speed_before

    # Two vehicle-episodes, rows out of order; the crash row (SUMO: speed 0 after the
    # crash) is matched at the speed it crashed at, 28 m/s.
    rows = pd.DataFrame({"checkpoint": 0, "seed": [1, 1, 1, 2, 2],
                         "episode": [0, 0, 0, 0, 0], "agent": "agent_0",
                         "t": [1, 0, 2, 0, 1], "speed": [28.0, 25.0, 0.0, 20.0, 21.0]})
    before = speed_before(rows)
    assert before[[0, 2, 4]].tolist() == [25.0, 28.0, 20.0]
    assert np.isnan(before[[1, 3]]).all()


def test_claims_across_simulators_say_where_each_holds_and_show_the_differing_figures():
    def claim(name, verdict, figure):
        return claims.Claim(name, verdict, [f"figure {figure}"], "greedy")

    found = {"sumo": [claim("A", claims.REPRODUCED, 1), claim("B", claims.REFUTED, 2)],
             "highway": [claim("A", claims.REPRODUCED, 3), claim("B", claims.REPRODUCED, 4)]}
    text = "\n".join(claims.side_by_side(found))
    rows = {line.split("|")[1].strip(): line for line in text.splitlines()
            if line.startswith("| A") or line.startswith("| B")}
    assert "reproduced in both" in rows["A"]
    assert "reproduced in highway only" in rows["B"]
    # Only the differing claim's figures are repeated, from both simulators.
    assert "figure 2" in text and "figure 4" in text and "figure 1" not in text
    found["highway"] = found["highway"][:1]  # B not assessed in the twin
    assert "not assessed" in "\n".join(claims.side_by_side(found))
    # Any grouping: here the demonstrator populations of one simulator.
    text = "\n".join(claims.side_by_side({"ippo, sumo": found["sumo"],
                                           "drivers, sumo": found["sumo"]},
                                          across="populations", where="Populations."))
    assert "### Across populations" in text and "| across populations" in text
    assert "reproduced in both" in text


def test_pooled_counts_a_reference_episode_once_across_runs():
    """Two runs on the same evaluation seeds (one seed's SUMO and twin runs) give their
    built-in references the same rows: pooled keeps one copy, that of the run trained in
    the simulator the row was evaluated in, so the references are one run per seed and
    each simulator's trained policies keep theirs to be compared with; the trained
    policies' rows, and references on other seeds, all stay."""
    from types import SimpleNamespace

    from sumo_grid.report.runs import pooled

    def rows(run: str, seed: int, trained_in: str) -> pd.DataFrame:
        return pd.DataFrame({
            "run": run, "seed": seed, "simulator": ["sumo", "highway", "sumo", "highway"],
            "method": ["idle", "idle", "grid", "grid"], "trained_in": ["none", "none",
                                                                        trained_in,
                                                                        trained_in],
            "return": [17.0 + seed, 18.0 + seed, 30.0 + seed, 31.0 + seed]})

    def run(name: str, seed: int, sim: str) -> SimpleNamespace:
        return SimpleNamespace(name=name, simulator=sim, results=rows(name, seed, sim))

    runs = [run("sumo-seed0", 0, "sumo"), run("highway-seed0", 0, "highway"),
            run("sumo-seed1", 1, "sumo")]
    frame = pooled(runs)
    idle = frame[frame["method"] == "idle"]
    kept = {(r.simulator, r.seed): r.run for r in idle.itertuples()}
    assert kept == {("sumo", 0): "sumo-seed0", ("highway", 0): "highway-seed0",
                    ("sumo", 1): "sumo-seed1", ("highway", 1): "sumo-seed1"}
    assert len(frame[frame["method"] == "grid"]) == 6
    # A reference row that differs in any figure is another measurement: kept.
    changed = run("highway-seed0", 0, "highway")
    changed.results.loc[0, "return"] = 99.0
    frame = pooled([runs[0], changed])
    assert 99.0 in set(frame["return"]) and len(frame) == 7
