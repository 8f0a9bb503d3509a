"""AIRL's discriminator on a toy problem; transitions from recorded rows; saved reward."""

import numpy as np
import pandas as pd
import torch

from sumo_grid.rl.airl import (
    Airl,
    AirlDiscriminator,
    Transitions,
    load_reward,
    save_reward,
    transitions_from_rows,
)


def expert_action(obs: np.ndarray) -> np.ndarray:
    return np.digitize(obs[:, 0, 2], [-0.6, -0.2, 0.2, 0.6])


def sample(rng, n, expert: bool) -> Transitions:
    obs = rng.uniform(-1, 1, size=(n, 5, 5)).astype(np.float32)
    actions = expert_action(obs) if expert else rng.integers(5, size=n)
    next_obs = rng.uniform(-1, 1, size=(n, 5, 5)).astype(np.float32)
    return Transitions(obs, actions, next_obs, rng.random(n) < 0.05)


def fit_toy_discriminator(seed: int):
    """AIRL's discriminator fitted on the toy problem from ``seed``: (airl, held-out expert
    rows, held-out random rows)."""
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    expert, random = sample(rng, 4000, True), sample(rng, 4000, False)
    uniform = np.full(4000, np.log(0.2))  # a uniformly random generator policy
    airl = Airl(AirlDiscriminator((5, 5), 5, gamma=0.95, hidden=[64, 64]),
                learning_rate=1e-3, batch_size=256, seed=seed)
    stats = airl.update(expert, uniform, random, uniform, steps=1500)
    assert np.isfinite(stats["airl/disc_loss"])
    return airl, sample(rng, 1000, True), sample(rng, 1000, False)


def test_discriminator_separates_expert_from_random_and_ranks_the_expert_action(
        one_torch_thread):
    # One fit's accuracy is a draw near the bar: seeds 0-5 gave 0.899-0.928 on one machine
    # and 0.902-0.922 on another (float differences between CPUs), so the bar holds for the
    # mean of three seeded fits rather than for one. Each fit is seeded, so the test sees
    # the same networks whatever the session ran before.
    accuracies, ranks = [], []
    for seed in (0, 1, 2):
        airl, test_e, test_r = fit_toy_discriminator(seed)
        logp = np.full(1000, np.log(0.2))
        # Random rows that happen to take the expert's action are indistinguishable: judge
        # only those that do not.
        off = test_r.actions != expert_action(test_r.obs)
        accuracies.append(0.5 * ((airl.reward(test_e, logp) > 0).mean()
                                 + (airl.reward(test_r, logp)[off] < 0).mean()))
        obs = test_e.obs
        g = np.stack([airl.learnt_reward(obs, np.full(len(obs), a)) for a in range(5)],
                     axis=1)
        ranks.append((g.argmax(axis=1) == expert_action(obs)).mean())
    assert np.mean(accuracies) >= 0.9, accuracies
    assert np.mean(ranks) >= 0.9, ranks


def test_terminal_transitions_have_no_next_potential():
    disc = AirlDiscriminator((5, 5), 5, gamma=0.9, hidden=[8])
    rng = np.random.default_rng(1)
    t = sample(rng, 10, True)
    ended = Transitions(t.obs, t.actions, t.next_obs, np.ones(10, bool))
    other_next = Transitions(t.obs, t.actions, -t.next_obs, np.ones(10, bool))
    airl = Airl(disc)
    zero = np.zeros(10)
    np.testing.assert_array_equal(airl.reward(ended, zero), airl.reward(other_next, zero))
    with torch.no_grad():
        s = torch.as_tensor(t.obs)
        expected = (disc.reward_g(s, torch.as_tensor(t.actions))
                    - disc.h(torch.flatten(s, 1)).squeeze(1)).numpy()
    np.testing.assert_allclose(airl.reward(ended, zero), expected, rtol=1e-5, atol=1e-6)


def test_transitions_from_rows_links_each_agents_next_observation():
    rows = []
    for episode in range(2):
        for agent in ("agent_0", "agent_1"):
            steps = 3 if agent == "agent_0" else 2
            for t in range(steps):
                rows.append({"checkpoint": 5, "episode": episode, "agent": agent, "t": t,
                             "obs": np.full(25, 100 * episode + 10 * int(agent[-1]) + t,
                                            np.float32),
                             "action": t, "terminated": agent == "agent_1" and t == 1,
                             "truncated": agent == "agent_0" and t == 2})
    frame = pd.DataFrame(rows).sample(frac=1.0, random_state=0)
    tr = transitions_from_rows(frame, (5, 5))
    assert len(tr) == 10
    for obs, nxt, done in zip(tr.obs, tr.next_obs, tr.done, strict=True):
        if not done:
            assert nxt[0, 0] == obs[0, 0] + 1  # the same agent's next step
    assert tr.done.sum() == 4  # each (episode, agent) stream ends once


