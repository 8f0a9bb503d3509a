"""TorchRL's PPO on the sumo_grid ParallelEnv, through TorchRL's ``PettingZooWrapper``.

    pip install "sumo_grid[torchrl]"
    python -m sumo_grid.examples.torchrl_ppo --iterations 20
    python -m sumo_grid.examples.torchrl_ppo --iterations 2 --frames 100 --duration 5  # smoke

All agents are one TorchRL group (``MarlGroupMapType.ALL_IN_ONE_GROUP``: the ``agents``
entry holds an (agents, ...) stack) and share one actor and one critic, each a decentralised
MLP on the agent's own flattened (5, 5) Kinematics observation: parameter-shared PPO
(MAPPO's decentralised-critic form). Agents leave the road at different times; the wrapper's
``mask`` marks who was there, and only their steps enter the PPO loss. sumo_grid's own
trainer (``sumo-grid stages=[ippo]``, one learner per agent) is the one the study uses; this
example shows the same environment in TorchRL. TorchRL is imported only once the arguments
are read, so ``--help`` works without it.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

GROUP = "agents"
"""TorchRL's name of the one group that holds every agent."""


def make_env(scenario: str, simulator: str, seed: int, duration: float | None) -> Any:
    """The scenario's ParallelEnv as a TorchRL env: one group, dead agents masked, the
    observation flattened per agent, the episode return summed per agent. The env's infos
    are flat and numeric, so the wrapper takes them as they are (TorchRL's own
    ``check_env_specs`` passes on it)."""
    from torchrl.envs import Compose, FlattenObservation, RewardSum, TransformedEnv
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper
    from torchrl.envs.utils import MarlGroupMapType

    import sumo_grid

    overrides = {} if duration is None else {"duration": duration}
    base = PettingZooWrapper(
        env=sumo_grid.parallel_env(scenario, simulator, **overrides),
        group_map=MarlGroupMapType.ALL_IN_ONE_GROUP, use_mask=True,
        categorical_actions=True, done_on_any=False, seed=seed)
    return TransformedEnv(base, Compose(
        FlattenObservation(-2, -1, in_keys=[(GROUP, "observation")]),
        RewardSum(in_keys=[(GROUP, "reward")], out_keys=[(GROUP, "episode_reward")],
                  reset_keys=["_reset"]),
    ))


def build(env: Any, hidden: int) -> tuple[Any, Any]:
    """(actor, critic): shared MLPs applied to each agent's observation on its own."""
    import torch
    from tensordict.nn import TensorDictModule
    from torchrl.modules import MLP, ProbabilisticActor

    features = env.observation_spec[GROUP, "observation"].shape[-1]
    actions = env.full_action_spec[GROUP, "action"].space.n
    logits = TensorDictModule(
        MLP(in_features=features, out_features=actions, num_cells=[hidden, hidden],
            activation_class=torch.nn.Tanh),
        in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "logits")])
    actor = ProbabilisticActor(
        logits, in_keys={"logits": (GROUP, "logits")}, out_keys=[(GROUP, "action")],
        distribution_class=torch.distributions.Categorical, return_log_prob=True,
        log_prob_key=(GROUP, "sample_log_prob"))
    critic = TensorDictModule(
        MLP(in_features=features, out_features=1, num_cells=[hidden, hidden],
            activation_class=torch.nn.Tanh),
        in_keys=[(GROUP, "observation")], out_keys=[(GROUP, "state_value")])
    return actor, critic


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The example's command line."""
    from sumo_grid.envs import SIMULATORS

    parser = argparse.ArgumentParser(prog="python -m sumo_grid.examples.torchrl_ppo",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=10, help="PPO iterations")
    parser.add_argument("--frames", type=int, default=1000,
                        help="env steps (decisions of the whole group) per iteration")
    parser.add_argument("--scenario", default="4lane", help="scenario name or XML path")
    parser.add_argument("--simulator", default="sumo", choices=list(SIMULATORS))
    parser.add_argument("--duration", type=float, default=None,
                        help="episode length in seconds (default: the scenario's)")
    parser.add_argument("--epochs", type=int, default=4, help="passes over each batch")
    parser.add_argument("--minibatch", type=int, default=256, help="agent steps per minibatch")
    parser.add_argument("--hidden", type=int, default=64, help="width of both MLPs")
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if min(args.iterations, args.frames, args.epochs, args.minibatch, args.hidden) < 1:
        parser.error("--iterations, --frames, --epochs, --minibatch and --hidden must be >= 1")
    return args


def train(args: argparse.Namespace) -> list[dict[str, float]]:
    """Run ``args.iterations`` PPO iterations; return (and print) one JSON row each."""
    import torch
    from tensordict import TensorDict
    from torchrl.collectors import Collector
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    torch.manual_seed(args.seed)
    env = make_env(args.scenario, args.simulator, args.seed, args.duration)
    actor, critic = build(env, args.hidden)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2,
                       entropy_coeff=0.05, normalize_advantage=True)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"),
                  sample_log_prob=(GROUP, "sample_log_prob"), value=(GROUP, "state_value"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                  advantage=(GROUP, "advantage"), value_target=(GROUP, "value_target"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=0.95, lmbda=0.95)
    optimiser = torch.optim.Adam(loss.parameters(), lr=args.lr)
    collector = Collector(env, actor, frames_per_batch=args.frames,
                                  total_frames=args.frames * args.iterations, device="cpu")
    rows = []
    try:
        for iteration, batch in enumerate(collector, start=1):
            with torch.no_grad():
                loss.value_estimator(batch, params=loss.critic_network_params,
                                     target_params=loss.target_critic_network_params)
            # One row per agent step where the agent was on the road.
            steps = batch[GROUP][batch[GROUP, "mask"]]
            flat = TensorDict({GROUP: steps}, batch_size=steps.batch_size)
            generator = torch.Generator().manual_seed(args.seed * 1_000_003 + iteration)
            for _ in range(args.epochs):
                order = torch.randperm(len(flat), generator=generator)
                for start in range(0, len(flat), args.minibatch):
                    terms = loss(flat[order[start:start + args.minibatch]])
                    total = terms["loss_objective"] + terms["loss_critic"] + terms[
                        "loss_entropy"]
                    optimiser.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss.parameters(), 1.0)
                    optimiser.step()
            collector.update_policy_weights_()
            ended = batch["next", GROUP, "done"].squeeze(-1).all(-1)
            returns = batch["next", GROUP, "episode_reward"][ended]
            rows.append({"iteration": iteration, "env_steps": int(batch.numel()),
                         "agent_steps": len(flat), "episodes": int(ended.sum()),
                         "agent_return_mean": float(returns.mean()) if len(returns)
                         else None})
            print(json.dumps(rows[-1]), flush=True)
    finally:
        collector.shutdown()
        env.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    """Parse, check that TorchRL is there, train."""
    args = parse_args(argv)
    try:
        import tensordict  # noqa: F401
        import torchrl  # noqa: F401
    except ImportError:
        print('error: this example needs TorchRL. Fix: pip install "sumo_grid[torchrl]"',
              file=sys.stderr)
        return 2
    train(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
