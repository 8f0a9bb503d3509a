"""``sumo-grid evaluate``: a policy folder, SB3 zips (PPO trained for a few steps on the
Gymnasium id, A2C, DQN) and a callable, scored in both simulators (real SUMO, real
highway-env, real SB3) on the same seeds; and its one-line errors for bad input.

Episodes are cut to a few decisions and two seeds: what is checked is that the command's
tables, transfer ratio and worst episode are the ones its own vehicle-episodes give, that
the same command gives the same files, and that bad input stops before any simulation."""

from __future__ import annotations

import json
import subprocess
import sys

import gymnasium
import numpy as np
import pandas as pd
import pytest
from gymnasium import spaces

import sumo_grid
from sumo_grid import evaluation_command
from sumo_grid.conf.schema import IppoConfig
from sumo_grid.envs import common
from sumo_grid.policies.folder import save_policy
from sumo_grid.policies.source import PolicySourceError, load_source
from sumo_grid.rl.learners import build_learner
from sumo_grid.run import main
from sumo_grid.seeding import evaluation_seeds

TINY = ["--episodes", "2", "--duration", "3", "--no-progress"]
OBS = spaces.Box(-1, 1, (5, 5), np.float32)


def faster(obs: np.ndarray) -> np.ndarray:
    """A callable policy: FASTER for every row."""
    return np.full(len(obs), int(common.Action.FASTER))


def wrong_shape(obs: np.ndarray) -> np.ndarray:
    return np.ones((len(obs), 2), dtype=int)


def out_of_range(obs: np.ndarray) -> np.ndarray:
    return np.full(len(obs), 7)


@pytest.fixture(scope="module")
def folder(tmp_path_factory, scenario):
    policy = build_learner(IppoConfig(net_arch=[16]), OBS, spaces.Discrete(5), 3).policy
    return save_policy(tmp_path_factory.mktemp("folder") / "mine", policy, scenario=scenario,
                       trained_in="sumo", trainer="test")


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory):
    from stable_baselines3 import PPO

    env = gymnasium.make("sumo_grid/4lane-v0", simulator="highway", duration=3)
    model = PPO("MlpPolicy", env, n_steps=16, batch_size=16, n_epochs=1, seed=0,
                policy_kwargs={"net_arch": [16]}, device="cpu")
    model.learn(16)
    path = tmp_path_factory.mktemp("zip") / "ppo.zip"
    model.save(path)
    env.close()
    return path


def run(argv, capsys):
    status = main(["evaluate", *argv])
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def test_policy_folder_zip_and_callable_in_both_simulators(folder, ppo_zip, tmp_path, capsys,
                                                           one_torch_thread):
    out = tmp_path / "eval"
    status, stdout, err = run([str(folder), str(ppo_zip), "test_evaluate_command:faster",
                               "--scenario", "4lane", "--out", str(out), *TINY], capsys)
    assert status == 0, err
    episodes = pd.read_csv(out / "episodes.csv")
    seeds = evaluation_seeds(0, 2)
    agents = sumo_grid.load_scenario("4lane").agent_names
    # Every team, mode and simulator drove every agent on the same two seeds.
    for _, g in episodes.groupby(["team", "mode", "simulator"]):
        assert sorted(set(g["seed"])) == seeds and sorted(set(g["agent"])) == sorted(agents)
    assert set(episodes["team"]) == {str(folder), str(ppo_zip), "test_evaluate_command:faster"}
    assert set(episodes["simulator"]) == {"sumo", "highway"}
    assert set(episodes["mode"]) == {"greedy", "sampled"}
    # The tables are the episodes' figures.
    table = pd.read_csv(out / "table.csv")
    row = table[(table["team"] == str(ppo_zip)) & (table["mode"] == "greedy")
                & (table["simulator"] == "highway") & (table["agent"] == "all")].iloc[0]
    mine = episodes[(episodes["team"] == str(ppo_zip)) & (episodes["mode"] == "greedy")
                    & (episodes["simulator"] == "highway")]
    assert row["return"] == pytest.approx(mine["return"].mean())
    assert row["crash_rate"] == pytest.approx(mine["crashed"].mean())
    lanes = [c for c in table.columns if c.startswith("lane_")]
    assert table[lanes].sum(axis=1).to_numpy() == pytest.approx(1.0)
    transfer = pd.read_csv(out / "transfer.csv")
    for _, t in transfer.iterrows():
        here = episodes[(episodes["team"] == t["team"]) & (episodes["mode"] == t["mode"])]
        per_seed = here.groupby(["simulator", "seed"])["return"].mean()
        ratio = per_seed["highway"].mean() / per_seed["sumo"].mean()
        assert t["ratio"] == pytest.approx(ratio)
        assert t["ratio_low"] <= t["ratio"] <= t["ratio_high"]
    summary = json.loads((out / "summary.json").read_text())
    for sim, worst in summary["worst"].items():
        per = episodes[episodes["simulator"] == sim].groupby(["team", "mode", "seed"])[
            "return"].mean()
        assert worst["return"] == pytest.approx(per.min())
    for name in ("table.md", "table.tex", "transfer.md", "transfer.tex"):
        assert (out / name).stat().st_size > 0
    assert "transfer ratio" in stdout and "worst episode in sumo" in stdout
    # The same command, the same numbers.
    again = tmp_path / "again"
    assert run([str(folder), str(ppo_zip), "test_evaluate_command:faster",
                "--scenario", "4lane", "--out", str(again), *TINY], capsys)[0] == 0
    assert (again / "episodes.csv").read_text() == (out / "episodes.csv").read_text()


