"""The TorchRL example (``python -m sumo_grid.examples.torchrl_ppo``): real SUMO, real
TorchRL PPO on the grouped agents. Needs the torchrl extra; without it, the example's own
answer (one error line) is what is tested."""

from __future__ import annotations

import importlib.util

import pytest

from sumo_grid.examples import torchrl_ppo

HAVE_TORCHRL = importlib.util.find_spec("torchrl") is not None
SMOKE = ["--iterations", "2", "--frames", "40", "--duration", "5", "--epochs", "1",
         "--hidden", "16", "--seed", "3"]


def test_arguments_are_checked_before_anything_is_imported():
    args = torchrl_ppo.parse_args(SMOKE)
    assert (args.iterations, args.frames, args.duration) == (2, 40, 5.0)
    with pytest.raises(SystemExit) as exit_:
        torchrl_ppo.parse_args(["--frames", "0"])
    assert exit_.value.code == 2


@pytest.mark.skipif(HAVE_TORCHRL, reason="TorchRL is installed: the training test runs")
def test_without_torchrl_the_example_says_how_to_install_it(capsys):
    assert torchrl_ppo.main(SMOKE) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and 'pip install "sumo_grid[torchrl]"' in err


@pytest.mark.skipif(not HAVE_TORCHRL, reason='needs the torchrl extra: '
                    'pip install "sumo_grid[torchrl]"')
def test_ppo_trains_the_grouped_agents_deterministically(one_torch_thread):
    rows = torchrl_ppo.train(torchrl_ppo.parse_args(SMOKE))
    assert [r["iteration"] for r in rows] == [1, 2]
    for row in rows:
        assert row["env_steps"] == 40
        # Three agents while all are on the road; fewer once some have crashed or left.
        assert 40 <= row["agent_steps"] <= 120
        assert row["episodes"] >= 1 and row["agent_return_mean"] is not None
    assert torchrl_ppo.train(torchrl_ppo.parse_args(SMOKE)) == rows  # same seed, same run


@pytest.mark.skipif(not HAVE_TORCHRL, reason='needs the torchrl extra: '
                    'pip install "sumo_grid[torchrl]"')
@pytest.mark.parametrize("simulator", ["sumo", "highway"])
@pytest.mark.parametrize("name", ["4lane", "exit"])
def test_torchrl_check_env_specs_passes_on_the_env_as_it_is(name, simulator):
    """TorchRL's own check, no adapter: the infos are flat and numeric (route codes)."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import check_env_specs

    import sumo_grid

    env = PettingZooWrapper(env=sumo_grid.parallel_env(name, simulator, duration=3),
                            use_mask=True, categorical_actions=True, seed=0)
    try:
        check_env_specs(env)
        info = env.observation_spec["agent", "info"]  # the wrapper groups agent_0.. as "agent"
        assert {"rc_collision", "route", "preferred_route"} <= set(info.keys())
    finally:
        env.close()
