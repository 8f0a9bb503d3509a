"""The expert-bounds table reads the run's IPPO team the way every stage does: through
``learners.json``, so group learners (``ippo.learners=group``) are found."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from sumo_grid.analysis.expert_bounds import teams
from sumo_grid.conf.schema import IppoConfig
from sumo_grid.policies.folder import save_policy
from sumo_grid.policies.team import LearnerMap
from sumo_grid.rl.learners import build_learner


def test_group_learners_are_found_through_learners_json(tmp_path, scenario):
    policy = build_learner(IppoConfig(net_arch=[8]), spaces.Box(-1, 1, (5, 5), np.float32),
                           spaces.Discrete(5), 0).policy
    agents = [a.name for a in scenario.population.agents]
    mapping = LearnerMap.shared(agents, "everyone")  # no folder is named after an agent
    (tmp_path / "ippo").mkdir()
    (tmp_path / "ippo" / "learners.json").write_text(mapping.to_json())
    save_policy(tmp_path / "ippo" / "policies" / "everyone", policy, scenario=scenario,
                trained_in="sumo", trainer="test")
    team = teams(scenario, tmp_path)[f"IPPO ({tmp_path})"]
    assert sorted(team) == sorted(agents)
    assert len({id(p) for p in team.values()}) == 1  # one learner, one policy object
