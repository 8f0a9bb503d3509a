"""Seconds per AIRL discriminator update with the expert's log pi taken on every expert
row (as the baselines stage did until 2026-12-25) against on the rows the minibatches
draw (as it does now), side by side, and whether the two train the same weights.

    python benchmarks/airl_expert_log_pi.py [--rows 595000] [--updates 3] [--repeats 3]

An SB3 MlpPolicy of the generator's shape (BC's, from which AIRL's generator starts:
256x256 tanh; observation 5x5 scaled by the study's obs_scale, 5 actions) gives log pi;
the expert set has ``--rows`` driving-shaped rows (595k: the 5120 expert episodes of
budget=study on ``4lane_paper``) and the generator side 1024 (one update's rollout). Each
update is what ``stages.baselines.AirlReward`` does per generator update: log pi of the
expert side (all rows, or a function of the drawn rows), then ``disc_steps`` minibatch
steps of ``Airl.update`` (the discriminator's default width, batch and steps, absorbing
state on). Both ways are timed ``--repeats`` times, interleaved; printed: seconds per
update (median [min-max]) and the ratio, and whether the discriminator's weights after
the last repeat are equal bit for bit.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from sumo_grid.conf.schema import AirlConfig, BCConfig
from sumo_grid.policies.folder import policy_kwargs
from sumo_grid.rl.airl import Airl, AirlDiscriminator, Transitions

OBS_SCALE = [1.0, 5.0, 4.0, 10.0, 10.0]
"""The study's ``ippo.obs_scale``, which the policies and the discriminator apply."""


def side(rng: np.random.Generator, rows: int) -> Transitions:
    """``rows`` driving-shaped transitions, 5% of them crashes."""
    obs = rng.uniform(-1, 1, (rows, 5, 5)).astype(np.float32)
    crashed = rng.random(rows) < 0.05
    return Transitions(obs, rng.integers(0, 5, rows), obs.copy(), crashed, crashed)


def run(way: str, policy: ActorCriticPolicy, expert: Transitions, generator: Transitions,
        updates: int) -> tuple[float, dict[str, torch.Tensor]]:
    """Seconds per update, and the discriminator's weights after ``updates``."""
    def log_pi(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            dist = policy.get_distribution(torch.as_tensor(obs))
            return dist.log_prob(torch.as_tensor(actions)).double().numpy()

    torch.manual_seed(0)
    acfg = AirlConfig()
    airl = Airl(AirlDiscriminator((5, 5), 5, 0.95, list(acfg.hidden), OBS_SCALE,
                                  absorbing=True), acfg.learning_rate, acfg.batch_size, seed=0)
    behaviour = np.full(len(generator), np.log(0.2))
    start = time.perf_counter()
    for _ in range(updates):
        expert_lp = (log_pi(expert.obs, expert.actions) if way == "every row" else
                     (lambda rows: log_pi(expert.obs[rows], expert.actions[rows])))
        airl.update(expert, expert_lp, generator, behaviour, steps=AirlConfig().disc_steps)
    return (time.perf_counter() - start) / updates, airl.disc.state_dict()


def main() -> None:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=595_000)
    parser.add_argument("--updates", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    expert, generator = side(rng, args.rows), side(rng, 1024)
    policy = ActorCriticPolicy(spaces.Box(-1.0, 1.0, (5, 5), np.float32), spaces.Discrete(5),
                               lambda _: 3e-4, **policy_kwargs(BCConfig().net_arch, OBS_SCALE))
    ways = ("every row", "drawn rows")
    seconds: dict[str, list[float]] = {w: [] for w in ways}
    weights: dict[str, dict[str, torch.Tensor]] = {}
    for _ in range(args.repeats):
        for way in ways:
            s, weights[way] = run(way, policy, expert, generator, args.updates)
            seconds[way].append(s)
    base = statistics.median(seconds[ways[0]])
    print(f"{args.rows} expert rows, {args.updates} updates of 50 steps, "
          f"{args.repeats} interleaved repeats")
    for way in ways:
        m = statistics.median(seconds[way])
        print(f"  {way:10s}: {m:.3f} s per update [{min(seconds[way]):.3f}-"
              f"{max(seconds[way]):.3f}], {base / m:.1f}x")
    same = all(torch.equal(weights[ways[0]][k], weights[ways[1]][k]) for k in weights[ways[0]])
    print(f"  the same weights bit for bit: {same}")


if __name__ == "__main__":
    main()