def test_a_team_of_pairs_and_the_worst_episode_video(folder, tmp_path, capsys):
    out = tmp_path / "team"
    status, _, err = run(["agent_0=test_evaluate_command:faster", f"agent_1={folder}",
                          f"agent_2={folder}", "--scenario", "4lane", "--simulators", "highway",
                          "--modes", "greedy", "--video", "--out", str(out), *TINY], capsys)
    assert status == 0, err
    episodes = pd.read_csv(out / "episodes.csv")
    assert set(episodes["team"]) == {"team"} and len(episodes) == 3 * 2
    assert not (out / "transfer.csv").exists()  # one simulator: no ratio
    gif = out / "worst_highway.gif"
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames >= 2  # the reset and at least one decision


@pytest.mark.parametrize("algorithm", ["A2C", "DQN"])
def test_a2c_and_dqn_zips_load_without_unpickling_and_act(algorithm, tmp_path, monkeypatch):
    import pickle

    import stable_baselines3

    cls = getattr(stable_baselines3, algorithm)
    env = gymnasium.make("sumo_grid/4lane-v0", simulator="highway", duration=3)
    model = cls("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    path = tmp_path / f"{algorithm}.zip"
    model.save(path)
    obs = np.stack([env.reset(seed=s)[0] for s in range(4)]).astype(np.float32)
    env.close()

    def refuse(*args, **kwargs):
        raise AssertionError("unpickled")

    monkeypatch.setattr(pickle, "loads", refuse)
    policy = load_source(str(path), OBS, spaces.Discrete(5))
    expected = model.predict(obs, deterministic=True)[0]
    assert np.array_equal(policy.act(obs, deterministic=True), expected)
    draws = [np.random.default_rng(i) for i in range(4)]
    sampled = policy.act(obs, deterministic=False, rng=draws)
    assert sampled.shape == (4,) and ((sampled >= 0) & (sampled < 5)).all()


@pytest.fixture(scope="module")
def wrong_zips(tmp_path_factory):
    from stable_baselines3 import PPO, SAC

    folder = tmp_path_factory.mktemp("wrong")
    SAC("MlpPolicy", gymnasium.make("Pendulum-v1"), device="cpu").save(folder / "sac.zip")
    PPO("MlpPolicy", gymnasium.make("CartPole-v1"), device="cpu").save(folder / "cart.zip")
    (folder / "junk.zip").write_bytes(b"not a zip")
    return folder


@pytest.mark.parametrize(("argv", "named", "fix"), [
    (["missing.zip"], "missing.zip: no such file", "Fix:"),
    (["no/such/folder"], "no/such/folder: no such policy folder", "Fix:"),
    (["{wrong}/sac.zip"], "stable_baselines3.sac.policies policy", "PPO, A2C, DQN"),
    (["{wrong}/cart.zip"], "observations of shape (4,)", "Fix:"),
    (["{wrong}/junk.zip"], "is not a stable-baselines3 model file", "Fix:"),
    (["test_evaluate_command:wrong_shape"], "returned (2, 2) of dtype int64 for 2 "
     "observations", "Fix:"),
    (["test_evaluate_command:out_of_range"], "integer actions in 0..4", "Fix:"),
    (["test_evaluate_command:nothing"], "has no function 'nothing'", "Fix:"),
    (["no_such_module:act"], "cannot import 'no_such_module'", "Fix:"),
    (["test_evaluate_command:faster", "--scenario", "nowhere"], "nowhere", "Fix:"),
    (["agent_7=test_evaluate_command:faster"], "no agent 'agent_7'", "agent_0"),
    (["agent_0=test_evaluate_command:faster"], "no policy for agent_1, agent_2",
     "agent_1=POLICY"),
    (["test_evaluate_command:faster", "--simulators", "sumo,carla"], "--simulators sumo,carla",
     "Fix:"),
    (["test_evaluate_command:faster", "--modes", "greedy,greedy"], "--modes", "Fix:"),
    (["test_evaluate_command:faster", "--episodes", "0"], "--episodes 0", "Fix:"),
    (["test_evaluate_command:faster", "--bogus"], "unrecognized arguments: --bogus", "Fix:"),
])
def test_bad_input_is_one_error_line(argv, named, fix, wrong_zips, tmp_path, capsys):
    argv = [a.replace("{wrong}", str(wrong_zips)) for a in argv]
    status, _, err = run([*TINY, "--out", str(tmp_path / "o"), *argv], capsys)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert named in lines[0] and fix in lines[0]
    assert not (tmp_path / "o").exists()  # refused before any work


def test_the_console_command_answers_without_a_traceback(tmp_path):
    done = subprocess.run([sys.executable, "-m", "sumo_grid.run", "evaluate",
                           str(tmp_path / "absent.zip")], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 2
    assert done.stderr.startswith("error: ") and "Traceback" not in done.stderr


def test_a_callable_is_checked_on_a_probe_batch_before_any_simulation():
    with pytest.raises(PolicySourceError, match="must return 2 integer actions"):
        load_source("test_evaluate_command:wrong_shape", OBS, spaces.Discrete(5))
    assert evaluation_command.parser().parse_args(["x"]).simulators == "sumo,highway"
