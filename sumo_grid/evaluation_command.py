"""``sumo-grid evaluate POLICY... --scenario S --simulators sumo,highway``: your policy in
both simulators, on the same seeds, scored as the study scores its own.

A POLICY is a policy folder, an SB3 ``.zip`` (PPO, A2C, DQN) or ``module:function``
(``sumo_grid.policies.source``); each drives every controlled vehicle, and
``agent_0=P0 agent_1=P1 ...`` pairs make one team (every agent named). Every team runs
on the scenario's evaluation seeds (``seeding.evaluation_seeds``: the same in every
simulator) in each mode, through the study's recipe (``rollout.evaluation.evaluate_teams``:
the one runner, the one metrics module). Written to ``--out``:

- ``episodes.csv``: one row per vehicle-episode (team, mode, simulator, seed, agent, ...);
- ``table.{md,tex,csv}``: per team, mode, simulator and agent (and all agents pooled):
  return (the general reward normalised per step, as the study's tables), length, crash
  rate, mean speed, lane occupancy (SUMO numbering, 0 = rightmost) and its entropy;
- ``transfer.{md,tex,csv}``: the return in each simulator over the return in the first,
  with a paired bootstrap 95% interval over the seeds (``report.statistics``);
- ``summary.json``: the ``metrics.summarise`` figures behind the tables;
- with ``--video``, ``worst_<simulator>.gif``: the episode with the lowest return there,
  replayed through the same runner (same seed, same draws).
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sumo_grid.rollout.modes import MODES

# pandas is imported where the tables are built: the command line's error line imports
# this module for ``CommandError`` alone.
if TYPE_CHECKING:
    import pandas as pd

FIGURES = (("return", 1), ("length", 1), ("crash_rate", 2), ("mean_speed", 1))
"""The per vehicle-episode figures of the table, with their digits."""


class CommandError(ValueError):
    """A bad command line (the message names the argument and the fix)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one error line, not argparse's usage block
        raise CommandError(f"{message}. Fix: see sumo-grid evaluate --help")


def parser() -> argparse.ArgumentParser:
    """The command line of ``sumo-grid evaluate``."""
    p = _Parser(prog="sumo-grid evaluate",
                description="Evaluate policies in both simulators on the same seeds: tables "
                            "per agent and simulator, the transfer ratio, the worst episode.")
    p.add_argument("policies", nargs="+", metavar="POLICY",
                   help="a policy folder, an SB3 .zip (PPO, A2C, DQN) or module:function "
                        "(actions for a batch of observations); agent_0=POLICY ... pairs "
                        "make one team")
    p.add_argument("--scenario", default="4lane", help="shipped name or scenario XML")
    p.add_argument("--simulators", default="sumo,highway",
                   help="comma-separated, the first is the transfer ratio's reference")
    p.add_argument("--episodes", type=int, default=20, help="evaluation seeds (default 20)")
    p.add_argument("--modes", default=",".join(MODES),
                   help="greedy (most likely action), sampled (a draw), or both")
    p.add_argument("--seed", type=int, default=0, help="run seed of the evaluation seeds")
    p.add_argument("--duration", type=float, default=None,
                   help="episode length in seconds (default: the scenario's)")
    p.add_argument("--agents", type=int, default=None,
                   help="control only the scenario's first N agents (1: the Gymnasium id's "
                        "view, one vehicle among the traffic)")
    p.add_argument("--workers", type=int, default=1,
                   help="environment processes per simulator (1: in this process)")
    p.add_argument("--out", type=Path, default=Path("evaluation"), help="output folder")
    p.add_argument("--video", action="store_true",
                   help="also write the worst episode of each simulator as a GIF")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar (default: only on a terminal)")
    return p


@dataclass(frozen=True)
class Request:
    """A checked command line."""

    teams: dict[str, dict[str, Any]]
    """Team name -> agent -> policy."""
    scenario: Any
    simulators: list[str]
    seeds: list[int]
    modes: list[str]
    overrides: dict[str, Any]
    workers: int
    out: Path
    video: bool
    progress: bool


def _choices(text: str, allowed: Sequence[str], what: str) -> list[str]:
    chosen = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in chosen if c not in allowed]
    if not chosen or bad or len(set(chosen)) != len(chosen):
        raise CommandError(f"--{what} {text}: name each of {', '.join(allowed)} at most once, "
                           f"at least one. Fix: --{what} {','.join(allowed)}")
    return chosen


