"""RLlib's PPO on the sumo_grid ParallelEnv, through RLlib's PettingZoo wrapper.

    pip install "sumo_grid[ray]"
    python -m sumo_grid.examples.rllib_ppo --iterations 20            # one policy per agent
    python -m sumo_grid.examples.rllib_ppo --iterations 20 --shared   # one policy for all
    python -m sumo_grid.examples.rllib_ppo --iterations 1 --duration 10 --batch 200  # smoke
    python -m sumo_grid.examples.rllib_ppo --env-runners 4 --address auto  # a Ray cluster

RLlib's new API stack (RLModules, EnvRunners, ConnectorV2), as RLlib 2.61 documents it.
The env is wrapped by ``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``;
its (5, 5) Kinematics observation is flattened by RLlib's ``FlattenObservations``
connector (RLlib's default networks take 1-D observations). With ``--env-runners 0`` the
simulation runs in this process; each of N > 0 EnvRunners is a Ray actor, a process of its
own, which libsumo needs (one simulation per process). sumo_grid's own trainer
(``sumo-grid stages=[ippo]``) is the one the study uses; this example shows the same
environment in RLlib. Ray is imported only once the arguments are read, so ``--help``
works without it and a missing Ray is one ``error:`` line.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ENV_NAME = "sumo_grid"


def wrapper_class() -> type:
    """``ParallelPettingZooEnv`` that also ends the episode when the last vehicles finish
    in different ways (one crashes as another reaches the end): the wrapper sets
    ``__all__`` only when every agent of the step is terminated, or every one truncated,
    and RLlib would go on stepping an episode with no vehicles left."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    class DrivingPettingZooEnv(ParallelPettingZooEnv):
        def step(self, action_dict: dict[str, Any]):
            """RLlib's step, with ``__all__`` set once no vehicle is left."""
            obs, rewards, terminated, truncated, infos = super().step(action_dict)
            if not self.par_env.agents and not terminated["__all__"]:
                truncated["__all__"] = True
            return obs, rewards, terminated, truncated, infos

    return DrivingPettingZooEnv


def make_env(config: dict[str, Any]) -> Any:
    """RLlib's env creator: the scenario's ParallelEnv, wrapped for RLlib."""
    import sumo_grid

    overrides = {k: v for k, v in config.items() if k not in ("scenario", "simulator")}
    return wrapper_class()(sumo_grid.parallel_env(
        config["scenario"], simulator=config["simulator"], **overrides))


def build_config(args: argparse.Namespace) -> Any:
    """The PPO config: one RLModule per agent (or one shared), IPPO-like settings."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import FlattenObservations
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    import sumo_grid

    env_config: dict[str, Any] = {"scenario": args.scenario, "simulator": args.simulator}
    if args.duration is not None:
        env_config["duration"] = args.duration
    agents = list(sumo_grid.load_scenario(args.scenario).agent_names)
    modules = ["shared"] if args.shared else agents
    # By its package path, not this file's __main__: EnvRunner actors import it from there.
    from sumo_grid.examples.rllib_ppo import make_env as creator

    register_env(ENV_NAME, creator)
    return (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(
            num_env_runners=args.env_runners,
            num_envs_per_env_runner=1,  # libsumo: one simulation per process
            env_to_module_connector=(
                lambda env, spaces, device: FlattenObservations(multi_agent=True)),
        )
        .multi_agent(
            policies=set(modules),
            policy_mapping_fn=(lambda agent, *a, **k: "shared") if args.shared
            else (lambda agent, *a, **k: agent),
        )
        .rl_module(
            rl_module_spec=MultiRLModuleSpec(
                rl_module_specs={m: RLModuleSpec() for m in modules}),
            model_config=DefaultModelConfig(fcnet_hiddens=[64, 64]),
        )
        .training(
            train_batch_size_per_learner=args.batch,
            minibatch_size=min(args.batch, 128),
            num_epochs=args.epochs,
            lr=3e-4,
            gamma=0.95,
            entropy_coeff=0.05,
        )
        .debugging(seed=args.seed)
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The example's command line; ``--save`` comes back absolute (RLlib reads a relative
    path as a URI without a scheme and fails after training)."""
    from sumo_grid.envs import SIMULATORS

    parser = argparse.ArgumentParser(prog="python -m sumo_grid.examples.rllib_ppo",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--iterations", type=int, default=10, help="PPO iterations")
    parser.add_argument("--scenario", default="4lane", help="scenario name or XML path")
    parser.add_argument("--simulator", default="sumo", choices=list(SIMULATORS))
    parser.add_argument("--duration", type=float, default=None,
                        help="episode length in seconds (default: the scenario's)")
    parser.add_argument("--shared", action="store_true",
                        help="one policy for every agent (default: one per agent)")
    parser.add_argument("--batch", type=int, default=2000,
                        help="env steps per iteration (train_batch_size_per_learner)")
    parser.add_argument("--epochs", type=int, default=5, help="passes over each batch")
    parser.add_argument("--env-runners", type=int, default=0,
                        help="EnvRunner actors (0: sample in this process)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--address", default=None,
                        help="Ray cluster to join (default: a new local Ray instance)")
    parser.add_argument("--save", type=Path, default=None,
                        help="folder for the final checkpoint (relative to the current one)")
    args = parser.parse_args(argv)
    if args.iterations < 1 or args.batch < 1 or args.epochs < 1 or args.env_runners < 0:
        parser.error("--iterations, --batch and --epochs must be >= 1, --env-runners >= 0")
    if args.save is not None:
        args.save = args.save.expanduser().resolve()
    return args


def main(argv: list[str] | None = None) -> int:
    """Train ``--iterations`` PPO iterations; print one JSON line per iteration."""
    args = parse_args(argv)
    try:
        import ray
    except ImportError:
        print('error: this example needs Ray. Fix: pip install "sumo_grid[ray]" (in a venv '
              "of its own: make setup-ray)", file=sys.stderr)
        return 2

    ray.init(address=args.address, include_dashboard=False, logging_level="warning")
    algo = build_config(args).build_algo()
    try:
        for _ in range(args.iterations):
            result = algo.train()
            runners = result.get("env_runners", {})
            print(json.dumps({
                "iteration": result["training_iteration"],
                "env_steps": runners.get("num_env_steps_sampled_lifetime"),
                "episodes": runners.get("num_episodes_lifetime"),
                "episode_return_mean": runners.get("episode_return_mean"),
                "agent_return_mean": runners.get("agent_episode_returns_mean"),
            }, default=float), flush=True)
        if args.save is not None:
            print(f"saved {algo.save_to_path(str(args.save))}")
    finally:
        algo.stop()
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
