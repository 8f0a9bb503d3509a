"""Populations drawn from distributions stated in the scenario XML; the shipped 12- and
30-agent scenarios in both simulators; learners per preference group.

The draw is a quota draw (``scenario.population``): every lane (route) gets
``floor(n x share)`` or one more agents. That is the tolerance asserted: ``|count - n x
share| < 1`` for every category, at every n and seed, where independent draws would need a
binomial band (at n = 12, share 1/3: +-2.7 agents for 3 sigma) and could still fail.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch

import sumo_grid
from sumo_grid.conf.schema import IppoConfig
from sumo_grid.envs.common import KinematicsObserver
from sumo_grid.envs.pool import EnvPool, EnvSpec
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl import training
from sumo_grid.scenario import ScenarioError
from sumo_grid.scenario.loader import SCENARIOS_DIR, describe
from sumo_grid.scenario.population import population_csv, preference_key, quota_counts

GOOD = (SCENARIOS_DIR / "4lane.xml").read_text()
ROUTES = (SCENARIOS_DIR / "4lane.rou.xml").read_text()
AGENTS = ('<agent preferred_lane="3"/>\n    <agent preferred_lane="2"/>\n'
          '    <agent preferred_lane="1"/>')


def write(tmp_path: Path, group: str, name: str = "drawn.xml", pop_attrs: str = "") -> Path:
    """4lane with its three agents replaced by ``group`` (held-out lane 0)."""
    assert AGENTS in GOOD
    text = GOOD.replace(AGENTS, group)
    if pop_attrs:
        text = text.replace("<population ", f"<population {pop_attrs} ")
    (tmp_path / "4lane.rou.xml").write_text(ROUTES)
    path = tmp_path / name
    path.write_text(text)
    return path


EXIT = (SCENARIOS_DIR / "exit.xml").read_text()
EXIT_AGENTS = EXIT[EXIT.index("    <agent "): EXIT.index("  </population>")]


def write_exit(tmp_path: Path, group: str, name: str = "drawn_exit.xml") -> Path:
    """exit (branches ``ramp`` and ``mainline``, held-out lane 0) with its agents replaced
    by ``group``: route preferences need a network with a choice of route."""
    (tmp_path / "exit.rou.xml").write_text((SCENARIOS_DIR / "exit.rou.xml").read_text())
    path = tmp_path / name
    path.write_text(EXIT.replace(EXIT_AGENTS, "    " + group + "\n"))
    return path


def lanes_of(path: Path) -> list[int | None]:
    return [a.preferred_lane for a in sumo_grid.load_scenario(path).population.agents]


# --- the draw ---------------------------------------------------------------------------

@pytest.mark.parametrize("seed", range(50))
def test_quota_counts_hold_the_shares_within_one(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 200))
    weights = rng.uniform(0, 1, int(rng.integers(1, 6))) * (rng.uniform(size=1) < 0.9)
    weights[0] += 0.01  # a positive total
    counts = quota_counts(n, weights, np.random.default_rng(seed + 1000))
    assert counts.sum() == n
    assert np.all(np.abs(counts - n * weights / weights.sum()) < 1)


def test_drawn_lanes_are_the_same_for_the_same_seed_and_differ_for_another(tmp_path):
    a = lanes_of(write(tmp_path, '<group count="12" preferred_lane="drawn" seed="5"/>', "a.xml"))
    b = lanes_of(write(tmp_path, '<group count="12" preferred_lane="drawn" seed="5"/>', "b.xml"))
    c = lanes_of(write(tmp_path, '<group count="12" preferred_lane="drawn" seed="6"/>', "c.xml"))
    assert a == b and a != c
    # Uniform over the lanes other than the held-out lane 0: exactly 4 each.
    assert Counter(a) == Counter(c) == {1: 4, 2: 4, 3: 4}


def test_population_seed_and_group_place_seed_unseeded_groups(tmp_path):
    two = '<group count="9" preferred_lane="drawn"/>\n<group count="9" preferred_lane="drawn"/>'
    s1 = lanes_of(write(tmp_path, two, "s1.xml", 'seed="1"'))
    s1_again = lanes_of(write(tmp_path, two, "s1b.xml", 'seed="1"'))
    s2 = lanes_of(write(tmp_path, two, "s2.xml", 'seed="2"'))
    assert s1 == s1_again and s1 != s2
    assert s1[:9] != s1[9:]  # two unseeded groups draw independently


@pytest.mark.parametrize("weights,count", [("0 1 1 2", 12), ("0 3 0 1", 10), ("0 1 2 3", 7),
                                           ("0 0 0 1", 5), ("0 1 1 1", 16)])
def test_lane_weights_are_matched_within_one_agent(tmp_path, weights, count):
    w = np.array([float(x) for x in weights.split()])
    for seed in range(5):
        path = write(tmp_path, f'<group count="{count}" preferred_lane="drawn" '
                     f'lane_weights="{weights}" seed="{seed}"/>', f"w{seed}.xml")
        got = Counter(lanes_of(path))
        for lane in range(4):
            assert abs(got.get(lane, 0) - count * w[lane] / w.sum()) < 1, (seed, got)


def test_route_shares_and_lanes_are_drawn_together(tmp_path):
    path = write_exit(tmp_path, '<group count="20" preferred_lane="drawn" seed="3">'
                      '<route preferred_route="ramp" share="0.25"/></group>')
    scenario = sumo_grid.load_scenario(path)
    agents = scenario.population.agents
    routed = [a for a in agents if a.preferred_route == ("ramp",)]
    assert len(routed) == 5 and all(a.preferred_route == () for a in agents if a not in routed)
    # The route is drawn apart from the lane: the routed agents do not all share one lane.
    assert len({a.preferred_lane for a in routed}) > 1
    keys = {preference_key(a) for a in agents}
    assert "lane_1+route_ramp" in keys or "lane_2+route_ramp" in keys
    # Written down: describe() (run.json) and population.csv carry every resolved agent.
    summary = describe(scenario)
    assert [a["preferred_lane"] for a in summary["agents"]] == [a.preferred_lane for a in agents]
    rows = population_csv(agents).splitlines()
    assert len(rows) == 21 and rows[0].startswith("agent,index,preferred_lane")
    assert rows[1].split(",")[0] == "agent_0"


def test_the_run_writes_the_population_down(tmp_path):
    """``python -m sumo_grid.run`` writes population.csv and run.json beside the stages."""
    from sumo_grid.run import compose, run

    run(compose(["scenario=crowd12", "stages=[rollout]", "budget=tiny", "rollout.duration=2",
                 f"out={tmp_path / 'run'}", "progress=false"]))
    csv_rows = (tmp_path / "run" / "population.csv").read_text().splitlines()
    meta = json.loads((tmp_path / "run" / "run.json").read_text())
    lanes = [a.preferred_lane for a in sumo_grid.load_scenario("crowd12").population.agents]
    assert [int(r.split(",")[2]) for r in csv_rows[1:]] == lanes
    assert [a["preferred_lane"] for a in meta["scenario"]["agents"]] == lanes


BROKEN = {
    "weights_wrong_length": ('<group count="4" preferred_lane="drawn" lane_weights="1 1"/>',
                             "has 2 weights for the route's 4 lanes"),
    "weights_sum_zero": ('<group count="4" preferred_lane="drawn" lane_weights="0 0 0 0"/>',
                         "sum to 0"),
    "weights_negative": ('<group count="4" preferred_lane="drawn" lane_weights="0 -1 1 1"/>',
                         "outside [0, 1e+06]"),
    "weights_nan": ('<group count="4" preferred_lane="drawn" lane_weights="0 NaN 1 1"/>',
                    "outside"),
    "weights_on_held_out": ('<group count="4" preferred_lane="drawn" lane_weights="1 1 1 1"/>',
                            "gives the held-out lane 0 weight"),
    "weights_without_drawn": ('<group count="4" preferred_lane="2" lane_weights="0 1 1 1"/>',
                              "lane_weights without preferred_lane=\"drawn\""),
    "drawn_word_misspelt": ('<group count="4" preferred_lane="random"/>', "preferred_lane"),
    "route_unknown_edge": ('<group count="4" preferred_lane="drawn">'
                           '<route preferred_route="ramp" share="0.5"/></group>',
                           "edge 'ramp' is not in"),
    "route_named_twice": ('<group count="4" preferred_lane="2">'
                          '<route preferred_route="ramp" share="0.3"/>'
                          '<route preferred_route="ramp" share="0.3"/></group>',
                          "name the same route"),
    "route_share_above_one": ('<group count="4" preferred_lane="2">'
                              '<route preferred_route="ramp" share="1.5"/></group>',
                              "outside [0, 1]"),
    "route_shares_sum_above_one": ('<group count="4" preferred_lane="2">'
                                   '<route preferred_route="ramp" share="0.6"/>'
                                   '<route preferred_route="mainline" share="0.6"/></group>',
                                   "route shares sum to 1.2, above 1"),
    "route_not_a_branch": ('<group count="4" preferred_lane="2">'
                           '<route preferred_route="approach" share="0.5"/></group>',
                           "is not a branch of the split"),
    "route_and_preferred_route": ('<group count="4" preferred_route="ramp">'
                                  '<route preferred_route="ramp" share="0.5"/></group>',
                                  "both preferred_route= and <route> shares"),
    "count_beyond_limits": ('<group count="1001" preferred_lane="drawn"/>', "outside [1, 1000]"),
    "seed_beyond_limits": ('<group count="4" preferred_lane="drawn" seed="99999999999"/>',
                           "seed="),
    "too_many_for_the_spawn_range": ('<group count="40" preferred_lane="drawn"/>',
                                     "widen the spawn range"),
}


@pytest.mark.parametrize("name", sorted(BROKEN))
def test_bad_distributions_are_answered_with_file_and_line(tmp_path, name):
    group, message = BROKEN[name]
    # Route choices need a network with a split (exit); the rest is checked on 4lane.
    path = (write_exit if "route" in name and name != "route_unknown_edge" else write)(
        tmp_path, group)
    with pytest.raises(ScenarioError) as err:
        sumo_grid.load_scenario(path)
    assert message in str(err.value)
    assert str(err.value).startswith(f"{path}:")
    assert err.value.line is not None


# --- the shipped crowds ----------------------------------------------------------------

@pytest.mark.parametrize("name,n,counts", [("crowd12", 12, {1: 4, 2: 4, 3: 4}),
                                           ("crowd30", 30, {1: 6, 2: 6, 3: 6, 4: 12})])
def test_shipped_crowds_load_with_the_stated_shares(name, n, counts):
    scenario = sumo_grid.load_scenario(name)
    assert len(scenario.agent_names) == n
    assert Counter(a.preferred_lane for a in scenario.population.agents) == counts
    assert scenario.held_out_lane == 0 and scenario.network.straight


@pytest.mark.parametrize("simulator", ["sumo", "highway"])
@pytest.mark.parametrize("name", ["crowd12", "crowd30"])
def test_shipped_crowds_place_every_agent_in_both_simulators(name, simulator):
    env = sumo_grid.parallel_env(name, simulator=simulator, seed=0)
    scenario = env.scenario
    pop = scenario.population
    try:
        for seed in range(4):
            obs, _ = env.reset(seed=seed)
            assert sorted(obs) == sorted(env.possible_agents) == sorted(env.agents)
            xs: dict[int, list[float]] = {}
            for agent in env.possible_agents:
                state = env.vehicle_state(agent)
                assert state.status == "alive", (seed, agent)
                assert 0 <= state.lane < scenario.lanes
                assert obs[agent][0, 0] == 1.0  # the ego row is present
                xs.setdefault(state.lane, []).append(float(state.ego[0]))
            # Inside the spawn range (centre = front - length/2), and apart in each lane.
            every = np.concatenate([np.asarray(v) for v in xs.values()])
            assert every.min() >= pop.spawn_min - pop.vtype.length - 1
            assert every.max() <= pop.spawn_max + 1
            for lane_xs in xs.values():
                gaps = np.diff(np.sort(lane_xs))
                assert np.all(gaps >= pop.spacing), (seed, gaps.min())
            env.step(dict.fromkeys(env.agents, 1))  # IDLE: the crowd drives
    finally:
        env.close()


# --- learners per preference group -----------------------------------------------------

def test_by_preference_keys_on_lane_and_route(tmp_path):
    path = write_exit(tmp_path, '<group count="12" preferred_lane="drawn" seed="3">'
                      '<route preferred_route="ramp" share="0.5"/></group>')
    scenario = sumo_grid.load_scenario(path)
    mapping = LearnerMap.from_config("group", scenario)
    for a in scenario.population.agents:
        learner = mapping[a.name]
        assert learner == preference_key(a)
        assert learner.startswith(f"lane_{a.preferred_lane}")
        assert learner.endswith("+route_ramp") == bool(a.preferred_route)
    assert len(mapping.learners) == 6  # 3 lanes x (route or not)


def _flat(policy) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in policy.module.parameters()])


def test_group_learners_share_parameters_within_a_group_only(tmp_path):
    """Through the one training loop (rl/training.py, stacked forward passes): after an
    update, agents of one group act with identical weights, groups differ, and every
    learner moved."""
    path = write(tmp_path, '<group count="6" preferred_lane="drawn" lane_weights="0 1 1 0" '
                 'seed="1"/>', pop_attrs="")
    cfg = IppoConfig(updates=1, n_steps=16, n_envs=1, batch_size=16, n_epochs=1,
                     checkpoints=[0, 1], learners="group")
    with EnvPool(EnvSpec(str(path), "sumo", {"duration": 5}), 1) as pool:
        out = training.train(cfg, pool, tmp_path / "train", seed=0, key="k", progress=False)
        scenario = pool.scenario
    assert out["learners"] == {a.name: f"lane_{a.preferred_lane}"
                               for a in scenario.population.agents}
    before = training.checkpoint_policies(tmp_path / "train", 0)
    after = training.checkpoint_policies(tmp_path / "train", 1)
    by_lane: dict[int, list[str]] = {}
    for a in scenario.population.agents:
        by_lane.setdefault(a.preferred_lane, []).append(a.name)
    assert sorted(by_lane) == [1, 2] and all(len(v) == 3 for v in by_lane.values())
    for names in by_lane.values():
        first = _flat(after[names[0]])
        for other in names[1:]:
            assert torch.equal(first, _flat(after[other]))
        assert not torch.equal(first, _flat(before[names[0]]))  # the update changed it
    one, two = (_flat(after[v[0]]) for v in by_lane.values())
    assert not torch.allclose(one, two)
    # The final policy folders are one per group, not per agent.
    assert sorted(p.name for p in (tmp_path / "train" / "policies").iterdir()) == \
        ["lane_1", "lane_2"]


# --- the batched observation -------------------------------------------------------------

def _one_at_a_time(sc, ego: np.ndarray, others: np.ndarray) -> np.ndarray:
    """The per-agent Kinematics observation as it was written before batching, from the
    scenario alone (the reference the batched pass must reproduce bit for bit)."""
    o = sc.observation
    ranges = sc.feature_ranges()
    lo = np.array([ranges[f][0] for f in ("x", "y", "vx", "vy")])
    hi = np.array([ranges[f][1] for f in ("x", "y", "vx", "vy")])
    scale, shift = 2.0 / (hi - lo), -1.0 - 2.0 * lo / (hi - lo)
    out = np.zeros((o.vehicles, 5))
    out[0, 0] = 1.0
    out[0, 1:] = ego
    present = 1
    if o.vehicles > 1 and len(others):
        rel = others - ego
        dx = rel[:, 0]
        keep = dx * dx + rel[:, 1] * rel[:, 1] < o.perception**2
        if not o.see_behind:
            keep &= dx > -2.0 * sc.population.vtype.length
        rel = rel[keep]
        if len(rel):
            order = np.argsort(np.abs(rel[:, 0]), kind="stable")[: o.vehicles - 1]
            present += len(order)
            out[1:present, 0] = 1.0
            out[1:present, 1:] = rel[order]
    if o.normalize:
        body = out[:present, 1:]
        body *= scale
        body += shift
        if o.clip:
            np.minimum(body, 1.0, out=body)
            np.maximum(body, -1.0, out=body)
    columns = ["presence", "x", "y", "vx", "vy"]
    return out[:, [columns.index(f) for f in o.features]].astype(np.float32)


@pytest.mark.parametrize("see_behind", [False, True])
@pytest.mark.parametrize("clip", [False, True])
@pytest.mark.parametrize("count,features", [(1, "presence x y vx vy"), (5, "presence x y vx vy"),
                                            (3, "presence x vx"), (9, "x y")])
def test_batched_observations_are_bit_identical_to_one_at_a_time(scenario, see_behind, clip,
                                                                  count, features):
    sc = scenario.with_overrides(see_behind=see_behind, clip=clip, vehicles=count,
                                 features=tuple(features.split()))
    observer = KinematicsObserver(sc)
    rng = np.random.default_rng(count)
    for trial in range(30):
        n = int(rng.integers(1, 12))
        egos = rng.uniform(-300, 300, (n, 4))
        others = []
        for i in range(n):
            o = egos[i] + rng.uniform(-260, 260, (int(rng.integers(0, 12)), 4))
            if len(o) > 2 and trial % 3 == 0:  # equal |dx| ahead and behind: a tie to keep
                o[1, 0] = o[0, 0]
                o[2, 0] = 2 * egos[i, 0] - o[0, 0]
            others.append(o)
        batch = observer.observe_many(egos, others)
        assert batch.shape == (n, count, len(sc.observation.features))
        for i in range(n):
            assert batch[i].tobytes() == _one_at_a_time(sc, egos[i], others[i]).tobytes()


# --- GRID embeddings by preference ---------------------------------------------------------

def test_embedding_spread_measures_groups_of_known_embeddings():
    import pandas as pd

    from sumo_grid.grid import GridConfig
    from sumo_grid.grid.dataset import GridDataset
    from sumo_grid.grid.model import GridModel
    from sumo_grid.grid.spread import embedding_spread

    names = ("agent_0", "agent_1", "agent_2", "agent_3", "agent_4")
    lanes = (1, 2, 1, 2, 3)
    p = np.arange(5).repeat(2)
    data = GridDataset.from_arrays(p, np.zeros((10, 3), np.float32), None,
                                   np.zeros(10, np.float32), n_agents=5)
    rows = pd.DataFrame({"agent": [names[k] for k in p], "preferred_lane": [lanes[k] for k in p]})
    data = dataclasses.replace(data, rows=rows, agents=names)
    model = GridModel(GridConfig(embedding_dim=1), state_dim=3, n_agents=5)
    with torch.no_grad():
        model.embeddings.copy_(torch.tensor([[0.0], [1.0], [0.1], [1.2], [3.0]]))
    out = embedding_spread(model, data)
    assert out["groups"] == {"lane_1": ["agent_0", "agent_2"], "lane_2": ["agent_1", "agent_3"],
                             "lane_3": ["agent_4"]}
    assert out["within"] == pytest.approx((0.1 + 0.2) / 2)
    assert out["between"] == pytest.approx((1.05 + 2.95 + 1.9) / 3)  # centroids 0.05, 1.1, 3
    assert out["ratio"] == pytest.approx(out["between"] / out["within"])
    assert out["nearest_own"] == 1.0
    # 5 agents in groups of 2, 2, 1: 30 labellings, 2 of which (this one and the two
    # pairs swapped) give the largest ratio: p about 1/15.
    assert out["p_value"] == pytest.approx(1 / 15, abs=0.02)
    assert out["null_ratio"] < out["ratio"]
    with torch.no_grad():  # shuffled: agent_0 sits with lane 2's agents
        model.embeddings.copy_(torch.tensor([[1.1], [1.0], [0.1], [1.2], [3.0]]))
    assert embedding_spread(model, data)["nearest_own"] < 1.0


def test_evaluation_finds_each_agents_group_policy(tmp_path):
    """With group learners the experts' folders are the learners'; the evaluation's
    catalogue maps every agent to its group's folder through learners.json."""
    from gymnasium import spaces

    from sumo_grid.conf.schema import IppoConfig
    from sumo_grid.policies.folder import save_policy
    from sumo_grid.rl.learners import build_learner
    from sumo_grid.rollout.catalogue import discover

    mapping = LearnerMap((("agent_0", "lane_1"), ("agent_1", "lane_2"), ("agent_2", "lane_1")))
    ippo = tmp_path / "ippo"
    # Real policy folders: the catalogue checks what it lists (a stub folder is an error).
    policy = build_learner(IppoConfig(net_arch=[8]), spaces.Box(-1, 1, (5, 5), np.float32),
                           spaces.Discrete(5), 0).policy
    for learner in mapping.learners:
        save_policy(ippo / "policies" / learner, policy,
                    scenario=sumo_grid.load_scenario("4lane"), trained_in="sumo",
                    trainer="ippo")
    (ippo / "learners.json").write_text(mapping.to_json())
    found, skipped = discover(tmp_path, mapping.agents, "sumo", [])
    experts = {e.agent: e.path.name for e in found if e.kind == "expert"}
    assert experts == {"agent_0": "lane_1", "agent_1": "lane_2", "agent_2": "lane_1"}
    assert not any("ippo experts" in s for s in skipped)
