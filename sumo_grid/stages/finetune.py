"""Stage ``finetune``: KL-control fine-tuning of each prior to the held-out lane, and the
Right Specialist from scratch, all with the same step budget (the GRID paper's Table 2).

Priors: ``grid`` (the GRID generalist), ``bc`` and ``airl`` (the baselines), ``wrong``
(the Wrong Specialist: an expert on the paper's lane 0, the leftmost lane; the IPPO agent
preferring that lane when it passes the expert bar, otherwise trained here from scratch on
the true general reward plus that lane's preference). Each is fine-tuned with
``sumo_grid.rl.kl_control``: the task pays 1 per step in the held-out lane (speed and
collision rewards withdrawn), plus beta * (log pi_prior - log pi), with the paper's
per-prior beta and learning rate. ``right`` learns from scratch on the true general
reward plus the held-out lane preference. One policy drives every controlled vehicle.

Writes ``finetune/<name>/policy/`` for each (and ``finetune/wrong_prior/policy/``, the
Wrong Specialist's prior, when it is trained here), ``curves.csv`` and ``curves.png`` (held-out
lane absolute occupancy and ground-truth general return against env steps, on fixed
evaluation seeds every ``curve_every`` updates; also in each training folder's
TensorBoard under ``hook/``) and ``table.md`` (the final policies on the run's evaluation
seeds, the general reward added back).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from sumo_grid.atomic import write_text_atomic
from sumo_grid.envs.pool import EnvPool
from sumo_grid.pipeline import StageContext, held_print, stage
from sumo_grid.policies.folder import load_policy
from sumo_grid.policies.team import LearnerMap, load_team
from sumo_grid.report.figures import curve_rows
from sumo_grid.report.tables import publish_tables
from sumo_grid.rl import training
from sumo_grid.rl.kl_control import GeneralPlusHeldOutLane, HeldOutLane, KLControl, lane_coefficient
from sumo_grid.rl.ppo_settings import env_steps, ppo_settings
from sumo_grid.rl.resume import run_key
from sumo_grid.rl.trajectory import RolloutBatch
from sumo_grid.rollout import SB3Policy, builtin_team, metrics
from sumo_grid.rollout.evaluation import (
    env_spec,
    eval_duration,
    eval_seeds,
    evaluate_run,
    evaluate_teams,
    team_episodes,
    team_of,
)
from sumo_grid.rollout.modes import eval_deterministic
from sumo_grid.seeding import evaluation_seeds
from sumo_grid.stages.demonstrators import ippo_off
from sumo_grid.study.layout import RunLayout
from sumo_grid.study.methods import METHODS, Method, by_finetune_key, of_kind

WRONG_PRIOR = "finetune/wrong_prior"
"""The method record of the Wrong Specialist's prior when this stage trains it."""
CURVE_SEED_SALT = 7
"""Curve seeds are evaluation seeds of a shifted run seed: fixed, and apart from the
final evaluation's."""


