"""The report's Sensitivity check on hand-made evaluation rows (no simulator: its rules
are arithmetic on the figures): a study that passes says so, one that fails says so
plainly, naming the line."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd

from sumo_grid.report import sensitivity, statistics
from sumo_grid.report.statistics import Estimate
from sumo_grid.scenario import load_scenario

SCENARIO = load_scenario("4lane_paper")
PREFERRED = {a.name: a.preferred_lane for a in SCENARIO.population.agents}


def rows(method: str, mean: float, *, policy: str | None = None, trained_in: str = "none",
         own_lane: float = 0.25, crash: float = 0.0, n: int = 8) -> pd.DataFrame:
    """``n`` vehicle-episodes per agent of one method, returns spread ±1 around ``mean``,
    ``own_lane`` of each 40-step episode in the agent's preferred lane, a ``crash`` share
    of the episodes crashed."""
    out = []
    for agent, lane in PREFERRED.items():
        for i in range(n):
            steps = {f"steps_lane_{k}": 0 for k in range(4)}
            own = round(40 * own_lane)
            steps[f"steps_lane_{lane}"] = own
            steps[f"steps_lane_{(lane + 1) % 4}"] = 40 - own
            out.append({"run": "r0", "method": method, "policy": policy or method,
                        "trained_in": trained_in, "simulator": "sumo", "mode": "greedy",
                        "n_vehicles": 3, "vehicle": agent, "seed": i, "length": 40,
                        "return": mean + np.linspace(-1, 1, n)[i], "crashed": i < crash * n,
                        **steps})
    return pd.DataFrame(out)


def study(crawler: float = 13.0, idle: float = 18.0, oracle: float | None = 30.0,
          ippo_own: float = 0.9) -> pd.DataFrame:
    parts = [rows("random", 11.0), rows("idle", idle), rows("crawler", crawler),
             rows("careful", 22.0), rows("overtaking", 31.0),
             *[rows("ippo", 26.0, policy=f"ippo/{a}", trained_in="sumo", own_lane=ippo_own,
                    crash=0.125)[lambda f, a=a: f["vehicle"] == a] for a in PREFERRED]]
    if oracle is not None:
        parts.append(rows("oracle", oracle, trained_in="sumo"))
    return pd.concat(parts, ignore_index=True)


def run(tmp_path, demonstrators: str = "ippo") -> SimpleNamespace:
    return SimpleNamespace(simulator="sumo", dir=tmp_path,
                           info={"config": {"record": {"demonstrators": demonstrators,
                                                       "epsilons": [1.0, 0.0]}}})


def test_a_benchmark_that_separates_drivers_passes(tmp_path):
    checks = sensitivity.simulator_checks(study(), SCENARIO, [run(tmp_path)])
    assert [c.result for c in checks] == [sensitivity.PASS] * 6, [c.markdown() for c in checks]
    # 13 / 31, between the bounds of both bootstrap intervals (12.7 / 31.2, 13.2 / 30.7).
    assert checks[3].figures.startswith("0.42 [0.41, 0.43]")
    assert "agent_0 0.90 / 0.12" in checks[4].figures
    text = "\n".join(sensitivity.section([run(tmp_path)], {"sumo": study()}, SCENARIO))
    assert text.startswith("## Sensitivity")
    assert "passes the Sensitivity check in every simulator" in text
    assert "### sumo: PASS" in text


def test_a_crawler_that_ties_the_overtaker_fails_the_study_and_says_so(tmp_path):
    # 4lane v3's failure: crawling scores like the best driver, the oracle learnt to crawl.
    data = study(crawler=31.0, oracle=26.0)
    checks = {c.name: c for c in sensitivity.simulator_checks(data, SCENARIO, [run(tmp_path)])}
    crawl = checks["crawler's return at most 0.75 of the overtaker's"]
    assert crawl.result == sensitivity.FAIL and crawl.figures.startswith("1.00")
    assert checks["oracle's greedy return at least 0.9 of the overtaker's"].result == \
        sensitivity.FAIL  # 26 / 31 = 0.84
    demo = checks["the demonstrators (IPPO experts) are experts"]
    assert demo.result == sensitivity.FAIL and "above the crawler" in demo.figures
    text = "\n".join(sensitivity.section([run(tmp_path)], {"sumo": data}, SCENARIO))
    assert "**This study fails the Sensitivity check** in sumo" in text
    assert "not about the methods" in text and "### sumo: FAIL" in text


def test_each_line_fails_on_its_own(tmp_path):
    # IDLE as good as the overtaker: the ladder does not separate them.
    checks = sensitivity.simulator_checks(study(idle=30.5), SCENARIO, [run(tmp_path)])
    assert checks[1].name.startswith("idle < overtaker") and checks[1].result == sensitivity.FAIL
    assert checks[0].result == sensitivity.PASS
    # Demonstrators out of their lane two thirds of the time.
    checks = sensitivity.simulator_checks(study(ippo_own=0.65), SCENARIO, [run(tmp_path)])
    assert checks[4].result == sensitivity.FAIL and "own lane" in checks[4].figures.split(
        "fails on")[1]
    # No oracle trained: the line is not measured and the study incomplete, not passed.
    text = "\n".join(sensitivity.section([run(tmp_path)], {"sumo": study(oracle=None)},
                                         SCENARIO))
    assert "**NOT MEASURED**: oracle's greedy return" in text
    assert "Sensitivity check is incomplete" in text


def test_the_drivers_are_read_from_the_overtakers_rows(tmp_path):
    data = study()
    data = data[data["method"] != "ippo"]
    drivers = run(tmp_path, "drivers")
    checks = sensitivity.simulator_checks(data, SCENARIO, [drivers])
    demo = checks[4]
    assert demo.name == ("the demonstrators (rule-based drivers (the overtaker per agent)) "
                         "are experts")
    # The overtaker's toy rows hold their lane a quarter of the time: not experts.
    assert demo.result == sensitivity.FAIL and "agent_0 0.25 / 0.00" in demo.figures
    mixed = SimpleNamespace(**{**vars(drivers), "info": {"config": {"record": {
        "demonstrators": "drivers", "epsilons": [1.0, 0.1]}}}})
    assert sensitivity.simulator_checks(data, SCENARIO, [mixed])[4].result == \
        sensitivity.UNMEASURED


def test_ratio_across_runs_and_within_one():
    a, b = Estimate(10.0, 9.0, 11.0, 20, statistics.EPISODES), \
        Estimate(20.0, 18.0, 22.0, 20, statistics.EPISODES)
    r = statistics.ratio(a, b)
    assert (r.mean, r.low, r.high) == (0.5, 9 / 22, 11 / 18)
    runs = statistics.ratio(a, b, (np.array([10.0, 12.0, 8.0]), np.array([20.0, 20.0, 20.0])))
    assert runs.over == statistics.RUNS and runs.mean == 0.5 and 0.4 <= runs.low < runs.high
    assert statistics.ratio(a, Estimate(None, None, None, 0, statistics.RUNS)).mean is None
