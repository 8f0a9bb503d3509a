"""KL-control fine-tuning: PPO on a task reward plus beta * (log pi_prior - log pi).

The GRID paper fine-tunes each generalist to a preference nobody demonstrated (the
scenario's held-out lane) with KL-control: the per-step reward is

    r_t = R_task(s_t, a_t) + beta * (log pi_prior(a_t | s_t) - log pi(a_t | s_t)),

the prior frozen (``load_policy``), the fine-tuned policy initialised from it. The term is
added to the rollout rewards before returns and advantages are computed (in SB3 terms: to
``rollout_buffer.rewards`` before ``compute_returns_and_advantage``), through the training
loop's one relabelling hook (``sumo_grid.rl.training``). ``log pi`` is the behaviour
policy's, i.e. the weights that collected the rollout. With beta = 0 (or no prior) the hook
returns the task reward unchanged, so the update is plain PPO's.

The fine-tuning task (``HeldOutLane``): the speed and collision rewards are withdrawn and
each step pays 1 when the agent is in the held-out lane after the step, else 0,
unnormalised: the steps the evaluation's held-out-lane occupancy (``held_out_abs``)
counts, by the same rule (``common.in_lane``: a crash step counts in the lane the car
was in), so the task pays what it is scored on. beta's
meaning depends on that scale: with beta = 0.05 a step's KL term equals the task reward
when log pi_prior - log pi = 20. Evaluation scores the fine-tuned policies on the
ground-truth general reward plus the held-out-lane occupancy, i.e. adds the general
reward back.

The Right Specialist learns from scratch on the true general reward plus the held-out
lane preference (``GeneralPlusHeldOutLane``), with no prior.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sumo_grid.envs import common
from sumo_grid.envs.common import reward_span
from sumo_grid.rl.trajectory import RolloutBatch

TaskReward = Callable[[RolloutBatch], np.ndarray]


def kl_bonus(prior_log_probs: np.ndarray, log_probs: np.ndarray, beta: float) -> np.ndarray:
    """beta * (log pi_prior(a|s) - log pi(a|s)) per row, float64."""
    return float(beta) * (np.asarray(prior_log_probs, dtype=np.float64)
                          - np.asarray(log_probs, dtype=np.float64))


def lane_component(batch: RolloutBatch, lane: int) -> np.ndarray:
    """The lane-preference component an agent preferring ``lane`` would have been paid:
    1.0 in ``lane`` after the step, 0.0 elsewhere and on a crash step (the reward's
    crash-step rule, ``common.crash_components``)."""
    crashed = np.asarray(batch.components["collision"], dtype=np.float64) > 0
    return np.where(crashed, common.crash_components()["lane_preference"],
                    common.in_lane(batch.lane, lane))


class HeldOutLane:
    """The fine-tuning task reward: 1 in the held-out lane, else 0 (unnormalised)."""

    def __init__(self, lane: int) -> None:
        self.lane = int(lane)

    def __call__(self, batch: RolloutBatch) -> np.ndarray:
        return common.in_lane(batch.lane, self.lane)


class GeneralPlusHeldOutLane:
    """The Right Specialist's reward: the environment's true general reward plus
    ``coefficient`` in the held-out lane (the scenario's lane-preference weight, in the
    same units as the general part, so it is the reward an agent preferring that lane
    would have had)."""

    def __init__(self, lane: int, coefficient: float) -> None:
        self.lane, self.coefficient = int(lane), float(coefficient)

    def __call__(self, batch: RolloutBatch) -> np.ndarray:
        general = np.asarray(batch.general_reward, dtype=np.float64)
        return general + self.coefficient * lane_component(batch, self.lane)


def lane_coefficient(scenario: Any) -> float:
    """The lane-preference weight in the units of the scenario's general reward (divided
    by the normalisation span when the scenario normalises its reward)."""
    r = scenario.reward
    if not r.normalize:
        return float(r.lane_preference)
    lo, hi = reward_span(r)
    return float(r.lane_preference / (hi - lo))


class KLControl:
    """The relabelling hook of KL-control: ``task(batch) + beta * (log prior - log pi)``.

    ``prior``: anything with ``log_prob(obs, actions) -> (T,)`` (a ``NeuralPolicy``), or
    None for no KL term (the Right Specialist). Called as ``hook(learner, batch)``.
    """

    def __init__(self, task: TaskReward, prior: Any | None = None, beta: float = 0.0
                 ) -> None:
        if beta < 0:
            raise ValueError(f"KL-control needs beta >= 0, got {beta}")
        self.task, self.prior, self.beta = task, prior, float(beta)
        self.last: dict[str, float] = {}

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        rewards = np.asarray(self.task(batch), dtype=np.float64)
        self.last = {"task_reward": float(rewards.mean()) if len(rewards) else 0.0}
        if self.prior is None or self.beta == 0.0:
            return rewards
        bonus = kl_bonus(self.prior.log_prob(batch.obs, batch.actions), batch.log_probs,
                         self.beta)
        # -mean(bonus)/beta estimates KL(pi || prior) on the behaviour policy's samples.
        self.last |= {"kl_term": float(bonus.mean()),
                      "kl_estimate": float(-bonus.mean() / self.beta)}
        return rewards + bonus