class CurveHook:
    """Wraps a reward hook; after every ``every`` updates (and before the first, when the
    initial policy is known) evaluates the live policy on fixed seeds."""

    def __init__(self, reward: Any, pool: Any, scenario: Any, seeds: list[int], every: int,
                 steps_per_update: int, deterministic: bool, initial: Any | None) -> None:
        self.reward, self.pool, self.scenario, self.seeds = reward, pool, scenario, seeds
        self.every, self.steps_per_update = max(1, int(every)), int(steps_per_update)
        self.deterministic, self.initial = deterministic, initial
        self.rows: list[dict[str, float]] = []

    def point(self, update: int, policy: Any) -> dict[str, float]:
        """One curve point: held-out-lane absolute occupancy and general return."""
        eps = team_episodes(self.pool, team_of(policy, self.pool.possible_agents), self.seeds,
                            deterministic=self.deterministic)
        row = {"update": update, "env_steps": update * self.steps_per_update,
               "held_out_abs": float(eps["held_out_abs"].mean()),
               "held_out_abs_se": metrics.standard_error(eps["held_out_abs"].to_numpy()),
               "return": float(eps["return"].mean()),
               "return_se": metrics.standard_error(eps["return"].to_numpy())}
        self.rows.append(row)
        return row

    def __call__(self, learner: str, batch: RolloutBatch) -> np.ndarray:
        if self.initial is not None and not self.rows:
            self.point(0, self.initial)
        return self.reward(learner, batch)

    def after_update(self, update: int, batches: dict, policies: dict[str, Any]
                     ) -> dict[str, float]:
        """Scalars for TensorBoard: the task/KL figures, and the curve point when due."""
        out = dict(getattr(self.reward, "last", {}))
        if update % self.every == 0:
            (policy,) = policies.values()
            row = self.point(update, SB3Policy(policy))
            out |= {"curve/held_out_abs": row["held_out_abs"], "curve/return": row["return"]}
        return out

    def state_dict(self) -> dict[str, Any]:
        """The curve so far (kept across a resumed run)."""
        return {"rows": [dict(r) for r in self.rows]}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue a saved curve."""
        self.rows = [dict(r) for r in state["rows"]]


def leftmost_lane(scenario: Any) -> int:
    """The paper's lane 0 (highway-env's leftmost) in scenario numbering."""
    return scenario.lanes - 1


def ippo_wrong_expert(ctx: StageContext, pool: Any, scenario: Any, lane: int,
                      deterministic: bool) -> tuple[Any | None, dict[str, Any]]:
    """The IPPO agent preferring ``lane`` if it passes the expert bar
    (``metrics.EXPERT_BAR``), and the figures."""
    off = ippo_off(ctx.cfg)  # the drivers: a rule has no action distribution to be a prior
    if off:
        return None, {"ippo_agent": None, "reason": off}
    prefers = [a.name for a in scenario.population.agents if a.preferred_lane == lane]
    if not prefers:
        return None, {"ippo_agent": None, "reason": f"no IPPO agent prefers lane {lane}"}
    agent = prefers[0]
    demos = load_team(ctx.run_dir)
    teams = {"ippo": demos, "random": builtin_team("random", scenario)}
    _, eps = evaluate_teams(pool, teams, eval_seeds(ctx.cfg), deterministic=deterministic)
    figures = {}
    for name in teams:
        g = eps[(eps["policy"] == name) & (eps["agent"] == agent)]
        figures[name] = {"own_lane": metrics.own_lane_share(g, lane),
                         "crash_rate": float(g["crashed"].mean()),
                         "mean_speed": float(g["mean_speed"].mean())}
    ours = figures["ippo"]
    passed = metrics.expert_checks(ours["own_lane"], ours["crash_rate"], ours["mean_speed"],
                                   figures["random"]["mean_speed"])["expert"]
    info = {"ippo_agent": agent, "figures": figures, "expert": passed}
    return (demos[agent] if passed else None), info


@stage("finetune", inputs=("scenario", "simulator", "backend", "seed", "ippo", "finetune",
                           "evaluate"), after=("ippo", "generalist", "baselines"))
def run(ctx: StageContext) -> dict[str, Any]:
    """Fine-tune every available prior and train the Right Specialist; curves and table."""
    cfg, fcfg = ctx.cfg, ctx.cfg.finetune
    layout = RunLayout(ctx.run_dir)
    names = [str(n) for n in fcfg.policies]
    keys = [m.finetune_key for m in of_kind("finetune") if m.finetune_key]
    unknown = sorted(set(names) - set(keys))
    if unknown:
        raise ValueError(f"finetune.policies: unknown {unknown}; choose from {', '.join(keys)}")
    records: dict[str, Method] = {n: by_finetune_key(n) for n in names}
    n_envs = training.n_processes(cfg.ippo.n_envs)
    # Priors that another stage trained (a generalist); the Wrong Specialist's is found or
    # trained below, the Right Specialist has none.
    priors_at = {n: layout.policy(m.prior) for n, m in records.items()
                 if m.prior is not None and METHODS[m.prior].kind == "generalist"}
    upstream = "".join(held_print(cfg, layout, s) for s in ("ippo", "generalist", "baselines"))
    out: dict[str, Any] = {"policies": {}, "skipped": {}}
    curves: list[pd.DataFrame] = []
    with EnvPool(env_spec(cfg, eval_duration(cfg)), n_envs) as pool:
        scenario, agents = pool.scenario, list(pool.possible_agents)
        held = scenario.held_out_lane
        if held is None:
            raise ValueError(f"scenario {scenario.name} has no <finetune held_out_lane=...>; "
                             "fine-tuning needs a held-out lane")
        curve_seeds = evaluation_seeds(int(cfg.seed) + CURVE_SEED_SALT,
                                       int(fcfg.curve_episodes))
        deterministic = eval_deterministic(cfg)
        priors: dict[str, Any] = {n: load_policy(p) for n, p in priors_at.items()
                                  if p.exists()}  # exists: loads or fails the stage
        if "wrong" in names:
            wrong_lane = leftmost_lane(scenario) if fcfg.wrong_lane is None \
                else int(fcfg.wrong_lane)
            expert, info = ippo_wrong_expert(ctx, pool, scenario, wrong_lane, deterministic)
            if expert is None:
                base = ppo_settings(cfg.ippo, fcfg.ppo, learners="shared",
                                    updates=int(fcfg.wrong_updates))
                folder = layout.method_dir(WRONG_PRIOR)
                summary = training.train(
                    base, pool, folder / "training", seed=int(cfg.seed) + 1,
                    key=run_key(cfg, base, upstream + f"wrong{wrong_lane}"),
                    learners=LearnerMap.shared(agents, "wrong"),
                    relabel=KLControl(GeneralPlusHeldOutLane(wrong_lane,
                                                             lane_coefficient(scenario))),
                    trainer="wrong_prior", progress=bool(cfg.progress),
                    policy_dirs={"wrong": layout.policy(WRONG_PRIOR)})
                expert = load_policy(layout.policy(WRONG_PRIOR))
                info |= {"trained": True, "lane": wrong_lane, "training": summary}
            else:
                info |= {"trained": False, "lane": wrong_lane}
            priors["wrong"] = expert
            out["wrong_prior"] = info
        for name in names:
            method = records[name]
            if method.prior is not None and name not in priors:
                out["skipped"][name] = f"no prior at {priors_at.get(name)}"
                continue
            prior = priors.get(name)
            if method.prior is None:
                lr, beta = float(fcfg.right_learning_rate), 0.0
                task = GeneralPlusHeldOutLane(held, lane_coefficient(scenario))
            else:
                lr, beta = float(fcfg[name].learning_rate), float(fcfg[name].beta)
                task = HeldOutLane(held)
            ppo = ppo_settings(cfg.ippo, fcfg.ppo, learners="shared", learning_rate=lr)
            hook = CurveHook(KLControl(task, prior if beta > 0 else None, beta), pool,
                             scenario, curve_seeds, int(fcfg.curve_every),
                             int(ppo.n_steps) * n_envs, deterministic, prior)
            summary = training.train(
                ppo, pool, layout.method_dir(method) / "training", seed=int(cfg.seed),
                key=run_key(cfg, ppo, upstream + name + str(beta)),
                learners=LearnerMap.shared(agents, name), relabel=hook,
                init={name: prior} if prior is not None else None, trainer="finetune",
                progress=bool(cfg.progress), policy_dirs={name: layout.policy(method)})
            curves.append(pd.DataFrame(hook.rows).assign(policy=name))
            out["policies"][name] = {"beta": beta, "learning_rate": lr,
                                     "env_steps": summary["env_steps"],
                                     "seconds": summary["seconds"],
                                     "policy": layout.relative(layout.policy(method))}
        trained = {records[n].label: load_policy(layout.policy(records[n]))
                   for n in out["policies"]}
        summaries, episodes, _, seeds = evaluate_run(
            cfg, lambda pool: {label: team_of(p, agents) for label, p in trained.items()},
            pool)
    frame = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame()
    write_text_atomic(layout.finetune_curves, frame.to_csv(index=False))
    if len(frame):
        curve_rows([(f"Fine-tuning to the held-out lane (SUMO lane {held}), "
                     f"{cfg.scenario} ({cfg.simulator})", frame)],
                   layout.finetune_curves.with_suffix(".png"))
    budget = env_steps(ppo_settings(cfg.ippo, fcfg.ppo), n_envs)
    caption = (f"After fine-tuning to the held-out lane (SUMO lane {held}, the paper's "
               f"lane {scenario.lanes - 1 - held}), {cfg.scenario} ({cfg.simulator}), "
               f"{budget} env steps each, {len(seeds)} evaluation seeds, every controlled "
               f"vehicle driven by the policy; return = ground-truth general reward "
               f"normalised to [0, 1] per step; held-out lane abs. = steps in that lane / "
               f"maximum steps; mean ± s.e. over vehicle-episodes")
    publish_tables(ctx.dir, summaries, episodes, scenario.lanes, caption, held_out=True)
    ranking = sorted(summaries, key=lambda k: -(summaries[k]["held_out_abs"]["mean"] or 0.0))
    return out | {"evaluation": summaries, "eval_seeds": seeds, "curve_seeds": curve_seeds,
                  "env_steps_each": budget, "held_out_lane": held,
                  "ranking_by_held_out_abs": ranking}