def _name(text: str) -> str:
    """A team's name in the tables: the argument as given (a trailing slash dropped), so
    that policy folders of the same name in different runs stay apart."""
    return text.rstrip("/") or text


def teams_of(texts: list[str], scenario: Any) -> dict[str, dict[str, Any]]:
    """Team name -> agent -> policy: a plain POLICY drives every agent; ``agent=POLICY``
    pairs make one team named ``team``, which must name every agent."""
    from sumo_grid.envs import common
    from sumo_grid.policies.source import load_source

    obs_space, act_space = common.observation_space(scenario), common.action_space()
    agents = list(scenario.agent_names)
    loaded: dict[str, Any] = {}

    def load(text: str) -> Any:
        if text not in loaded:  # one object per source: the runner batches its agents
            loaded[text] = load_source(text, obs_space, act_space)
        return loaded[text]

    teams: dict[str, dict[str, Any]] = {}
    pairs: dict[str, Any] = {}
    for text in texts:
        agent, sep, source = text.partition("=")
        if sep and re.fullmatch(r"[A-Za-z_]\w*", agent) and not Path(text).exists():
            if agent not in agents:
                raise CommandError(f"{text}: {scenario.name} has no agent {agent!r}. Fix: name "
                                   f"its agents, {', '.join(agents)}")
            pairs[agent] = load(source)
            continue
        name = _name(text)
        if name in teams:
            raise CommandError(f"{text}: given twice. Fix: give each policy once")
        teams[name] = dict.fromkeys(agents, load(text))
    if pairs:
        missing = [a for a in agents if a not in pairs]
        if missing:
            raise CommandError(f"the team names no policy for {', '.join(missing)}. Fix: add "
                               f"{missing[0]}=POLICY (every agent of {scenario.name} needs one)")
        teams["team"] = {a: pairs[a] for a in agents}
    return teams


def request(argv: list[str]) -> Request:
    """Parse and check ``argv``; every problem is a one-line ``ValueError`` (or the
    loader's ``ScenarioError``) naming the fix, before any simulation starts."""
    from sumo_grid.console import show_progress
    from sumo_grid.envs import SIMULATORS
    from sumo_grid.scenario import ScenarioError, load_scenario
    from sumo_grid.seeding import evaluation_seeds

    args = parser().parse_args(argv)
    if args.episodes < 1 or args.workers < 1:
        raise CommandError(f"--episodes {args.episodes} --workers {args.workers}: both must be "
                           ">= 1. Fix: --episodes 20 --workers 1")
    simulators = _choices(args.simulators, SIMULATORS, "simulators")
    modes = [m for m in MODES if m in _choices(args.modes, MODES, "modes")]
    overrides: dict[str, Any] = {}
    if args.duration is not None:
        overrides["duration"] = args.duration
    if args.agents is not None:
        overrides["agents"] = args.agents
    try:
        scenario = load_scenario(args.scenario).with_overrides(**overrides)
    except (TypeError, ValueError) as err:
        if isinstance(err, ScenarioError):
            raise
        raise CommandError(f"{err}. Fix: see sumo-grid evaluate --help") from None
    if "highway" in simulators:
        from sumo_grid.envs.twin_network import check_representable

        check_representable(scenario)
    return Request(teams_of(args.policies, scenario), scenario, simulators,
                   evaluation_seeds(args.seed, args.episodes), modes, overrides,
                   args.workers, args.out, args.video, show_progress(args.progress))


def _pool(req: Request, simulator: str) -> Any:
    """The environments one simulator's episodes run in: this process's, or workers'."""
    from sumo_grid.envs import make_env
    from sumo_grid.envs.pool import EnvPool, EnvSpec
    from sumo_grid.rollout.runner import LocalPool

    if req.workers == 1:
        return LocalPool(make_env(req.scenario, simulator))  # overrides already applied
    return EnvPool(EnvSpec(str(req.scenario.path), simulator, dict(req.overrides)),
                   req.workers)


def _close(pool: Any) -> None:
    (pool.env if hasattr(pool, "env") else pool).close()


