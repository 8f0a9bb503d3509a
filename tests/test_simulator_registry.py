"""The simulator registry (issue 30): a new simulator is its env class plus one record,
and everything that names simulators reads the registry: ``make_env`` (and its option
routing), the Gymnasium view, the config's defaults, the command line's check, the
evaluation recipe's options, the report's simulator order and the scenario validator.

The toy simulator is a real ``DrivingEnv`` (PettingZoo's own API test runs on it): its
cars take their commanded lane and speed at once and drive straight, with no background
traffic; nothing of SUMO or highway-env is mocked."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pandas as pd
import pytest
from pettingzoo.test import parallel_api_test

from sumo_grid.envs import SIMULATORS, Simulator, make_env, register_simulator
from sumo_grid.envs.base import AgentState, Command, DrivingEnv
from sumo_grid.envs.gym_single import SingleAgentEnv
from sumo_grid.envs.registry import unregister_simulator


class ToyEnv(DrivingEnv):
    """Cars that go where they are told at once, on an empty road."""

    metadata: ClassVar[dict] = {"name": "sumo_grid_toy_v0", "render_modes": [], "render_fps": 1}
    simulator = "toy"

    def __init__(self, scenario, seed=None, render_mode=None, speedup: float = 1.0):
        super().__init__(scenario, seed, render_mode)
        self.speedup = float(speedup)
        self.x: dict[str, float] = {}
        self.lane: dict[str, int] = {}
        self.speed: dict[str, float] = {}

    def _start_episode(self, seed):
        for i, a in enumerate(self.scenario.population.agents):
            self.x[a.name], self.speed[a.name] = 20.0 + 30.0 * i, 20.0
            self.lane[a.name] = a.start_lane if a.start_lane is not None else 0

    def _apply_commands(self, commands: dict[str, Command]):
        for agent, c in commands.items():
            self.lane[agent], self.speed[agent] = c.lane, c.speed

    def _simulate(self):
        for agent in self.agents:
            self.x[agent] += self.speedup * self.speed[agent] * self.scenario.timing.decision_period

    def _row(self, agent: str) -> np.ndarray:
        y = (self.scenario.lanes - 1 - self.lane[agent]) * self.scenario.network.lane_width
        return np.array([self.x[agent], y, self.speed[agent], 0.0])

    def _snapshot(self, agents):
        return {a: AgentState("alive", ego=self._row(a),
                              others=np.array([self._row(b) for b in self.agents
                                               if b != a]).reshape(-1, 4),
                              lane=self.lane[a], speed=self.speed[a],
                              forward_speed=self.speed[a])
                for a in agents}

    def _shutdown(self):
        pass

    def background(self) -> np.ndarray:
        return np.zeros((0, 3))

    def background_lanes(self) -> dict[str, int]:
        return {}


TOY = Simulator("toy", f"{__name__}:ToyEnv", ("speedup",), "a toy without traffic")


@pytest.fixture
def toy_simulator():
    register_simulator(TOY)
    yield TOY
    unregister_simulator(TOY.name)


def test_a_toy_simulator_is_one_record_and_its_class(toy_simulator):
    env = make_env("4lane", "toy", seed=0, speedup=2.0, duration=10)
    assert isinstance(env, ToyEnv) and env.speedup == 2.0
    parallel_api_test(env, num_cycles=30)
    obs, _ = env.reset(seed=0)
    x0 = env.x["agent_0"]
    env.step({a: 1 for a in env.agents})  # IDLE
    assert env.x["agent_0"] > x0  # it drives
    # Its option belongs to it: SUMO refuses it, naming the simulator that takes it.
    with pytest.raises(TypeError, match="speedup= applies to simulator='toy' only"):
        make_env("4lane", "sumo", speedup=2.0)
    view = SingleAgentEnv("4lane", "toy", duration=10)
    obs, _ = view.reset(seed=1)
    assert obs.shape == view.observation_space.shape
    view.close()


def test_every_list_of_simulators_reads_the_registry(toy_simulator, tmp_path, capsys):
    from sumo_grid.authoring import validate
    from sumo_grid.launch import UsageError, check, compose
    from sumo_grid.report.runs import simulators_in
    from sumo_grid.rollout.evaluation import env_overrides

    assert list(SIMULATORS) == ["sumo", "highway", "toy"]
    cfg = compose(["simulator=toy", f"out={tmp_path / 'run'}"])
    assert list(cfg.evaluate.simulators) == ["sumo", "highway", "toy"]
    assert check(cfg).name == "4lane"  # the command line accepts it
    with pytest.raises(UsageError, match="toy"):
        check(compose(["simulator=carla", f"out={tmp_path / 'run'}"]))
    assert env_overrides(cfg, "toy", duration=5.0) == {"duration": 5.0}  # no SUMO backend
    assert "backend" in env_overrides(cfg, "sumo")
    frame = pd.DataFrame({"simulator": ["toy", "carla", "sumo"]})
    assert simulators_in(frame) == ["sumo", "toy", "carla"]  # known ones in registry order
    assert validate(["4lane"]) == 0
    assert "sumo and highway and toy)" in capsys.readouterr().out


def test_the_simulator_records_match_their_classes():
    import inspect

    for sim in SIMULATORS.values():
        cls = sim.env_class()
        assert cls.simulator == sim.name
        params = [p for p in inspect.signature(cls.__init__).parameters
                  if p not in ("self", "scenario", "seed", "render_mode")]
        assert tuple(params) == sim.options, sim.name
        for name in ("background", "background_lanes"):  # the traffic contract
            assert getattr(cls, name) is not getattr(DrivingEnv, name), (sim.name, name)
