"""The multi-agent driving environment, independent of the simulator underneath.

A template-method ParallelEnv in the manner of highway-env's ``AbstractEnv.step``:
``_apply_commands -> _simulate -> _snapshot -> reward -> terminated/truncated -> infos``.
A simulator fills in only ``_start_episode``, ``_apply_commands``, ``_simulate``,
``_snapshot`` and ``_shutdown``; everything with a meaning comes from ``common``.
"""

from __future__ import annotations

import functools
from abc import abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sumo_grid.envs import common
from sumo_grid.envs.state import AgentState
from sumo_grid.scenario.model import Scenario

if TYPE_CHECKING:
    from sumo_grid.envs.render import Renderer


@dataclass
class Command:
    """What an agent's action asks its vehicle to do until the next decision."""

    lane: int
    """Target lane (scenario numbering)."""
    speed: float
    """Target speed (m/s) from the ladder."""
    lane_changed: bool
    speed_changed: bool


def traffic_seed(seed: int | None) -> list[int] | None:
    """Seed of the background layout's generator: a stream apart from the agents' one."""
    return None if seed is None else [int(seed), TRAFFIC_STREAM]


TRAFFIC_STREAM = 1
"""Second word of the background generator's seed (the agents' generator takes the seed)."""


class DrivingEnv(ParallelEnv):
    """Controlled vehicles with their own preferences among background traffic.

    ``reset(seed=s)`` makes the episode deterministic; ``reset()`` without a seed continues
    from the simulator's current state (the background traffic keeps flowing), which is
    deterministic too, given the seed of the first reset. Where vehicles start is
    ``placement``'s rule: ``np_random`` draws the agents' spots, ``traffic_rng`` the
    background laid out at t = 0 (both seeded from the reset's seed).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "name": "sumo_grid_v0", "render_modes": [], "render_fps": 1}
    simulator: str = ""

    def __init__(self, scenario: Scenario, seed: int | None = None,
                 render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not supported by the "
                             f"{self.simulator} environment; use one of "
                             f"{self.metadata['render_modes']}")
        self.scenario = scenario
        self.render_mode = render_mode
        self.possible_agents = list(scenario.agent_names)
        self.agents: list[str] = []
        self._specs = {a.name: a for a in scenario.population.agents}
        self._route_names = common.route_names(scenario)
        self._route_codes = {name: code for code, name in enumerate(self._route_names)}
        self._obs_space = common.observation_space(scenario)
        self._act_space = common.action_space()
        self._obs_spaces = {a: self._obs_space for a in self.possible_agents}
        self._act_spaces = {a: self._act_space for a in self.possible_agents}
        self.observer = common.KinematicsObserver(scenario)
        # The headway component is read from the observation after the step; a scenario
        # whose observation lacks presence/x/y/vx pays it 0 (the loader refuses a nonzero
        # headway coefficient there).
        self._headway = (common.HeadwayReader(scenario)
                         if set(common.HeadwayReader.FEATURES) <= set(scenario.observation.features)
                         else None)
        self.ladder = common.SpeedLadder(scenario.target_speeds)
        self._default_seed = seed
        self._seeded = False
        self.np_random = np.random.default_rng(seed)
        self.traffic_rng = np.random.default_rng(traffic_seed(seed))
        self._steps = 0
        self._started = False
        self._states: dict[str, AgentState] = {}
        self._target_index: dict[str, int] = {}
        self._last_obs: dict[str, np.ndarray] = {}

    @property
    def route_names(self) -> tuple[str, ...]:
        """The names of the infos' route codes: ``env.route_names[info["route"]]`` is the
        branch taken at the split, "" before it or without one (``common.route_names``)."""
        return self._route_names

    # PettingZoo requires the same space object on every call.
    def observation_space(self, agent: str) -> spaces.Box:
        """Kinematics observation space of ``agent``."""
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        """Meta-action space of ``agent``."""
        return self._act_spaces[agent]

    # --- the template ------------------------------------------------------------------

    def reset(self, seed: int | None = None, options: dict | None = None
              ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        """Start an episode; with ``seed`` (or the constructor's seed on the first reset)
        the simulation restarts from that seed, otherwise the traffic keeps flowing."""
        if seed is None and not self._seeded:
            seed = self._default_seed if self._default_seed is not None else 0
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
            self.traffic_rng = np.random.default_rng(traffic_seed(seed))
            self._seeded = True
        self._start_episode(seed)
        self._started = True
        self.agents = list(self.possible_agents)
        self._steps = 0
        start = self.ladder.index_of(self.scenario.population.initial_speed)
        self._target_index = {a: start for a in self.agents}
        self._states = self._snapshot(self.agents)
        observations = self._observe_all(self.agents)
        infos = {a: self._info(a, None, 0.0, 0.0, 0.0) for a in self.agents}
        return observations, infos

    def step(self, actions: dict[str, int]) -> tuple[dict, dict, dict, dict, dict]:
        """Advance one decision period; agents that crash or leave drop out of ``agents``.

        ``actions`` maps live agents to an integer action (a missing agent IDLEs; an agent
        that has finished is ignored). The whole step is checked before anything changes:
        a refused step (``ValueError``/``TypeError``) leaves every agent as it was.

        Before the first ``reset()`` it raises ``RuntimeError``. Once the episode is over
        (``agents`` empty: every agent terminated or truncated), PettingZoo's convention
        holds: a step reports on the live agents only, so it returns five empty dicts, and
        it simulates nothing (the clock stands until the next ``reset()``).
        """
        if not self._started:
            raise RuntimeError(f"step() before reset() on the {self.simulator} environment: "
                               "call reset() (or reset(seed=...)) first")
        if not self.agents:
            return {}, {}, {}, {}, {}
        valid = self._validate(actions)
        commands = self._commands(valid)
        self._apply_commands(commands)
        self._simulate()
        self._steps += 1
        live = list(self.agents)
        self._states.update(self._snapshot(live))
        truncate_all = self._steps >= self.scenario.timing.max_steps
        obs = self._observe_all(live)
        headway = self._headway_components(obs, live)
        rewards, terms, truncs, infos = {}, {}, {}, {}
        for agent, hw in zip(live, headway, strict=True):
            state = self._states[agent]
            crashed = state.status == "crashed"
            comps = common.reward_components(
                state.forward_speed, state.lane,
                common.on_preferred_route(state.route, self._specs[agent]), crashed,
                self._specs[agent], self.scenario.reward, float(hw))
            reward, general, specific = common.combine_reward(comps, self.scenario.reward)
            rewards[agent] = reward
            terms[agent] = crashed
            truncs[agent] = not crashed and (state.status == "left" or truncate_all)
            infos[agent] = self._info(agent, comps, reward, general, specific)
        self.agents = [a for a in live if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos

    def _headway_components(self, obs: dict[str, np.ndarray], agents: list[str]) -> np.ndarray:
        """The headway component of ``agents`` from their observations after the step, in
        one batch (a crash step's is zeroed by ``reward_components``)."""
        if self._headway is None or not agents:
            return np.zeros(len(agents))
        h = self._headway.headway_s(np.stack([obs[a] for a in agents]))
        return common.headway_component(h, self.scenario.reward.min_headway)

    def _validate(self, actions: dict[str, Any]) -> dict[str, int]:
        """Every live agent's action as an int in [0, n); refuse the step otherwise."""
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict of agent name -> action, got "
                            f"{type(actions).__name__}")
        unknown = sorted(set(actions) - set(self.possible_agents), key=str)
        if unknown:
            raise ValueError(f"actions for unknown agents {unknown}; the agents are "
                             f"{self.possible_agents}")
        n = self._act_space.n
        valid = {}
        for agent in self.agents:
            action = actions.get(agent, common.Action.IDLE)
            # bool is an int subclass and numpy floats/strings must not slip through int().
            if isinstance(action, bool | np.bool_) or not isinstance(
                    action, int | np.integer | np.ndarray) or (
                    isinstance(action, np.ndarray) and (action.shape != ()
                                                        or action.dtype.kind not in "iu")):
                raise TypeError(f"action {action!r} for {agent} is not an integer; give one "
                                f"of 0..{n - 1} ({', '.join(a.name for a in common.Action)})")
            value = int(action)
            if not 0 <= value < n:
                raise ValueError(f"action {value} for {agent} is not in 0..{n - 1} "
                                 f"({', '.join(a.name for a in common.Action)})")
            valid[agent] = value
        return valid

    def _commands(self, actions: dict[str, int]) -> dict[str, Command]:
        """Target lane and speed of every agent after its (validated) action."""
        commands = {}
        for agent, action in actions.items():
            state = self._states[agent]
            first, end = state.lane_range or (0, self.scenario.lanes)
            lane = common.lane_after(state.lane, action, end, first)
            old = self._target_index[agent]
            new = self.ladder.next_index(old, state.speed, action)
            self._target_index[agent] = new
            commands[agent] = Command(lane=lane, speed=self.ladder.speeds[new],
                                      lane_changed=lane != state.lane, speed_changed=new != old)
        return commands

    def _observe(self, agent: str) -> np.ndarray:
        return self._observe_all([agent])[agent]

    def _observe_all(self, agents: list[str]) -> dict[str, np.ndarray]:
        """Observations of ``agents``, those still driving computed in one pass."""
        alive = [a for a in agents if self._states[a].status == "alive"]
        if alive:
            states = [self._states[a] for a in alive]
            batch = self.observer.observe_many(np.array([s.ego for s in states]),
                                               [s.others for s in states])
            self._last_obs.update(zip(alive, batch, strict=True))
        # A vehicle that crashed or left has no state any more: repeat its last observation.
        return {a: self._last_obs[a] for a in agents}

    def _info(self, agent: str, comps: dict[str, float] | None, reward: float,
              general: float, specific: float) -> dict[str, Any]:
        """The agent's info: flat and numeric, so that array-minded clients (TorchRL's
        ``PettingZooWrapper``) take it as it is. ``rc_<name>``: each reward component
        (the recordings' column names); ``preferred_lane``: -1 for none; ``route`` and
        ``preferred_route``: integer codes whose names are ``route_names[code]``."""
        state = self._states[agent]
        spec = self._specs[agent]
        comps = comps or dict.fromkeys(common.REWARD_COMPONENTS, 0.0)
        return {
            **{f"rc_{k}": float(comps[k]) for k in common.REWARD_COMPONENTS},
            "general_reward": float(general),
            "specific_reward": float(specific),
            "reward": float(reward),
            "lane": int(state.lane),
            "preferred_lane": -1 if spec.preferred_lane is None else int(spec.preferred_lane),
            "route": self._route_codes[state.route],
            "preferred_route": self._route_codes[spec.preferred_route[0]
                                                 if spec.preferred_route else ""],
            "on_preferred_route": common.on_preferred_route(state.route, spec),
            "speed": float(state.speed),
            "crashed": state.status == "crashed",
            "left": state.status == "left",
            "step": self._steps,
        }

    def close(self) -> None:
        """End the simulation and free its resources."""
        self._shutdown()
        self._close_window()

    # --- what each simulator fills in --------------------------------------------------

    @classmethod
    def check_scenario(cls, scenario: Scenario) -> None:
        """Refuse (``ScenarioError``) a scenario this simulator cannot drive; the default
        accepts every scenario the loader accepts."""

    @abstractmethod
    def background(self) -> np.ndarray:
        """The traffic contract: (n, 3) rows of (lane, front position, speed) of every
        vehicle that is not an agent, as it is now (scenario lane numbering, metres along
        the population's route, m/s)."""

    @abstractmethod
    def background_lanes(self) -> dict[str, int]:
        """The traffic contract: the lane (scenario numbering) of every vehicle that is
        not an agent, by a vehicle id that is stable while the vehicle is on the road."""

    @abstractmethod
    def _start_episode(self, seed: int | None) -> None:
        """Restart (with ``seed``) or continue the simulation and place the agents."""

    @abstractmethod
    def _apply_commands(self, commands: dict[str, Command]) -> None:
        """Hand each live agent's target lane and speed to the simulator."""

    @abstractmethod
    def _simulate(self) -> None:
        """Advance the simulation by one decision period."""

    @abstractmethod
    def _snapshot(self, agents: list[str]) -> dict[str, AgentState]:
        """Read the state of ``agents`` once, after the decision period."""

    @abstractmethod
    def _shutdown(self) -> None:
        """Close the simulator (idempotent)."""

    # --- views for users and other modules: rendering, global state, public reads ------

    @functools.cached_property
    def renderer(self) -> Renderer:
        """The one renderer, shared by both simulators (``sumo_grid.envs.render``)."""
        from sumo_grid.envs.render import Renderer

        return Renderer(self.scenario)

    def render(self) -> np.ndarray | None:
        """Draw the road from the common state: an RGB frame (H x W x 3, uint8) with
        ``render_mode="rgb_array"``; with ``"human"`` the frame is shown in a window."""
        if self.render_mode is None:
            return None
        seconds = self._steps * self.scenario.timing.decision_period
        frame = self.renderer.frame(self._states, self.possible_agents,
                                    title=f"{self.simulator}  t = {seconds:.0f} s")
        if self.render_mode == "human":
            self.renderer.show(frame, fps=self.metadata["render_fps"])
            return None
        return frame

    def _close_window(self) -> None:
        if "renderer" in self.__dict__:
            self.renderer.close()

    @functools.cached_property
    def state_space(self) -> spaces.Box:
        """Space of ``state()``: every possible agent's observation, flattened, in order."""
        n = len(self.possible_agents)
        low = np.tile(self._obs_space.low.ravel(), n)
        high = np.tile(self._obs_space.high.ravel(), n)
        return spaces.Box(low, high, dtype=np.float32)

    def state(self) -> np.ndarray:
        """Global state for centralised critics, fixed size: the observations of all
        ``possible_agents`` concatenated (PettingZoo MPE's convention), zeros for an agent
        that is done."""
        size = self._obs_space.shape[0] * self._obs_space.shape[1]
        parts = [self._last_obs[a].ravel() if a in self.agents and a in self._last_obs
                 else np.zeros(size, np.float32) for a in self.possible_agents]
        return np.concatenate(parts).astype(np.float32, copy=False)

    def vehicle_state(self, agent: str) -> AgentState:
        """The agent's vehicle after the last decision, in the common frame (read-only:
        the environment keeps using this object)."""
        return self._states[agent]

    def gap_m(self, agent: str) -> float | None:
        """Bumper gap (m) to the agent's leader in its last observation (the one leader
        gap, ``common.HeadwayReader.gap_m``); ``None`` when none is seen or the agent is
        done."""
        if agent not in self.agents or agent not in self._last_obs:
            return None
        gap = float(common.HeadwayReader(self.scenario, common.HeadwayReader.GAP_FEATURES)
                    .gap_m(self._last_obs[agent][None])[0])
        return gap if np.isfinite(gap) else None