def evaluate(req: Request) -> pd.DataFrame:
    """Every team in every simulator and mode: the vehicle-episodes, with ``team``,
    ``mode`` and ``simulator`` columns."""
    import pandas as pd
    from tqdm import tqdm

    from sumo_grid.data.schema import EPISODE_KEYS
    from sumo_grid.rollout.evaluation import evaluate_teams
    from sumo_grid.rollout.modes import is_greedy

    total = len(req.simulators) * len(req.modes) * len(req.teams) * len(req.seeds)
    frames = []
    with tqdm(total=total, desc="evaluate", unit="ep", disable=not req.progress) as bar:
        for sim in req.simulators:
            bar.set_postfix_str(sim)
            pool = _pool(req, sim)
            try:
                for mode in req.modes:
                    _, episodes = evaluate_teams(pool, req.teams, req.seeds,
                                                 deterministic=is_greedy(mode),
                                                 on_episode=bar.update)
                    frames.append(episodes.rename(columns={"policy": "team"}).assign(
                        mode=mode, simulator=sim))
            finally:
                _close(pool)
    episodes = pd.concat(frames, ignore_index=True)
    first = ["team", "mode", "simulator", *EPISODE_KEYS]
    return episodes[first + [c for c in episodes.columns if c not in first]]


def summaries(episodes: pd.DataFrame, scenario: Any) -> dict[str, Any]:
    """``metrics.summarise`` per team, mode, simulator and agent (``all``: pooled, where
    there are several)."""
    from sumo_grid.rollout import metrics

    out: dict[str, Any] = {}
    for (team, mode, sim), g in episodes.groupby(["team", "mode", "simulator"], sort=False):
        here = out.setdefault(team, {}).setdefault(mode, {}).setdefault(sim, {})
        if g["agent"].nunique() > 1:  # one agent: its own row says it all
            here["all"] = metrics.summarise(g, scenario)
        for agent, mine in g.groupby("agent", sort=True):
            here[str(agent)] = metrics.summarise(mine, scenario)
    return out


def agent_table(summary: dict[str, Any], lanes: int) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(display, numbers): one row per team, mode, simulator and agent."""
    import pandas as pd

    from sumo_grid.rollout.metrics import format_figure, format_pm

    rows, numbers = [], []
    for team, by_mode in summary.items():
        for mode, by_sim in by_mode.items():
            for sim, by_agent in by_sim.items():
                for agent, s in by_agent.items():
                    occ = s["lane_occupancy_sumo"]
                    row = {"team": team, "mode": mode, "simulator": sim, "agent": agent,
                           "episodes": s["vehicle_episodes"]}
                    num = dict(row)
                    for fig, digits in FIGURES:
                        row[fig.replace("_", " ")] = format_figure(s[fig], digits)
                        num |= {fig: s[fig]["mean"], f"{fig}_se": s[fig]["se"],
                                f"{fig}_low": s[fig]["ci95"][0],
                                f"{fig}_high": s[fig]["ci95"][1]}
                    row |= {f"lane {k}": format_pm(occ[k], None, 2) for k in range(lanes)}
                    row["entropy (bits)"] = format_pm(s["entropy_bits"]["mean"], None, 2)
                    num |= {f"lane_{k}": occ[k] for k in range(lanes)}
                    num |= {"entropy_bits": s["entropy_bits"]["mean"],
                            "entropy_bits_low": s["entropy_bits"]["ci95"][0],
                            "entropy_bits_high": s["entropy_bits"]["ci95"][1]}
                    rows.append(row)
                    numbers.append(num)
    return pd.DataFrame(rows), pd.DataFrame(numbers)


def transfer_table(episodes: pd.DataFrame, simulators: list[str]
                   ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(display, numbers): per team and mode, each simulator's mean return over the first
    simulator's, with a paired bootstrap interval over the seeds (an episode's return is
    the mean over its vehicles)."""
    import pandas as pd

    from sumo_grid.report.statistics import ratio_across

    home = simulators[0]
    per_seed = episodes.groupby(["team", "mode", "simulator", "seed"])["return"].mean()
    rows, numbers = [], []
    for (team, mode), g in per_seed.groupby(level=["team", "mode"], sort=False):
        base = g.xs(home, level="simulator").droplevel(["team", "mode"])
        for sim in simulators[1:]:
            there = g.xs(sim, level="simulator").droplevel(["team", "mode"])
            seeds = base.index.intersection(there.index)
            e = ratio_across(there[seeds].to_numpy(), base[seeds].to_numpy())
            interval = ("" if e.low is None or e.high is None
                        else f" [{e.low:.2f}, {e.high:.2f}]")
            rows.append({"team": team, "mode": mode, "ratio": f"{sim} / {home}",
                         f"return in {home}": f"{base[seeds].mean():.1f}",
                         "return there": f"{there[seeds].mean():.1f}",
                         "transfer ratio [95% interval]":
                             "-" if e.mean is None else f"{e.mean:.2f}{interval}",
                         "seeds": len(seeds)})
            numbers.append({"team": team, "mode": mode, "reference": home, "simulator": sim,
                            "reference_return": float(base[seeds].mean()),
                            "return": float(there[seeds].mean()), "ratio": e.mean,
                            "ratio_low": e.low, "ratio_high": e.high, "seeds": len(seeds)})
    return pd.DataFrame(rows), pd.DataFrame(numbers)


