"""The reported figures against rows computed by hand: normalised return, pooled lane
occupancy, entropy in bits, held-out-lane absolute occupancy, standard error, intervals;
and the built-in policies' sampling rule."""

from __future__ import annotations

import numpy as np
import pytest

from sumo_grid.policies import RandomPolicy, sample_actions
from sumo_grid.rollout import metrics


def step(agent, p, seed, t, lane, hs, crashed=False, speed=25.0, headway=0.0):
    """One row under the paper's coefficients (4lane_paper: speed 1, collision -0.5, lane
    0.1, headway 0); ``headway`` is the component, recorded but not weighted there."""
    return {"seed": seed, "episode": seed, "t": t, "agent": agent, "p": p,
            "obs": np.zeros(25, np.float32), "action": 1,
            "reward": hs * 1.0 - 0.5 * crashed + 0.1 * (lane == 3 - p),
            "general_reward": hs * 1.0 - 0.5 * crashed,
            "specific_reward": 0.1 * (lane == 3 - p),
            "rc_high_speed": hs, "rc_collision": float(crashed),
            "rc_lane_preference": float(lane == 3 - p), "rc_route_preference": 0.0,
            "rc_headway": headway,
            "lane": lane, "preferred_lane": 3 - p, "speed": speed, "crashed": crashed,
            "terminated": crashed, "truncated": False}


@pytest.fixture(scope="module")
def paper():
    """4lane with the paper's reward."""
    import sumo_grid

    return sumo_grid.load_scenario("4lane_paper")


@pytest.fixture
def ten_steps(paper):
    """4lane_paper with 10 s episodes (max 10 steps); held-out lane: SUMO lane 0."""
    return paper.with_overrides(duration=10)


def hand_rows():
    # Vehicle A (agent_0): lanes 3,3,2,2; full, half, no speed bonus, then a crash.
    a = [step("agent_0", 0, 1, t, lane, hs, crashed=t == 3, speed=s) for t, (lane, hs, s) in
         enumerate([(3, 1.0, 30.0), (3, 0.5, 25.0), (2, 0.0, 20.0), (2, 0.0, 0.0)])]
    # Vehicle B (agent_1): two steps in the held-out lane 0, no crash.
    b = [step("agent_1", 1, 2, t, 0, hs, speed=s) for t, (hs, s) in
         enumerate([(1.0, 30.0), (0.25, 22.5)])]
    return a + b


def test_vehicle_episode_figures(ten_steps):
    ep = metrics.vehicle_episodes(hand_rows(), ten_steps).set_index("agent")
    # Per step (g + 0.5) / 1.5 with g = high_speed - 0.5 * collision: 1, 2/3, 1/3, 0.
    assert ep.loc["agent_0", "return"] == pytest.approx(2.0)
    assert ep.loc["agent_1", "return"] == pytest.approx(1.5)
    assert ep.loc["agent_0", "raw_return"] == pytest.approx(1.0 + 0.5 - 0.5 + 0.2)
    assert ep.loc["agent_0", "length"] == 4 and ep.loc["agent_1", "length"] == 2
    assert ep.loc["agent_0", "crashed"] == 1.0 and ep.loc["agent_1", "crashed"] == 0.0
    assert ep.loc["agent_0", "mean_speed"] == pytest.approx(25.0)  # crash step left out
    assert ep.loc["agent_1", "mean_speed"] == pytest.approx(26.25)
    assert ep.loc["agent_1", "held_out_abs"] == pytest.approx(2 / 10)  # / max steps
    assert ep.loc["agent_0", "held_out_abs"] == 0.0
    assert [ep.loc["agent_0", f"steps_lane_{k}"] for k in range(4)] == [0, 0, 2, 2]


def test_summary_pools_occupancy_per_step(ten_steps):
    ep = metrics.vehicle_episodes(hand_rows(), ten_steps)
    s = metrics.summarise(ep, ten_steps)
    # Pooled per step: lanes 0, 2, 3 hold 2 of the 6 steps each (per-episode shares
    # averaged would give 0.5 / 0.25 / 0.25 instead).
    assert s["lane_occupancy_sumo"] == pytest.approx([1 / 3, 0.0, 1 / 3, 1 / 3])
    assert s["lane_occupancy_paper"] == pytest.approx([1 / 3, 1 / 3, 0.0, 1 / 3])
    assert s["entropy_bits"]["mean"] == pytest.approx(np.log2(3))
    assert s["return"]["mean"] == pytest.approx(1.75)
    assert s["return"]["se"] == pytest.approx(0.25)  # std([2, 1.5], ddof=1) / sqrt(2)
    assert s["held_out_abs"]["mean"] == pytest.approx(0.1)
    assert s["held_out_abs"]["se"] == pytest.approx(0.1)
    assert s["crash_rate"]["mean"] == 0.5 and s["length"]["mean"] == 3.0
    low, high = s["return"]["ci95"]
    assert 1.5 <= low <= 1.75 <= high <= 2.0