def test_saved_reward_round_trips(tmp_path):
    disc = AirlDiscriminator((5, 5), 5, gamma=0.95, hidden=[16, 16], obs_scale=[1, 5, 4, 10, 10])
    save_reward(tmp_path / "reward", disc)
    back = load_reward(tmp_path / "reward")
    obs = torch.rand(7, 5, 5)
    acts = torch.randint(5, (7,))
    with torch.no_grad():
        torch.testing.assert_close(back.reward_g(obs, acts), disc.reward_g(obs, acts))


def test_the_generators_training_log_over_its_updates(tiny_run, tmp_path, capsys):
    """``analysis.airl_training`` reads the tiny run's AIRL training log: one row per
    logged update with the learnt reward and the generator's episodes; a folder without
    the log (a bundle) is one error line."""
    from sumo_grid.analysis import airl_training

    run = tiny_run[0]
    log = airl_training.training_log(run)
    assert len(log) >= 1 and list(log.columns) == ["env_steps",
                                                   *airl_training.FIGURES.values()]
    assert log["env_steps"].is_monotonic_increasing and (log["crash rate"] <= 1).all()
    out = tmp_path / "airl.md"
    assert airl_training.main([str(run), "--out", str(out)]) == 0
    text = out.read_text()
    assert f"## {run.name}" in text and "learnt reward per step" in text
    assert out.with_suffix(".png").stat().st_size > 10_000
    assert airl_training.main([str(run / "bundle"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:") and "no AIRL training log" in err[0]


def test_the_final_reward_ranks_the_expert_and_each_recorded_level(tiny_run,
                                                                    tiny_drivers_run):
    """``reward_by_state`` rates the expert demonstrations and every recorded level with
    the run's final AIRL reward and policy: one row each, every step counted, shares in
    [0, 1], the ending reward 0 without an absorbing state; the drivers' levels are
    named by their epsilon; a folder without AIRL's reward (a bundle) has none."""
    from sumo_grid.analysis import airl_training
    from sumo_grid.data import read_recordings
    from sumo_grid.study.layout import RunLayout

    run = tiny_run[0]
    table, ending, gamma = airl_training.reward_by_state(run)
    layout = RunLayout(run)
    levels = sorted(read_recordings(layout.recordings)["checkpoint"].unique())
    assert list(table.columns) == list(airl_training.STATE_COLUMNS)
    assert len(table) == 1 + len(levels)
    assert table["steps"].iloc[0] == len(read_recordings(layout.expert_demonstrations))
    assert table["steps"].iloc[1:].sum() == len(read_recordings(layout.recordings))
    for column in ("crashed episodes", "share below ending"):
        assert table[column].between(0, 1).all()
    assert ending == 0.0 and 0 < gamma < 1  # budget=tiny's AIRL has no absorbing state
    assert "The final reward on recorded steps" in "\n".join(
        airl_training.state_section(table, ending, gamma))
    drivers, *_ = airl_training.reward_by_state(tiny_drivers_run[0])
    assert list(drivers.index[1:]) == ["recorded: drivers, epsilon 1",
                                       "recorded: drivers, epsilon 0"]
    assert airl_training.reward_by_state(run / "bundle") is None


def test_the_ending_reward_is_the_absorbing_states_or_nothing():
    """A generator gains by living on only where a step earns more than an ended episode
    does: r_A with an absorbing state, 0 without; ``Airl.reward`` is the
    discriminator's ``generator_reward``."""
    rng = np.random.default_rng(5)
    plain = AirlDiscriminator((5, 5), 5, gamma=0.9, hidden=[8])
    absorbing = AirlDiscriminator((5, 5), 5, gamma=0.9, hidden=[8], absorbing=True)
    with torch.no_grad():
        assert absorbing.ending_reward() == float(absorbing.absorbing_logit()) != 0.0
    assert plain.ending_reward() == 0.0
    t, lp = sample(rng, 12, False), rng.normal(size=12)
    np.testing.assert_array_equal(Airl(absorbing).reward(t, lp),
                                  absorbing.generator_reward(t, lp))


def test_an_absorbing_state_makes_a_crash_cost_what_staying_there_costs():
    """With ``absorbing``, a terminated step's reward is the same step's ended by a time
    limit plus gamma h(s_A) and the value of staying in s_A, gamma r_A / (1 - gamma); when
    only the generator crashes, the discriminator learns s_A as the generator's (r_A < 0),
    so a crash costs reward instead of ending it."""
    rng = np.random.default_rng(3)
    gamma = 0.9
    disc = AirlDiscriminator((5, 5), 5, gamma=gamma, hidden=[16], absorbing=True)
    airl = Airl(disc, learning_rate=3e-3, batch_size=64, seed=3)
    expert = sample(rng, 400, True)
    expert = Transitions(expert.obs, expert.actions, expert.next_obs, expert.done,
                         np.zeros(400, bool))  # the expert never crashes
    gen = sample(rng, 400, False)
    crashed = rng.random(400) < 0.3
    gen = Transitions(gen.obs, gen.actions, gen.next_obs, gen.done | crashed, crashed)
    lp = np.full(400, np.log(0.2))
    airl.update(expert, lp, gen, lp, steps=60)
    with torch.no_grad():
        r_a = float(disc.absorbing_logit())
        h_a = float(disc.h(disc.absorbing_state())[0, 0])
    assert r_a < 0
    t = sample(rng, 10, False)
    as_crash = Transitions(t.obs, t.actions, t.next_obs, np.ones(10, bool), np.ones(10, bool))
    as_timeout = Transitions(t.obs, t.actions, t.next_obs, np.ones(10, bool),
                             np.zeros(10, bool))
    zero = np.zeros(10)
    np.testing.assert_allclose(airl.reward(as_crash, zero) - airl.reward(as_timeout, zero),
                               gamma * h_a + gamma * r_a / (1 - gamma), rtol=1e-4, atol=1e-5)


def test_without_an_absorbing_state_terminations_are_not_read():
    disc = AirlDiscriminator((5, 5), 5, gamma=0.9, hidden=[8])
    t = sample(np.random.default_rng(4), 10, True)
    airl, zero = Airl(disc), np.zeros(10)
    crash = Transitions(t.obs, t.actions, t.next_obs, np.ones(10, bool), np.ones(10, bool))
    timeout = Transitions(t.obs, t.actions, t.next_obs, np.ones(10, bool))
    np.testing.assert_array_equal(airl.reward(crash, zero), airl.reward(timeout, zero))


def test_saved_absorbing_reward_round_trips(tmp_path):
    disc = AirlDiscriminator((5, 5), 5, gamma=0.95, hidden=[16], absorbing=True)
    save_reward(tmp_path / "reward", disc)
    back = load_reward(tmp_path / "reward")
    assert back.absorbing
    with torch.no_grad():
        torch.testing.assert_close(back.absorbing_logit(), disc.absorbing_logit())


def test_an_expert_log_pi_taken_on_the_drawn_rows_trains_the_same_discriminator():
    """``Airl.update`` takes a side's log pi as every row's array or as a function of the
    rows its minibatches draw (the baselines stage's, so that thousands of demonstrations
    are not all evaluated at every update): the same draws, the same weights up to the
    rounding of a matmul on fewer rows (which can differ in the last bit: 1.5e-8 here; the
    stage's SB3 policies gave identical weights on 595k expert rows over 150 steps)."""
    rng = np.random.default_rng(6)
    expert, generator = sample(rng, 3000, True), sample(rng, 500, False)
    torch.manual_seed(6)
    policy = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(25, 5))

    def log_pi(rows: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            logits = policy(torch.as_tensor(expert.obs[rows]))
            picked = torch.log_softmax(logits, -1)[torch.arange(len(rows)),
                                                   torch.as_tensor(expert.actions[rows])]
        return picked.double().numpy()

    weights = []
    for expert_lp in (log_pi(np.arange(len(expert))), log_pi):
        torch.manual_seed(7)
        airl = Airl(AirlDiscriminator((5, 5), 5, gamma=0.9, hidden=[16], absorbing=True),
                    learning_rate=1e-3, batch_size=64, seed=7)
        airl.update(expert, expert_lp, generator, np.full(500, np.log(0.2)), steps=30)
        weights.append(airl.disc.state_dict())
    for name, tensor in weights[0].items():
        torch.testing.assert_close(weights[1][name], tensor, rtol=1e-5, atol=1e-6)
