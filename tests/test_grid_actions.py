"""A second known split, with discrete actions: the (s, a) path and the one-hot encoding.

Three agents share every (state, action) pair. Everyone pays 1 for action 0 (general);
action 2 is worth +1 to agent 0, 0 to agent 1 and -1 to agent 2 (specific); a shared
sin(pi s_0) term makes the general reward depend on the state as well.

Thresholds from seeds 0-4 at this setting (measured worst): action-0 penalty in R_g
off by 0.021, bonus leaking into R_g 0.014, correlation with sin(pi s_0) 0.975,
specific bonuses off by 0.11.
"""

import numpy as np
import torch

from sumo_grid.grid import GridDataset, fit, load_preset

BONUS = np.array([1.0, 0.0, -1.0])
N_ACTIONS = 3
SETTING = [
    "general.hidden=64",
    "general.depth=2",
    "embedding_net.hidden=32",
    "specific.hidden=16",
    "epochs=60",
    "progress=false",
    "threads=1",
]


def _general(s: np.ndarray, a: np.ndarray) -> np.ndarray:
    return np.sin(np.pi * s[:, 0]) - (a == 0)


def _data(seed: int) -> GridDataset:
    s = np.random.default_rng(seed).uniform(-1, 1, (200, 2)).astype(np.float32)
    a = np.tile(np.repeat(np.arange(N_ACTIONS), len(s)), 3)
    s_all = np.tile(np.tile(s, (N_ACTIONS, 1)), (3, 1))
    p = np.repeat(np.arange(3), N_ACTIONS * len(s))
    r = _general(s_all, a) + BONUS[p] * (a == 2)
    return GridDataset.from_arrays(p, s_all, a, r, n_agents=3, n_actions=N_ACTIONS)


def test_discrete_action_split_is_recovered():
    model = fit(_data(0), load_preset("synthetic_recommended", SETTING)).model
    s = torch.from_numpy(np.random.default_rng(9).uniform(-1, 1, (300, 2)).astype(np.float32))
    with torch.no_grad():
        g = {a: model.general_reward(s, torch.full((300,), a)) for a in range(N_ACTIONS)}
        sp = {a: model.specific_reward_all_agents(s, torch.full((300,), a)) for a in range(3)}
        g = {a: model.to_reward_units(v, v)[0].numpy() for a, v in g.items()}
        sp = {a: (v * model.target_std).numpy() for a, v in sp.items()}
    # General: the action-0 penalty and nothing of the bonus.
    assert abs(float(np.mean(g[0] - g[1])) + 1.0) < 0.1
    assert abs(float(np.mean(g[2] - g[1]))) < 0.1
    # General follows the shared state term (up to a constant).
    truth = np.sin(np.pi * s[:, 0].numpy())
    assert np.corrcoef(g[1], truth)[0, 1] > 0.95
    # Specific: each agent's own bonus on action 2, relative to action 1.
    bonus = np.mean(sp[2] - sp[1], axis=0)
    assert np.allclose(bonus, BONUS, atol=0.2), bonus
