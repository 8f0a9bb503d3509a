"""Episode videos, filmed through the one episode runner.

A video is an episode of ``run_episodes`` with a frame kept after the reset and after every
decision: the same seed, policies and ``deterministic`` setting give the rows the evaluation
recorded and the pictures of them, because each vehicle draws from the runner's generator
(``default_rng([seed, rng_salt, p])``). ``record_video`` writes the frames as a GIF
(Pillow) or mp4 (imageio-ffmpeg, the ``video`` extra); ``sumo-grid-video`` (``python -m
sumo_grid.rollout.video``) does it from the command line.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from sumo_grid.envs.base import DrivingEnv
from sumo_grid.envs.render import write_video
from sumo_grid.policies import Policy, builtin
from sumo_grid.rollout.runner import LocalPool, run_episodes


class FilmingPool(LocalPool):
    """One environment behind the runner's pool interface that keeps a frame after the
    reset and after every step, so the frames show the episode the runner ran."""

    def __init__(self, env: DrivingEnv) -> None:
        super().__init__(env)
        self.frames: list[np.ndarray] = []

    def _grab(self) -> None:
        frame = self.env.render()
        if frame is not None:
            self.frames.append(np.asarray(frame))

    def reset(self, seeds: dict[int, int | None]) -> dict[int, tuple[dict, dict]]:
        """Reset, then keep the first frame (a new episode starts a new film)."""
        out = super().reset(seeds)
        self.frames = []
        self._grab()
        return out

    def step(self, actions: dict[int, dict[str, int]]) -> dict:
        """Step, then keep the frame."""
        out = super().step(actions)
        self._grab()
        return out


def team_of(env: DrivingEnv, policy: Policy | Mapping[str, Policy] | None
            ) -> dict[str, Policy]:
    """Agent -> policy: ``None`` is every agent IDLE, one policy drives every agent, a
    mapping is taken as it is."""
    if policy is None:
        policy = builtin("idle", env.scenario)
    if isinstance(policy, Mapping):
        return dict(policy)
    return dict.fromkeys(env.possible_agents, policy)


def episode_frames(env: DrivingEnv, policy: Policy | Mapping[str, Policy] | None = None,
                   seed: int = 0, *, deterministic: bool = True, rng_salt: int = 0
                   ) -> list[np.ndarray]:
    """Frames of the runner's episode from ``reset(seed=seed)``: one at the start, one per
    decision (``policy`` as in ``team_of``)."""
    if env.render_mode != "rgb_array":
        raise ValueError("record with render_mode='rgb_array' (make_env(..., "
                         "render_mode='rgb_array'))")
    filming = FilmingPool(env)
    for _ in run_episodes(filming, team_of(env, policy), [seed], deterministic=deterministic,
                          rng_salt=rng_salt):
        pass
    return filming.frames


def record_video(env: DrivingEnv, policy: Policy | Mapping[str, Policy] | None = None,
                 seed: int = 0, path: str | Path = "episode.gif", *, fps: float = 4.0,
                 deterministic: bool = True) -> Path:
    """Play one episode (see ``episode_frames``) and write it to ``path`` (.gif or .mp4).

    One frame per decision: at a 1 s decision period ``fps=4`` plays four times real time.
    The same seed and policy give the same file.
    """
    return write_video(episode_frames(env, policy, seed, deterministic=deterministic),
                       path, fps)


def main(argv: list[str] | None = None) -> int:
    """``sumo-grid-video SCENARIO [--simulator S] [--seed N] [--policy DIR] [--out F]``."""
    from sumo_grid.envs import SIMULATORS

    parser = argparse.ArgumentParser(
        prog="sumo-grid-video", description="Record one episode as a GIF or mp4.")
    parser.add_argument("scenario", help="shipped scenario name or path to a scenario XML")
    parser.add_argument("--simulator", default="sumo", choices=SIMULATORS)
    parser.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    parser.add_argument("--policy", type=Path, default=None,
                        help="a saved policy folder (sumo_grid.load_policy), shared by all "
                             "agents; default: every agent IDLE")
    parser.add_argument("--sample", action="store_true",
                        help="draw actions as the evaluation does by default, instead of "
                             "the most likely one (the same seed replays the same episode)")
    parser.add_argument("--out", type=Path, default=Path("episode.gif"),
                        help="output file, .gif or .mp4 (default episode.gif)")
    parser.add_argument("--fps", type=float, default=4.0, help="frames (decisions) a second")
    parser.add_argument("--duration", type=float, default=None, help="episode length (s)")
    args = parser.parse_args(argv)
    from sumo_grid.envs import make_env
    from sumo_grid.scenario import ScenarioError

    try:
        if args.fps <= 0:
            raise ValueError(f"--fps {args.fps}: must be > 0")
        policy = None
        if args.policy is not None:
            from sumo_grid.policies.folder import load_policy

            policy = load_policy(args.policy)
        overrides: dict[str, Any] = {} if args.duration is None else {"duration": args.duration}
        env = make_env(args.scenario, args.simulator, render_mode="rgb_array", **overrides)
        try:
            out = record_video(env, policy, args.seed, args.out, fps=args.fps,
                               deterministic=not args.sample)
        finally:
            env.close()
    except (ScenarioError, ValueError, RuntimeError, OSError, ImportError) as err:
        print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