def test_perfect_episode_returns_its_length_and_coefficients_matter(paper):
    forty = paper.with_overrides(duration=40)
    rows = [step("agent_0", 0, 0, t, 3, 1.0, speed=30.0) for t in range(40)]
    assert metrics.vehicle_episodes(rows, forty)["return"].iloc[0] == pytest.approx(40.0)
    # Other coefficients: mapped from [collision, high_speed] = [-1, 2] onto [0, 1].
    other = paper.with_overrides(reward_collision=-1.0, reward_high_speed=2.0)
    rows = [step("agent_0", 0, 0, 0, 3, 0.5), step("agent_0", 0, 0, 1, 3, 0.0, crashed=True)]
    assert metrics.normalised_general(metrics.as_frame(rows), other) == pytest.approx(
        [2 / 3, 0.0])


def test_normalised_general_weighs_the_headway_component(scenario, paper):
    """4lane's general reward is high_speed - 7 collision - 3 headway, spanning [-7, 1]."""
    rows = metrics.as_frame([step("agent_0", 0, 0, 0, 3, 1.0, headway=0.5),
                             step("agent_0", 0, 0, 1, 3, 0.5, headway=1.0),
                             step("agent_0", 0, 0, 2, 3, 0.0, crashed=True)])
    assert metrics.normalised_general(rows, scenario) == pytest.approx(
        [(1 - 1.5 + 7) / 8, (0.5 - 3 + 7) / 8, 0.0])
    # The paper's reward records the component but does not pay it.
    assert metrics.normalised_general(rows, paper) == pytest.approx([1.0, 2 / 3, 0.0])


def test_entropy_and_standard_error():
    assert metrics.entropy_bits(np.full(4, 0.25)) == pytest.approx(2.0)
    assert metrics.entropy_bits(np.array([1.0, 0, 0, 0])) == 0.0
    assert metrics.entropy_bits(np.array([0.5, 0.5, 0, 0])) == pytest.approx(1.0)
    assert metrics.standard_error(np.array([1.0, 2.0, 3.0])) == pytest.approx(1 / np.sqrt(3))
    assert np.isnan(metrics.standard_error(np.array([1.0])))
    low, high = metrics.bootstrap_interval(np.arange(50.0))
    assert 17 < low < 24.5 < high < 32


def test_sampling_draws_once_per_row_by_inverse_cdf():
    probs = np.array([[0.1, 0.2, 0.7, 0.0, 0.0]] * 3)
    gens = [np.random.default_rng(s) for s in range(3)]
    draws = [np.random.default_rng(s).random() for s in range(3)]
    got = sample_actions(probs, deterministic=False, rng=gens)
    want = [0 if u < 0.1 else 1 if u < 0.3 else 2 for u in draws]
    assert got.tolist() == want
    # Each generator advanced by exactly one draw.
    assert [g.random() for g in gens] == [np.random.default_rng(s).random(2)[1]
                                          for s in range(3)]
    assert sample_actions(probs, deterministic=True, rng=None).tolist() == [2, 2, 2]
    actions = RandomPolicy().act(np.zeros((5000, 5, 5)), rng=np.random.default_rng(0))
    counts = np.bincount(actions, minlength=5)
    assert counts.min() > 900 and counts.max() < 1100


def test_a_figure_named_in_figures_is_summarised_and_estimated(ten_steps, monkeypatch):
    """The metric recipe: a column of ``vehicle_episodes`` named in ``FIGURES`` gets its
    mean, s.e. and interval in ``summarise`` and its estimate in ``report.statistics``.
    The toy figure is ``general_raw_return``, a column that is not in ``FIGURES``."""
    from sumo_grid.report import statistics

    episodes = metrics.vehicle_episodes(hand_rows(), ten_steps)
    assert "general_raw_return" not in metrics.summarise(episodes, ten_steps)
    monkeypatch.setattr(metrics, "FIGURES", (*metrics.FIGURES, "general_raw_return"))
    figure = metrics.summarise(episodes, ten_steps)["general_raw_return"]
    expected = episodes["general_raw_return"].mean()
    assert figure["mean"] == pytest.approx(expected) and figure["se"] is not None
    assert statistics.estimate(episodes, "general_raw_return", ten_steps).mean == \
        pytest.approx(expected)