def worst_episodes(episodes: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """Per simulator, the (team, mode, seed) whose episode has the lowest return (the mean
    over its vehicles; the first in table order on a tie)."""
    per = episodes.groupby(["simulator", "team", "mode", "seed"], sort=False)["return"].mean()
    out = {}
    for sim, g in per.groupby(level="simulator", sort=False):
        _, team, mode, seed = g.idxmin()
        out[str(sim)] = {"team": team, "mode": mode, "seed": int(seed),
                         "return": float(g.min())}
    return out


def film(req: Request, worst: dict[str, dict[str, Any]]) -> dict[str, str]:
    """``worst_<simulator>.gif`` of each simulator's worst episode; file names."""
    from sumo_grid.envs import make_env
    from sumo_grid.rollout.modes import is_greedy
    from sumo_grid.rollout.video import record_video

    written = {}
    for sim, w in worst.items():
        env = make_env(req.scenario, sim, render_mode="rgb_array")
        try:
            path = record_video(env, req.teams[w["team"]], w["seed"],
                                req.out / f"worst_{sim}.gif",
                                deterministic=is_greedy(w["mode"]))
        finally:
            env.close()
        written[sim] = path.name
    return written


def write(req: Request, episodes: pd.DataFrame) -> dict[str, Any]:
    """The tables, the episodes and the summary into ``req.out``; returns the summary."""
    from sumo_grid.atomic import write_json_atomic, write_text_atomic
    from sumo_grid.provenance import provenance_line
    from sumo_grid.report.tables import write_table

    req.out.mkdir(parents=True, exist_ok=True)
    scenario = req.scenario
    summary = summaries(episodes, scenario)
    seeds = f"seeds {req.seeds[0]}..{req.seeds[-1]} ({len(req.seeds)})"
    caption = (f"<!-- {provenance_line()} -->\n{scenario.name} v{scenario.version}, {seeds} "
               "in every simulator; mean ± s.e. over vehicle-episodes; return: the general "
               "reward normalised per step onto [0, 1]; lanes in SUMO numbering (0 = "
               "rightmost), pooled per step; entropy in bits.")
    display, numbers = agent_table(summary, scenario.lanes)
    write_table(display, numbers, req.out, "table", caption)
    written = {"table": "table.md"}
    if len(req.simulators) > 1:
        display, numbers = transfer_table(episodes, req.simulators)
        write_table(display, numbers, req.out, "transfer",
                    f"Transfer ratio: mean return in each simulator over "
                    f"{req.simulators[0]}'s on the same {seeds}; 95% paired bootstrap "
                    "interval over the seeds.")
        written["transfer"] = "transfer.md"
    write_text_atomic(req.out / "episodes.csv", episodes.to_csv(index=False))
    worst = worst_episodes(episodes)
    videos = film(req, worst) if req.video else {}
    result = {"scenario": {"name": scenario.name, "version": scenario.version},
              "simulators": req.simulators, "modes": req.modes, "seeds": req.seeds,
              "overrides": req.overrides, "teams": list(req.teams), "figures": summary,
              "worst": worst, "videos": videos, "files": written}
    write_json_atomic(req.out / "summary.json", json.loads(json.dumps(result, default=str)))
    return result


def main(argv: list[str]) -> int:
    """``sumo-grid evaluate ...``: evaluate, write, print the tables; 0 on success (errors
    are raised for the CLI's one ``error:`` line)."""
    req = request(argv)
    episodes = evaluate(req)
    result = write(req, episodes)
    for name in result["files"].values():
        print((req.out / name).read_text().split("\n", 1)[1].strip())
        print()
    for sim, w in result["worst"].items():
        video = f" -> {req.out / result['videos'][sim]}" if sim in result["videos"] else ""
        print(f"worst episode in {sim}: {w['team']} ({w['mode']}), seed {w['seed']}, "
              f"return {w['return']:.1f}{video}")
    print(f"wrote {req.out}")
    return 0


__all__ = ["CommandError", "Request", "agent_table", "evaluate", "main", "parser", "request",
           "summaries", "teams_of", "transfer_table", "worst_episodes"]
