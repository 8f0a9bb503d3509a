"""One renderer for both simulators: the same scene gives the same picture; videos."""

from __future__ import annotations

import numpy as np
import pytest

import sumo_grid
from sumo_grid.envs.render import TITLE_HEIGHT, save_strip, write_video
from sumo_grid.rollout.video import record_video


def frames_of(simulator: str, steps: int, **overrides) -> list[np.ndarray]:
    env = sumo_grid.make_env("4lane", simulator, seed=0, render_mode="rgb_array", **overrides)
    try:
        env.reset(seed=0)
        frames = [env.render()]
        for _ in range(steps):
            env.step(dict.fromkeys(env.agents, 1))
            frames.append(env.render())
    finally:
        env.close()
    return frames


def without_titles(frame: np.ndarray, rows: int) -> np.ndarray:
    out = frame.copy()
    height = frame.shape[0] // rows
    for r in range(rows):
        out[r * height : r * height + TITLE_HEIGHT] = 0  # "sumo t = .." / "highway t = .."
    return out


def test_both_simulators_draw_the_same_scene_alike(tmp_path):
    # An empty road: the agents start at the same spots in both and drive straight.
    sumo = frames_of("sumo", 2, density=0, warmup=0)
    twin = frames_of("highway", 2, density=0, warmup=0)
    for a, b in zip(sumo, twin, strict=True):
        assert a.shape == b.shape and a.dtype == np.uint8
        np.testing.assert_array_equal(without_titles(a, 3), without_titles(b, 3))
    assert not np.array_equal(sumo[0], sumo[2])  # the road moves past
    assert save_strip([sumo[-1], twin[-1]], tmp_path / "side.png").stat().st_size > 0


def test_traffic_is_drawn_in_sumo():
    frame = frames_of("sumo", 1)[-1]
    other = np.all(frame == (100, 200, 255), axis=2)  # background vehicles' colour
    assert other.sum() > 100


def test_human_window_for_the_twin(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = sumo_grid.make_env("4lane", "highway", seed=0, duration=2, render_mode="human")
    try:
        env.reset(seed=0)
        assert env.render() is None
        env.step(dict.fromkeys(env.agents, 1))
        assert env.render() is None
    finally:
        env.close()


def test_video_is_deterministic(tmp_path):
    import imageio.v3 as iio

    env = sumo_grid.make_env("4lane", seed=0, duration=3, render_mode="rgb_array")
    try:
        first = record_video(env, None, 5, tmp_path / "a.gif")
        again = record_video(env, None, 5, tmp_path / "b.gif")
    finally:
        env.close()
    assert first.read_bytes() == again.read_bytes()
    assert iio.imread(first).shape[0] == 4  # the reset and three decisions


def test_video_films_the_runners_episode():
    """A stochastic policy's video is the episode the runner (and so the evaluation) ran
    on that seed: a frame after the reset and one per decision of that episode."""
    from sumo_grid.policies import builtin
    from sumo_grid.rollout.runner import run_episodes
    from sumo_grid.rollout.video import episode_frames

    # One vehicle: the episode ends when it crashes, so its length depends on its draws.
    env = sumo_grid.make_env("4lane", seed=0, agents=1, render_mode="rgb_array")
    try:
        policy = builtin("random", env.scenario)
        lengths = set()
        for seed in (1, 2, 3):
            frames = episode_frames(env, policy, seed, deterministic=False)
            (rows,) = run_episodes(env, dict.fromkeys(env.possible_agents, policy), [seed],
                                   deterministic=False)
            assert len(frames) == max(r["t"] for r in rows) + 2
            lengths.add(len(frames))
    finally:
        env.close()
    assert len(lengths) > 1  # random driving ends the episodes at different steps


def test_video_refuses_what_it_cannot_write(tmp_path):
    frame = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="gif"):
        write_video([frame], tmp_path / "x.avi")
    env = sumo_grid.make_env("4lane", seed=0, duration=2)
    try:
        with pytest.raises(ValueError, match="rgb_array"):
            record_video(env, None, 0, tmp_path / "x.gif")
    finally:
        env.close()


def test_video_command_line(tmp_path, capsys):
    from sumo_grid.rollout.video import main

    out = tmp_path / "ep.gif"
    assert main(["4lane", "--duration", "2", "--out", str(out)]) == 0
    assert out.stat().st_size > 0
    assert main(["nope", "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: ")
