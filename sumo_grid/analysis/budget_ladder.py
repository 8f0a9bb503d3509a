"""The budget ladder: at which budget do the paper's claims stop changing their verdicts?

Each axis of the study's budget (``AXES``: recorded episodes, generalist PPO updates,
fine-tuning updates, BC demonstrations, AIRL updates, and two controls: fine-tuning with
one learning rate and beta for every prior, AIRL with an absorbing state) is climbed from
a base run (the default budget) in rungs, multiples of the base's value of the axis'
config keys::

    python -m sumo_grid.analysis.budget_ladder --scenario 4lane_paper --simulator sumo \\
        --seed 0 --rungs 1,4,16 --out docs/results/budget_ladder.md \\
        record.demonstrators=drivers

A rung is a run folder (``--ladder-dir``, ``<base>-<axis>-x<k>``) made by the pipeline
(``launch.run``, the command line's own): before it runs, the base run's finished stages
whose fingerprint the rung does not change are copied into it, so the pipeline reruns
only the stages the axis changes and those after them (``pipeline``: a stage's
fingerprint hashes the config sections it reads and its upstream fingerprints). A rung
of the generalist axis also starts from the generalist trainings of the rung below
(``continue_training``) and continues them to its own number of updates: the same weights
as training from scratch, for the cost of the extra updates only. Rung 1
of a budget axis is the base run itself. A rung whose bundle matches its configuration
(its run folder's, or ``--bundles``') is read, not rerun, so an interrupted ladder
resumes; with ``--bundles`` every rung's bundle, and the base's, is copied there, and the
page can be made again from that folder alone.

Every rung is read through its bundle by the cross-simulator report's own claims
(``report.crosssim.claims_by_simulator``): the verdict of every claim in every mode, and
the estimates each verdict compares (``report.claims.Claim.figures``). An axis stops
climbing (unless ``--all-rungs``) at the first rung whose verdicts equal the rung below's
and each of whose figures lies inside the rung below's interval: its figures moved less
than their interval (``settled``; a figure without an interval is passed over). The
choice rule (``choose``): the cheapest rung from which no verdict changes up to the top
rung climbed; where the top rung's verdicts differ from the one below it, the top rung
is chosen and marked unconfirmed (no rung above it says it holds). The proposed
``budget=study`` is the base budget with every axis at its chosen rung (axes sharing a
key: the larger; a control that replaces an axis, ``Axis.replaces``, stands in for it
with its own settings: the AIRL axis' absorbing-state control); ``--write-preset FILE``
writes it as a budget preset. The axes were
climbed one at a time, so the combination itself is not measured.

``--bundled`` runs nothing either: it reads the rungs whose bundles exist (each axis up to
its first rung without one, marked "not run yet") and writes their page, so a ladder
climbed over several machines is published from its committed bundles alone.

``--plan`` runs nothing: the rungs, the stages each reruns and its projected cost from a
run's stage times (``--timings RUN``, default the base; ``analysis.study_time``: each
stage's CPU time scaled by its work, a stage still under way by its logged rate).
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import sys
import textwrap
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from sumo_grid.report.claims import Claim
from sumo_grid.report.statistics import Estimate
from sumo_grid.study import methods
from sumo_grid.study.layout import STAGE_ORDER, RunLayout

NOT_ASSESSED = "not assessed"
"""A claim's verdict at a rung whose report has no such claim."""


@dataclass(frozen=True)
class Axis:
    """One budget axis: the config keys a rung multiplies."""

    name: str
    label: str
    keys: tuple[str, ...]
    """Integer config keys, each set to the base's value times the rung."""
    what: str
    """What the keys count, and how the axis' other budget follows from them."""
    control: bool = False
    """A control rung set: its settings differ from the base's at every rung (rung 1
    included, which then runs), and its choice joins the proposal only through the keys
    it shares with a budget axis."""
    fixed: tuple[tuple[str, Any], ...] = ()
    """A control's own settings, the same at every rung; a control without them is the
    fine-tuning control, whose settings ``same_prior_settings`` makes from the run."""
    replaces: str = ""
    """The budget axis this control stands in for in the proposal: its chosen rung and
    its own settings (``fixed``) are proposed instead of that axis' rung, because the
    axis' own verdicts judge a failure the control removes (``why``)."""
    why: str = ""
    """Why the control replaces its axis in the proposal (the page says it)."""
    continues: bool = False
    """A rung continues the generalist stage's trainings from the rung below's training
    state instead of training from scratch, with the same result (``continue_training``)."""


AXES: dict[str, Axis] = {a.name: a for a in (
    Axis("recorded", "recorded episodes (GRID's data)", ("record.episodes",),
         "episodes recorded from each demonstrator level (IPPO checkpoint or drivers' "
         "epsilon); GRID is fitted on their sum over the levels. The record section is one "
         "input of the grid and baselines stages, so a rung reruns BC and AIRL too "
         "(on the same expert demonstrations)"),
    Axis("generalist", "generalist PPO updates", ("generalist.ppo.updates",),
         "PPO updates of the GRID generalist and of each control (oracle, ceiling, "
         "pooled), each of n_steps x n_envs env steps; a rung continues the trainings of "
         "the rung below where that rung ran on the same machine (the same weights as "
         "training from scratch), so it costs only its extra updates; above a rung done "
         "only in its bundle (which holds no training state) it trains from scratch",
         continues=True),
    Axis("finetune", "fine-tuning updates (the paper's per-prior settings)",
         ("finetune.ppo.updates", "finetune.curve_every"),
         "PPO updates of every fine-tuned prior and of the Right Specialist; the curves "
         "keep their number of points (curve_every grows with the updates); a Wrong "
         "Specialist's prior trained by the stage keeps its finetune.wrong_updates"),
    Axis("finetune_same", "fine-tuning updates, one learning rate and beta for every prior",
         ("finetune.ppo.updates", "finetune.curve_every"),
         "as the fine-tuning axis, with every prior (GRID, BC, AIRL, the Wrong Specialist) "
         "at the same learning rate and KL weight beta, so that a fine-tuning verdict is "
         "not a learning-rate artefact (the Right Specialist, trained from scratch without "
         "a KL term, keeps its own learning rate)", control=True),
    Axis("bc_demos", "BC demonstrations", ("record.expert_episodes",),
         "expert demonstrations, the final level's episodes recorded apart for BC and "
         "AIRL (record.expert_episodes; not GRID's data). They are a key of the record "
         "section, which the grid stage reads whole, so a rung also refits GRID and "
         "retrains the generalists on unchanged recordings"),
    Axis("airl", "AIRL generator updates", ("baselines.airl.ppo.updates",),
         "PPO updates of AIRL's generator (warm-started from BC), each of n_steps x n_envs "
         "env steps; a rung retrains BC too (the same baselines stage)"),
    Axis("airl_absorbing", "AIRL generator updates, terminations into an absorbing state",
         ("baselines.airl.ppo.updates",),
         "as the AIRL axis, with a crash leading to a learnt absorbing state "
         "(Discriminator-Actor-Critic), so that a generator cannot escape a negative "
         "reward by crashing: whether AIRL's verdicts are the termination bias's",
         control=True, fixed=(("baselines.airl.absorbing", True),), replaces="airl",
         why="without the absorbing state AIRL's generator learns to crash (its learnt "
         "reward per step turns negative and its episodes shorten with every rung: "
         "Kostrikov et al. 2019's termination bias), so the AIRL axis' verdicts judge that "
         "failure, not imitation"),
)}


def same_prior_settings(cfg: DictConfig, learning_rate: float | None = None,
                        beta: float | None = None) -> dict[str, Any]:
    """The control's fine-tuning settings: every prior of ``study.methods`` (the
    fine-tuned methods with a prior) at one learning rate, by default the run's IPPO
    learning rate (the schema's rule for a PPO setting a stage leaves unset), and one
    beta, by default the schema's ``PriorConfig`` default."""
    from sumo_grid.conf.schema import PriorConfig

    lr = float(cfg.ippo.learning_rate) if learning_rate is None else float(learning_rate)
    kl = PriorConfig().beta if beta is None else float(beta)
    priors = [m.finetune_key for m in methods.of_kind("finetune") if m.finetune_key and m.prior]
    return {f"finetune.{p}.{k}": v for p in priors
            for k, v in (("learning_rate", lr), ("beta", kl))}


@dataclass(frozen=True)
class Rung:
    """One rung of an axis: its overrides on top of the base's, and its run folder."""

    axis: str
    multiple: int
    settings: dict[str, Any]
    """Config key -> value this rung sets (the axis' keys, and a control's settings)."""
    out: Path
    base: bool = False
    """Whether the rung is the base run itself (rung 1 of a budget axis)."""

    @property
    def overrides(self) -> list[str]:
        """The rung's settings as command-line overrides."""
        return [f"{k}={_value(v)}" for k, v in self.settings.items()]


def _value(v: Any) -> str:
    return repr(v) if isinstance(v, float) else str(v)


class LadderError(ValueError):
    """Bad input to the ladder (the message names the remedy)."""


def parse_rungs(text: str) -> list[int]:
    """``1,4,16`` -> [1, 4, 16] (sorted, rung 1 added: the base); ``LadderError`` for a
    rung that is not a whole number of at least 1."""
    try:
        rungs = {int(r) for r in text.split(",") if r.strip()}
    except ValueError:
        raise LadderError(f"--rungs {text}: whole multiples of the base budget, e.g. "
                          "1,4,16") from None
    if not rungs or min(rungs) < 1:
        raise LadderError(f"--rungs {text}: every rung is a multiple of at least 1 of the "
                          "base budget. Fix: e.g. --rungs 1,4,16")
    return sorted(rungs | {1})


def parse_axes(text: str) -> list[Axis]:
    """``finetune,airl`` -> their axes; ``LadderError`` naming the valid ones."""
    names = [a.strip() for a in text.split(",") if a.strip()]
    unknown = [a for a in names if a not in AXES]
    if unknown or not names:
        raise LadderError(f"--axes {text}: unknown axis {', '.join(unknown) or '(none)'}. "
                          f"Fix: choose from {','.join(AXES)}")
    return [AXES[a] for a in dict.fromkeys(names)]


def rungs_of(axis: Axis, cfg: DictConfig, multiples: list[int], base_dir: Path,
             ladder_dir: Path, same: dict[str, Any] | None = None) -> list[Rung]:
    """The rungs of ``axis`` over the base configuration ``cfg`` (run folder
    ``base_dir``); ``same``: the control's settings (``same_prior_settings``)."""
    out = []
    for k in multiples:
        settings: dict[str, Any] = {}
        for key in axis.keys:
            value = OmegaConf.select(cfg, key)
            if isinstance(value, bool) or not isinstance(value, int):
                raise LadderError(f"{key}={value}: the {axis.name} axis multiplies whole "
                                  f"numbers. Fix: set {key} to one in the base overrides")
            settings[key] = value * k
        if axis.fixed:
            settings |= dict(axis.fixed)
        elif axis.control:
            settings |= same if same is not None else same_prior_settings(cfg)
        base = k == 1 and not axis.control
        folder = base_dir if base else ladder_dir / f"{base_dir.name}-{axis.name}-x{k}"
        out.append(Rung(axis.name, k, settings if not base else {}, folder, base))
    return out


def compose_rung(base_overrides: list[str], rung: Rung, bundles: Path | None) -> DictConfig:
    """The rung's configuration: the base's overrides, the rung's, its run folder."""
    from sumo_grid.launch import compose

    return compose([*base_overrides, *rung.overrides, f"out={rung.out}",
                    *([f"bundles={bundles}"] if bundles else [])])


def reruns(base_cfg: DictConfig, cfg: DictConfig) -> list[str]:
    """The stages whose fingerprint ``cfg`` changes from ``base_cfg``'s, in pipeline
    order: the stages a rung runs."""
    from sumo_grid.launch import config_prints

    base, mine = config_prints(base_cfg), config_prints(cfg)
    return [s for s in STAGE_ORDER if s in mine and mine[s] != base.get(s)]


def seed_from_base(base_dir: Path, cfg: DictConfig) -> list[str]:
    """Copy into ``cfg.out`` every finished stage of ``base_dir`` whose fingerprint
    ``cfg`` keeps (a stage already there with it is left alone); the stages copied. Each
    copy is whole or absent (built beside, then renamed)."""
    from sumo_grid.launch import config_prints
    from sumo_grid.study.bundle import finished_prints

    prints, held = config_prints(cfg), finished_prints(base_dir)
    out = Path(str(cfg.out))
    mine = finished_prints(out) if out.is_dir() else {}
    copied = []
    for stage in STAGE_ORDER:
        if stage not in prints or held.get(stage) != prints[stage] \
                or mine.get(stage) == prints[stage]:
            continue
        target = RunLayout(out).stage(stage)
        tmp = target.with_name(f".{stage}.copy")
        shutil.rmtree(tmp, ignore_errors=True)
        # A copy, not links: a stage that reruns later must not write into the base.
        shutil.copytree(RunLayout(base_dir).stage(stage), tmp)
        shutil.rmtree(target, ignore_errors=True)
        tmp.rename(target)
        copied.append(stage)
    return copied


def base_stages(base_dir: Path, cfg: DictConfig, runs: list[str]) -> list[str]:
    """The stages the base run must run before the rung ``cfg`` (which runs the stages
    ``runs``) can be seeded: every stage the rung takes from the base, where one of them is
    neither finished in the rung's own folder (a rung resumed, or unpacked from its carry,
    has them) nor finished with the rung's fingerprint in the base's folder; ``[]`` where
    none is missing. Only those stages, not the whole base run: on a new machine with the
    base's bundle alone, a rung that takes the base's rollout costs its rollout, not the
    base's generalist trainings (a stage finished in the base is not rerun)."""
    from sumo_grid.launch import config_prints
    from sumo_grid.study.bundle import finished_prints

    prints = config_prints(cfg)
    out = Path(str(cfg.out))
    mine = finished_prints(out) if out.is_dir() else {}
    held = finished_prints(base_dir) if base_dir.is_dir() else {}
    taken = [s for s in STAGE_ORDER if s in prints and s not in runs]
    missing = any(prints[s] not in (mine.get(s), held.get(s)) for s in taken)
    return taken if missing else []


def continue_training(below: Path, cfg: DictConfig) -> bool:
    """Seed the rung ``cfg``'s generalist stage with the finished one of the rung below
    (``below``, a run folder), its training state included, so that each generalist's
    training continues from the lower rung's last update instead of starting over. Only
    where the rung has no generalist folder yet (its own, even unfinished, is kept) and
    ``below``'s is finished; the copy is whole or absent. Returns whether it copied.

    Exact, not an approximation: the trainings' resume key (``rl.resume.run_key``) leaves
    ``updates`` out, a resumed training ends identical to an uninterrupted one (RNG,
    optimiser and hook state in ``resume.pt``; each update's environments reset from
    (seed, worker, update)), and nothing of an update depends on the total number of
    updates: the one use of it in a learner, SB3's ``progress_remaining``
    (``rl.cohort.Cohort.train_on``), drives only the learning-rate and clip-range schedules,
    which are constants (``rl.learners.build_learner`` passes floats; no entropy anneal); an
    overlapped run's last update collects no next rollout, and the continuing run collects
    it with the saved behaviour weights and the (seed, update) generator, as the longer run
    did. What does depend on the total is which checkpoints are kept
    (``rl.training.kept_checkpoints``: the final update): those the rung would not keep
    (the lower rung's final one) are dropped from the copy, so the folder ends as a
    from-scratch training's. The stage's timing is then the extra updates' alone. Nothing
    is copied where a training of ``below`` would not resume (``stale_training``)."""
    from sumo_grid.rl import checkpoint as ckpt
    from sumo_grid.rl.ppo_settings import generalist_settings
    from sumo_grid.rl.training import kept_checkpoints
    from sumo_grid.study import methods
    from sumo_grid.study.bundle import finished_prints

    stage = "generalist"
    mine, theirs = RunLayout(Path(str(cfg.out))), RunLayout(below)
    if mine.stage(stage).exists() or not below.is_dir() \
            or stage not in finished_prints(below) or stale_training(below, cfg):
        return False
    kept = kept_checkpoints(generalist_settings(cfg))
    tmp = mine.stage(stage).with_name(f".{stage}.copy")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(theirs.stage(stage), tmp)
    for folder in (theirs.training(m) for m in methods.generalist_methods()):
        checkpoints = tmp / folder.relative_to(theirs.stage(stage)) / "checkpoints"
        for update in ckpt.saved_updates(checkpoints):
            if update not in kept:
                shutil.rmtree(checkpoints / ckpt.checkpoint_name(update))
    tmp.rename(mine.stage(stage))
    return True


def stale_training(below: Path, cfg: DictConfig) -> str | None:
    """Why the rung ``cfg``'s generalist trainings cannot continue those of the finished
    rung below (``below``, a run folder), or None: they can, or ``below``'s generalist
    stage is not finished (then it will be trained by this code). Each training resumes
    only from a ``resume.pt`` of its own resume key (``rl.resume.generalist_key``), and a
    run folder trained by an older sumo_grid may hold another: copied, its trainings would
    start over, at the whole rung's cost."""
    from sumo_grid.rl import checkpoint as ckpt
    from sumo_grid.rl.resume import generalist_key
    from sumo_grid.study import methods
    from sumo_grid.study.bundle import finished_prints

    theirs = RunLayout(below)
    if not below.is_dir() or "generalist" not in finished_prints(below):
        return None
    grid_print = theirs.fingerprint("grid").read_text().strip()
    for method in methods.generalist_methods():
        resume = theirs.training(method) / "resume.pt"
        if not resume.is_file():
            continue  # a control that rung left out: trained from scratch either way
        key, mine = ckpt.load_weights(resume).get("key"), generalist_key(cfg, grid_print,
                                                                          method)
        if key != mine:
            return (f"{resume} holds resume key {key}, not this rung's {mine} (an older "
                    "sumo_grid's key rule, or other inputs)")
    return None


def will_not_continue(below: Rung, below_cfg: DictConfig, cfg: DictConfig) -> str | None:
    """Why the rung ``cfg``'s generalist trainings will start from scratch instead of
    continuing those of the rung below (``below``, made by ``below_cfg``), or None: they
    will continue. A rung below that ran on this machine continues unless its training
    state holds another resume key (``stale_training``); one that is done only in its
    bundle (run on another machine, its folder not here) cannot be continued, since a
    bundle holds no training state; one neither here nor bundled runs first, here."""
    from sumo_grid import launch
    from sumo_grid.study.bundle import finished_prints

    if below.out.is_dir() and "generalist" in finished_prints(below.out):
        return stale_training(below.out, cfg)
    if launch.current_bundle(below_cfg) is not None:
        return (f"x{below.multiple} is done in its bundle but its run folder {below.out} "
                "is not on this machine, and a bundle holds no training state")
    return None


@dataclass
class RungResult:
    """What one finished rung says."""

    rung: Rung
    claims: list[Claim]
    rerun: list[str]
    wall_s: float = float("nan")
    """Wall seconds of the stages the rung ran (the copied ones not counted)."""
    cpu_s: float = float("nan")
    budget: dict[str, dict[str, int | None]] = field(default_factory=dict)
    """Per method its training env steps and demonstrations (the report's Table 1
    budget columns)."""
    run: Any = None
    """The rung's run as the report reads it (``report.runs.Run``)."""

    def curves(self) -> pd.DataFrame | None:
        """Its fine-tuning curves (``finetune/curves.csv``), where it has them."""
        csv = None if self.run is None else RunLayout(self.run.dir).finetune_curves
        return pd.read_csv(csv) if csv is not None and csv.is_file() else None


def read_rung(rung: Rung, path: Path, rerun: list[str]) -> RungResult:
    """A finished rung through its bundle: its claims in its training simulator, as the
    study report makes them, and the time of the stages it ran."""
    from sumo_grid.report.crosssim import claims_by_simulator
    from sumo_grid.report.paper_tables import training_budget
    from sumo_grid.report.runs import load_runs, pooled, team_size
    from sumo_grid.scenario import load_scenario

    runs = load_runs([path])
    frame = pooled(runs)
    scenario = load_scenario(runs[0].scenario)
    found, _ = claims_by_simulator(runs, frame, scenario, team_size(frame))
    run = runs[0]
    ran = [s for s in rerun if s in run.timings]
    wall = sum(run.timings[s] for s in ran) if ran else float("nan")
    cpu = sum(run.cpu[s] for s in ran) if ran and all(s in run.cpu for s in ran) \
        else float("nan")
    return RungResult(rung, found.get(run.simulator, []), rerun, wall, cpu,
                      training_budget(run), run)


def verdicts(claims: list[Claim]) -> dict[tuple[str, str], str]:
    """(claim, mode) -> verdict."""
    return {(c.claim, c.mode): c.verdict for c in claims}


@dataclass(frozen=True)
class Choice:
    """The choice rule's answer for one axis."""

    multiple: int
    confirmed: bool
    """Whether a rung above the chosen one has the same verdicts."""
    changes: tuple[tuple[int, int, str, str, str, str], ...]
    """(rung, next rung, claim, mode, verdict there, verdict at the next) for every
    verdict that differs between two consecutive rungs."""


def choose(by_rung: dict[int, dict[tuple[str, str], str]]) -> Choice:
    """The cheapest rung from which no verdict changes up to the top rung. Where the top
    rung differs from the one below it, the top rung, unconfirmed; where nothing changes,
    the cheapest rung (confirmed when there is a rung above it)."""
    ks = sorted(by_rung)
    if not ks:
        raise LadderError("no rung has finished: nothing to choose from")
    changes = []
    for a, b in itertools.pairwise(ks):
        for key in sorted(set(by_rung[a]) | set(by_rung[b])):
            va, vb = by_rung[a].get(key, NOT_ASSESSED), by_rung[b].get(key, NOT_ASSESSED)
            if va != vb:
                changes.append((a, b, *key, va, vb))
    last = max((ks.index(b) for _, b, *_ in changes), default=0)
    return Choice(ks[last], last < len(ks) - 1, tuple(changes))


def compared(lower: list[Claim], upper: list[Claim]) -> dict[str, bool]:
    """Every figure of ``upper`` (the next rung up) that can be judged against ``lower``
    (a mean at both rungs, an interval below), as ``claim (mode): figure`` -> whether it
    moved outside ``lower``'s interval; figures without an interval (the reward claims of
    one run) are passed over."""
    below = {(c.claim, c.mode): c.figures for c in lower}
    out = {}
    for c in upper:
        for name, e in c.figures.items():
            b = below.get((c.claim, c.mode), {}).get(name)
            if b is not None and None not in (b.low, b.high, b.mean, e.mean):
                out[f"{c.claim} ({c.mode}): {name}"] = not b.low <= e.mean <= b.high
    return out


def settled(lower: list[Claim], upper: list[Claim]) -> bool:
    """Whether climbing from ``lower`` to ``upper`` changed no verdict and moved no
    figure outside its interval (``compared``; at least one figure judged)."""
    judged = compared(lower, upper)
    return verdicts(lower) == verdicts(upper) and bool(judged) and not any(judged.values())


def figure_rows(results: dict[str, dict[int, RungResult]]) -> pd.DataFrame:
    """One row per axis, rung, claim, mode and figure: the verdict and the estimate."""
    rows = []
    for axis, by_rung in results.items():
        for k, res in sorted(by_rung.items()):
            for c in res.claims:
                figures: dict[str, Estimate | None] = dict(c.figures) or {"-": None}
                for name, e in figures.items():
                    rows.append({"axis": axis, "rung": k, "claim": c.claim, "mode": c.mode,
                                 "verdict": c.verdict, "figure": name,
                                 "mean": None if e is None else e.mean,
                                 "low": None if e is None else e.low,
                                 "high": None if e is None else e.high,
                                 "n": None if e is None else e.n,
                                 "over": None if e is None else e.over})
    return pd.DataFrame(rows, columns=["axis", "rung", "claim", "mode", "verdict", "figure",
                                       "mean", "low", "high", "n", "over"])


def replaced(names: Iterable[str]) -> dict[str, str]:
    """Budget axis -> the climbed control that replaces it in the proposal (``Axis.replaces``)."""
    return {AXES[n].replaces: n for n in names if AXES[n].replaces}


def proposal(choices: dict[str, Choice], rungs: dict[str, list[Rung]]) -> dict[str, Any]:
    """The proposed preset's settings: every axis' keys at its chosen rung (a key two
    axes share: the larger value); a control's own settings are left out, but for a
    control that replaces an axis (``Axis.replaces``, where that control was climbed):
    its chosen rung and its own settings stand instead of the axis'."""
    settings: dict[str, Any] = {}
    instead = replaced(choices)
    for name, choice in choices.items():
        if name in instead:
            continue
        rung = next(r for r in rungs[name] if r.multiple == choice.multiple)
        axis = AXES[name]
        chosen = rung.settings if not rung.base else {}
        keys = [*axis.keys, *(dict(axis.fixed) if axis.replaces else ())]
        for key in keys:
            if key in chosen and (key not in settings or key not in axis.keys
                                  or chosen[key] > settings[key]):
                settings[key] = chosen[key]
    return settings


def preset_text(budget: str, settings: dict[str, Any], page: str,
                choices: dict[str, Choice] | None = None) -> str:
    """A budget preset (``sumo_grid/conf/budget/``): the base budget's with ``settings``;
    its header says, for every axis, the rung chosen and whether a rung above confirmed
    it (``choices``), and which axes were not climbed (left at the base's value)."""
    from sumo_grid import conf

    source = Path(conf.__file__).parent / "budget" / f"{budget}.yaml"
    node = OmegaConf.load(source)
    for key, value in settings.items():
        OmegaConf.update(node, key, value, merge=True, force_add=True)
    changed = ", ".join(f"{k}={_value(v)}" for k, v in settings.items()) or "nothing"
    choices = choices or {}
    instead = replaced(choices)
    status = [f"{n} x{c.multiple} ({'confirmed' if c.confirmed else 'unconfirmed'}"
              + (f"; replaced by {instead[n]}" if n in instead else "") + ")"
              for n, c in choices.items()]
    climbed = set(choices) | set(instead)  # an axis replaced by its control counts
    unclimbed = [n for n, a in AXES.items() if not a.control and n not in climbed]
    header = (f"budget=study: budget={budget} with every budget axis at the rung the budget "
              f"ladder chose ({page}): {changed}. The axes were climbed one at a time; the "
              "combination is not measured. Chosen rungs: " + ("; ".join(status) or "none")
              + "." + (f" Not climbed, left at budget={budget}'s value: "
                       f"{', '.join(unclimbed)}." if unclimbed else "")
              + f" The sizes not named here are budget={budget}'s; its file says why.")
    return ("# @package _global_\n" + textwrap.fill(header, 88, initial_indent="# ",
                                                    subsequent_indent="# ") + "\n"
            + OmegaConf.to_yaml(node))


# --- cost ---------------------------------------------------------------------------


def stage_minutes(timings: Path, cfg: DictConfig) -> dict[str, tuple[float, str]]:
    """Each stage's projected minutes under ``cfg`` from the run ``timings``: its CPU
    minutes there times its work under ``cfg`` over its work there
    (``study_time.stage_work``); a stage still under way there by its logged rate (wall
    minutes, ``study_time.in_progress``). Stage -> (minutes, what they are)."""
    from sumo_grid.analysis import study_time

    done, going = study_time.measured(timings), study_time.in_progress(timings)
    envs = [int(v) for v in done.get("n_envs", pd.Series(dtype=float)).dropna()]
    work = study_time.stage_work(cfg, envs[0] if envs else None)
    out: dict[str, tuple[float, str]] = {}
    for _, row in done.iterrows():
        ratio = work[row["stage"]].amount / row["work"] if row["work"] else float("nan")
        cpu = row["cpu_s"] if np.isfinite(row["cpu_s"]) else row["wall_s"]
        out[row["stage"]] = (cpu / 60 * ratio, "CPU" if np.isfinite(row["cpu_s"]) else "wall")
    for _, row in going.iterrows():
        whole = row["wall (min)"] / row["done"] if row["done"] else float("nan")
        out[row["stage"]] = (whole * work[row["stage"]].amount / row["of"],
                             "wall, stage under way")
    return out


def rung_cost(stages: list[str], minutes: dict[str, tuple[float, str]]
              ) -> tuple[float, list[str]]:
    """The projected minutes of the ``stages`` a rung runs that have a figure, and those
    without one (the sum is then a lower bound)."""
    missing = [s for s in stages if s not in minutes]
    return sum(minutes[s][0] for s in stages if s in minutes), missing


# --- the page -----------------------------------------------------------------------


def cell(e: Estimate | None) -> str:
    """``mean [low, high]`` (``mean`` alone without an interval, ``-`` unmeasured)."""
    if e is None or e.mean is None:
        return "-"
    digits = 3 if abs(e.mean) < 10 else 1
    if e.low is None or e.high is None:
        return f"{e.mean:.{digits}f}"
    return f"{e.mean:.{digits}f} [{e.low:.{digits}f}, {e.high:.{digits}f}]"


def verdict_table(by_rung: dict[int, RungResult]) -> pd.DataFrame:
    """Claim x mode rows, one column per rung: the verdict and the claim's subject
    figure (its first)."""
    ks = sorted(by_rung)
    keys = list(dict.fromkeys((c.claim, c.mode) for k in ks for c in by_rung[k].claims))
    rows = []
    for claim, mode in keys:
        row = {"claim": claim, "mode": mode}
        for k in ks:
            c = next((c for c in by_rung[k].claims if (c.claim, c.mode) == (claim, mode)),
                     None)
            if c is None:
                row[f"x{k}"] = NOT_ASSESSED
                continue
            first = next(iter(c.figures.items()), None)
            row[f"x{k}"] = c.verdict + (
                f": {first[0]} {cell(first[1])}" if first else "")
        rows.append(row)
    return pd.DataFrame(rows)


def figures_table(by_rung: dict[int, RungResult]) -> pd.DataFrame:
    """Claim x mode x figure rows, one column per rung: every estimate with its interval."""
    ks = sorted(by_rung)
    rows: dict[tuple[str, str, str], dict[str, str]] = {}
    for k in ks:
        for c in by_rung[k].claims:
            for name, e in c.figures.items():
                rows.setdefault((c.claim, c.mode, name), {})[f"x{k}"] = cell(e)
    return pd.DataFrame([{"claim": a, "mode": b, "figure": n, **{f"x{k}": v.get(f"x{k}", "-")
                                                                 for k in ks}}
                         for (a, b, n), v in rows.items()])


def budget_table(by_rung: dict[int, RungResult]) -> pd.DataFrame:
    """Method rows, one column per rung: its training env steps and the demonstration
    episodes it learns from (the report's Table 1 budget columns)."""
    ks = sorted(by_rung)
    rows = []
    for name in methods.METHODS:
        cells = {}
        for k in ks:
            b = by_rung[k].budget.get(name, {})
            steps, demos = b.get("env_steps"), b.get("demonstrations")
            cells[f"x{k}"] = (f"{steps if steps is not None else '-'} steps"
                              + (f", {demos} demos" if demos else ""))
        if any(not c.startswith("- steps") for c in cells.values()):
            rows.append({"method": methods.label(name, qualified=True), **cells})
    return pd.DataFrame(rows)


def moving_claims(by_rung: dict[int, RungResult]) -> tuple[list[str], list[str]]:
    """The claims whose figures or verdicts differ between the rungs, and those whose
    figures and verdicts are the same at every rung (an axis retrains only what its keys
    feed, and the evaluation is deterministic, so the others judge the same policies on
    the same episodes): (moving, still), each in the report's order."""
    ks = sorted(by_rung)
    names = list(dict.fromkeys(c.claim for k in ks for c in by_rung[k].claims))

    def at(k: int, name: str) -> tuple:
        # Keyed on the mode alone: one line per mode, and an interval may be None.
        return tuple(sorted(((c.mode, c.verdict, tuple((label, e.mean, e.low, e.high)
                                                        for label, e in c.figures.items()))
                             for c in by_rung[k].claims if c.claim == name),
                            key=lambda line: line[0]))

    still = [n for n in names if len({at(k, n) for k in ks}) == 1]
    return [n for n in names if n not in still], still


CURVE_FIGURES = (("held_out_abs", "held-out lane", 3), ("return", "return", 1))
"""The fine-tuning curve's figures the plateau check compares (``finetune/curves.csv``),
their labels and decimals."""


def curve_plateau(curves: pd.DataFrame, z: float = 1.96) -> pd.DataFrame:
    """Per policy of a fine-tuning curve: its last two points' held-out-lane occupancy
    and general return, the change between them with its 95% interval (normal, the two
    points' standard errors taken as independent) and whether the curve has plateaued
    there: every change's interval holds 0.

    The curve's points are evaluated on the same few seeds, so their errors are
    correlated and the independent interval is the wider one: "plateaued" means no
    move this curve can resolve, not a proof that more updates change nothing."""
    rows = []
    for name, g in curves.groupby("policy", sort=False):
        g = g.sort_values("update")
        if len(g) < 2:
            continue
        a, b = g.iloc[-2], g.iloc[-1]
        row: dict[str, Any] = {"policy": methods.finetune_label(str(name)),
                               "updates": f"{int(a['update'])} -> {int(b['update'])}"}
        moving = []
        for col, label, d in CURVE_FIGURES:
            se = float(np.hypot(np.nan_to_num(a[f"{col}_se"]), np.nan_to_num(b[f"{col}_se"])))
            change = float(b[col] - a[col])
            row[label] = f"{a[col]:.{d}f} -> {b[col]:.{d}f} ({change:+.{d}f} ± {z * se:.{d}f})"
            if abs(change) > z * se:
                moving.append(label)
        row["plateaued"] = "yes" if not moving else f"no ({', '.join(moving)} moved)"
        rows.append(row)
    return pd.DataFrame(rows)


def plot_axis(axis: Axis, by_rung: dict[int, RungResult], path: Path, title: str) -> None:
    """The figures of each claim the axis moves against the rung (log x), one panel per
    claim, a line per figure (greedy solid, sampled dashed, the reward claims dotted)
    with its interval; the claims it leaves unchanged (``moving_claims``) are named on
    the page, not plotted (every panel would be flat). Where no claim moves, all are."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ks = sorted(by_rung)
    moving, still = moving_claims(by_rung)
    names = moving or still
    cols = min(5, max(1, len(names)))
    rows = max(1, -(-len(names) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.3 * cols, 2.5 * rows), squeeze=False)
    styles = {"greedy": "-", "sampled": "--"}
    for ax, name in zip(axes.flat, names, strict=False):
        series: dict[tuple[str, str], list[tuple[int, Estimate]]] = {}
        for k in ks:
            for c in by_rung[k].claims:
                if c.claim == name:
                    for label, e in c.figures.items():
                        if e.mean is not None:
                            series.setdefault((label, c.mode), []).append((k, e))
        colours = {}
        for (label, mode), points in series.items():
            colour = colours.setdefault(label, f"C{len(colours) % 10}")
            x = [k for k, _ in points]
            y = [e.mean for _, e in points]
            err = [[e.mean - e.low if e.low is not None else 0 for _, e in points],
                   [e.high - e.mean if e.high is not None else 0 for _, e in points]]
            ax.errorbar(x, y, yerr=err, color=colour, linestyle=styles.get(mode, ":"),
                        marker="o", markersize=3, capsize=2, linewidth=1,
                        label=label if mode in ("greedy", "recordings") else None)
        ax.set_xscale("log", base=2)
        ax.set_xticks(ks, [f"x{k}" for k in ks])
        ax.set_title(textwrap.fill(name, 45), fontsize=7)
        ax.tick_params(labelsize=6)
        if series:
            ax.legend(fontsize=5, loc="best")
    for ax in list(axes.flat)[len(names):]:
        ax.axis("off")
    fig.suptitle(f"{title}: {axis.label} (greedy solid, sampled dashed; 95% intervals)",
                 fontsize=9)
    fig.tight_layout()
    from sumo_grid.atomic import write_with_atomic

    write_with_atomic(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    plt.close(fig)


@dataclass
class Ladder:
    """A climbed (or planned) ladder: its base, rungs and what the finished ones say."""

    base_overrides: list[str]
    base_cfg: DictConfig
    base_dir: Path
    rungs: dict[str, list[Rung]]
    cfgs: dict[tuple[str, int], DictConfig]
    """(axis, rung) -> the rung's configuration (the base's for a base rung)."""
    rerun: dict[tuple[str, int], list[str]]
    results: dict[str, dict[int, RungResult]] = field(default_factory=dict)
    stopped: dict[str, str] = field(default_factory=dict)
    """Axis -> why it stopped below its top rung."""


def where(cfg: DictConfig) -> str:
    """The base run in words."""
    return (f"`{cfg.scenario}`, {cfg.simulator}, demonstrators {cfg.record.demonstrators}, "
            f"seed {cfg.seed}, budget={cfg.budget}")


Minutes = Callable[[DictConfig], dict[str, tuple[float, str]]]
"""A configuration -> its stages' projected minutes (``stage_minutes`` of a timings run)."""


def cost_table(ladder: Ladder, minutes: Minutes | None) -> pd.DataFrame:
    """One row per rung: its settings, the stages it reruns, its projected minutes
    (with ``minutes``) and, for a finished rung, its measured wall and CPU minutes."""
    rows, total, unknown = [], 0.0, set()
    for name, rungs in ladder.rungs.items():
        for i, r in enumerate(rungs):
            stages = ladder.rerun[(name, r.multiple)]
            row = {"axis": name, "rung": f"x{r.multiple}",
                   "settings": "the base run" if r.base else
                   ", ".join(f"{k}={_value(v)}" for k, v in r.settings.items()
                             if k in AXES[name].keys),
                   "stages rerun": ", ".join(stages) or "none"}
            if minutes is not None:
                projected = minutes(ladder.cfgs[(name, r.multiple)])
                if AXES[name].continues and i and "generalist" in projected \
                        and will_not_continue(rungs[i - 1],
                                              ladder.cfgs[(name, rungs[i - 1].multiple)],
                                              ladder.cfgs[(name, r.multiple)]) is None:
                    # It continues the trainings of the rung below: only its extra updates.
                    lower = minutes(ladder.cfgs[(name, rungs[i - 1].multiple)])
                    whole, what = projected["generalist"]
                    projected["generalist"] = (whole - lower.get("generalist", (0.0,))[0],
                                               what)
                cost, missing = rung_cost(stages, projected)
                row["projected (min)"] = (f">= {cost:.0f} (+ {', '.join(missing)})"
                                          if missing else f"{cost:.0f}")
                total += cost
                unknown |= set(missing)
            res = ladder.results.get(name, {}).get(r.multiple)
            if res is not None:
                row["measured wall (min)"] = (f"{res.wall_s / 60:.1f}"
                                              if np.isfinite(res.wall_s) else "-")
                row["measured CPU (min)"] = (f"{res.cpu_s / 60:.1f}"
                                             if np.isfinite(res.cpu_s) else "-")
            rows.append(row)
    if minutes is not None:
        rows.append({"axis": "**all rungs**", "rung": "", "settings": "", "stages rerun": "",
                     "projected (min)": f"**{'>= ' if unknown else ''}{total:.0f}** "
                     f"({total / 60:.1f} h"
                     + (f"; + {', '.join(s for s in STAGE_ORDER if s in unknown)}, not "
                        "measured" if unknown else "") + ")"})
    return pd.DataFrame(rows).fillna("")


def page(ladder: Ladder, command: str, out: Path, choices: dict[str, Choice],
         costs: pd.DataFrame, cost_note: str, settings: dict[str, Any],
         plan: str | None = None, note: str = "") -> str:
    """The results page (the plots and CSV beside it, named after it); ``plan``: the
    command that wrote it as a plan, where nothing was climbed; ``note``: the user's,
    under the cost table."""
    cfg = ladder.base_cfg
    finished = any(ladder.results.get(a) for a in ladder.rungs)
    lines = [f"# Budget ladder: {where(cfg)}", "",
             f"{'The ladder' if plan else 'Regenerate with'}: `{command}`"
             + (f" (this plan: `{plan}`)." if plan else "."), "",
             "Each axis of the budget climbed alone from the base run, in rungs that "
             "multiply the base's value of the axis' config keys; a rung reruns only the "
             "stages whose fingerprint its settings change (the others are the base's, "
             "copied). Every claim of the study report, with its verdict per evaluation "
             "mode, is read from each rung's bundle by the report's own claims code; one "
             "run, so every interval is the 95% bootstrap over its vehicle-episodes (the "
             "reward claims, across runs, have none with one run and stay inconclusive). "
             "The choice rule: the cheapest rung from which no verdict changes up to the "
             "top rung climbed; an axis stops climbing where a rung changes no verdict and "
             "moves no figure outside the rung below's interval (figures without one passed "
             "over). Method: "
             "`sumo_grid/analysis/budget_ladder.py`.", ""]
    if not finished:
        lines += ["**Not yet run at this budget**: below are the plan and each rung's "
                  "projected cost; the ladder's figures replace them when the command "
                  "above has run.", ""]
    lines += ["## Axes", "", pd.DataFrame([{"axis": a.name, "what": a.label,
                                            "keys": ", ".join(a.keys), "how": a.what}
                                           for n in ladder.rungs
                                           for a in [AXES[n]]]).to_markdown(index=False), ""]
    for n in [n for n in ladder.rungs if AXES[n].control]:
        fixed = {k: v for k, v in ladder.rungs[n][0].settings.items()
                 if k not in AXES[n].keys}
        lines += [f"The `{n}` control's settings at every rung: "
                  + ", ".join(f"`{k}={_value(v)}`" for k, v in fixed.items()) + ".", ""]
    lines += ["## Rungs and their cost", "", cost_note, "", costs.to_markdown(index=False), "",
              *([note, ""] if note else [])]
    if finished:
        instead = replaced(choices)
        lines += ["## Proposed `budget=study`", "",
                  pd.DataFrame([{"axis": n, "chosen rung": f"x{c.multiple}",
                                 "confirmed by a rung above": "yes" if c.confirmed else
                                 "no (top rung climbed)",
                                 "verdict changes": len(c.changes),
                                 "stopped": ladder.stopped.get(n, "-"),
                                 "proposed": f"no: `{instead[n]}` instead" if n in instead
                                 else "yes" if not AXES[n].control or AXES[n].replaces
                                 else "its keys only"}
                                for n, c in choices.items()]).to_markdown(index=False), "",
                  *[f"`{c}` replaces `{n}` in the proposal, with its own settings: "
                    f"{AXES[c].why}." for n, c in instead.items()],
                  *([""] if instead else []),
                  "The proposal: the base budget with "
                  + (", ".join(f"`{k}={_value(v)}`" for k, v in settings.items())
                     or "nothing changed")
                  + " (axes sharing a key: the larger; a control's own settings left "
                    "out unless it replaces an axis). The axes were climbed one at a time: "
                    "the combination is not measured. `--write-preset FILE` writes it as a "
                    "budget preset.", ""]
    for name, by_rung in ladder.results.items():
        if not by_rung:
            continue
        axis, choice = AXES[name], choices[name]
        png = out.with_name(f"{out.stem}_{name}.png")
        lines += [f"## {axis.label} (`{name}`)", "",
                  f"Keys: {', '.join(f'`{k}`' for k in axis.keys)}. Chosen: x{choice.multiple}"
                  f" ({'confirmed' if choice.confirmed else 'unconfirmed'})"
                  + (f"; stopped: {ladder.stopped[name]}" if name in ladder.stopped else "")
                  + ".", ""]
        if choice.changes:
            lines += ["Verdicts that change between consecutive rungs:", ""]
            lines += [f"- x{a} -> x{b}: {claim} ({mode}): {va} -> {vb}"
                      for a, b, claim, mode, va, vb in choice.changes] + [""]
        moving, still = moving_claims(by_rung)
        if moving and still:
            lines += [f"The plot shows the {len(moving)} claims whose figures move with the "
                      f"rung; the {len(still)} others have the same figures and verdicts at "
                      "every rung (this axis retrains none of the policies or models they "
                      "judge): " + "; ".join(still) + ".", ""]
        lines += ["Each method's training env steps and demonstration episodes:", "",
                  budget_table(by_rung).to_markdown(index=False), "",
                  verdict_table(by_rung).to_markdown(index=False), "",
                  "<details><summary>Every figure at every rung</summary>", "",
                  figures_table(by_rung).to_markdown(index=False), "", "</details>", "",
                  f"![{name}]({png.name})", ""]
        lines += curve_lines(name, by_rung, out)
    return "\n".join(lines)


def top_curves(name: str, by_rung: dict[int, RungResult]
               ) -> tuple[RungResult, pd.DataFrame] | None:
    """The top rung of a fine-tuning axis and its fine-tuning curves, where it has them."""
    if "finetune.ppo.updates" not in AXES[name].keys or not by_rung:
        return None
    top = by_rung[max(by_rung)]
    curves = top.curves()
    return (top, curves) if curves is not None and len(curves) else None


def curves_png(out: Path, name: str) -> Path:
    """The top rung's fine-tuning curves plot of axis ``name``, beside the page."""
    return out.with_name(f"{out.stem}_{name}_curves.png")


def curve_lines(name: str, by_rung: dict[int, RungResult], out: Path) -> list[str]:
    """The page's lines on whether the top rung's fine-tuning curves have plateaued."""
    found = top_curves(name, by_rung)
    if found is None:
        return []
    top, curves = found
    table = curve_plateau(curves)
    flat = int((table["plateaued"] == "yes").sum()) if len(table) else 0
    n = top.run.info.get("config", {}).get("finetune", {}).get("curve_episodes")
    episodes = f", {n} evaluation episodes per point" if n is not None else ""
    return [f"Fine-tuning curves at the top rung (x{top.rung.multiple}): each policy's "
            f"last two curve points (the stage's curve seeds and evaluation mode{episodes}), "
            "the change "
            "between them with its 95% interval, and whether the curve has plateaued "
            f"there (every change's interval holds 0): {flat} of {len(table)} have. The "
            "points share their seeds, so the interval is the wide (independent) one: a "
            "plateau here is no move the curve can resolve.", "",
            table.to_markdown(index=False), "",
            f"![{name}: fine-tuning curves]({curves_png(out, name).name})", ""]


# --- the command line ---------------------------------------------------------------


def build(args: argparse.Namespace) -> Ladder:
    """The ladder's base and rungs, each configuration composed (nothing run)."""
    from sumo_grid.launch import check, compose

    base_overrides = [f"scenario={args.scenario}", f"simulator={args.simulator}",
                      f"seed={args.seed}", *args.overrides,
                      *([f"out={args.base}"] if args.base else [])]
    bundles = [f"bundles={args.bundles}"] if args.bundles else []
    base_cfg = compose([*base_overrides, *bundles])
    check(base_cfg)
    base_dir = Path(str(base_cfg.out))
    same = same_prior_settings(base_cfg, args.same_lr, args.same_beta)
    rungs = {a.name: rungs_of(a, base_cfg, args.rungs, base_dir, args.ladder_dir, same)
             for a in args.axes}
    cfgs, rerun = {}, {}
    for name, rs in rungs.items():
        for r in rs:
            cfg = base_cfg if r.base else compose_rung(base_overrides, r, args.bundles)
            cfgs[(name, r.multiple)] = cfg
            rerun[(name, r.multiple)] = [] if r.base else reruns(base_cfg, cfg)
    return Ladder(base_overrides, base_cfg, base_dir, rungs, cfgs, rerun)


def climb(ladder: Ladder, all_rungs: bool, log: Callable[[str], None] = print,
          run: bool = True) -> None:
    """Run (or read) every rung, axis by axis, cheapest first; an axis stops where it
    settles (``settled``) unless ``all_rungs``. A run whose bundle matches its
    configuration (``launch.current_bundle``: in ``bundles=``, else its run folder's) is
    read, not rerun; the base run is run (or resumed) where it has no such bundle, or
    where a rung must run and a stage it takes from the base is finished neither in its own
    folder nor in the base's: then only the stages it takes (``base_stages``).
    ``run=False`` runs nothing: an axis is read up to its first rung without a bundle
    (a ladder part-climbed on other machines, its page made from the bundles alone)."""
    from sumo_grid import launch
    from sumo_grid.study.bundle import publish

    base = ladder.base_cfg

    def run_base(stages: list[str] | None = None) -> Path | None:
        """Run (or resume) the base run: whole, or only ``stages`` (no bundle then)."""
        cfg = base.copy()
        if stages:
            cfg.stages = stages
        log(f"[ladder] base run {ladder.base_dir}: running (or resuming) "
            + (f"its {', '.join(stages)} stages" if stages else "it"))
        launch.run(cfg)
        return launch.current_bundle(base)

    base_bundle = launch.current_bundle(base)
    if base_bundle is None and not run:
        raise LadderError(f"--bundled: the base run {ladder.base_dir.name} has no bundle "
                          f"matching its configuration (in --bundles or its run folder). "
                          "Fix: leave --bundled out to run it")
    base_bundle = base_bundle or run_base()
    if base_bundle is None:
        raise LadderError(f"the base run {ladder.base_dir} ran without writing its bundle "
                          "(its evaluate stage did not run). Fix: leave stages= out of the "
                          "base overrides")
    if base.get("bundles") and base_bundle.parent != Path(str(base.bundles)):
        base_bundle = publish(ladder.base_dir, Path(str(base.bundles)) / ladder.base_dir.name)
    for name, rungs in ladder.rungs.items():
        done: dict[int, RungResult] = ladder.results.setdefault(name, {})
        for i, r in enumerate(rungs):
            stages = ladder.rerun[(name, r.multiple)]
            cfg = ladder.cfgs[(name, r.multiple)]
            found = base_bundle if r.base else launch.current_bundle(cfg)
            if found is None and not run:
                ladder.stopped[name] = (f"x{r.multiple} not run yet (no bundle; the same "
                                        "command without --bundled runs it)")
                log(f"[ladder] {name} x{r.multiple}: no bundle, not run (--bundled)")
                break
            if found is None:
                missing = base_stages(ladder.base_dir, cfg, stages)
                if missing:
                    run_base(missing)  # its bundle alone cannot seed a rung
                copied = seed_from_base(ladder.base_dir, cfg)
                below = rungs[i - 1] if i and AXES[name].continues else None
                continued = below is not None and continue_training(below.out, cfg)
                stale = (below is not None and not continued
                         and not RunLayout(r.out).stage("generalist").exists()
                         and will_not_continue(below, ladder.cfgs[(name, below.multiple)],
                                               cfg))
                if stale:
                    log(f"[ladder] {name} x{r.multiple}: its generalist trainings start "
                        f"from scratch, not from x{below.multiple}'s: {stale}")
                log(f"[ladder] {name} x{r.multiple} -> {r.out}: copied "
                    f"{', '.join(copied) or 'nothing'} from the base"
                    + (f", the generalist trainings from x{below.multiple} to continue"
                       if continued else "")
                    + f"; running {', '.join(stages) or 'nothing'}")
                launch.run(cfg)
                found = launch.current_bundle(cfg)
                if found is None:
                    raise LadderError(f"rung {name} x{r.multiple} ({r.out}) ran without "
                                      "writing its bundle (its evaluate stage did not run). "
                                      "Fix: leave stages= out of the base overrides")
            elif not r.base:
                log(f"[ladder] {name} x{r.multiple}: done ({found}), not rerun")
            done[r.multiple] = read_rung(r, found, stages)
            ks = sorted(done)
            if not all_rungs and len(ks) > 1 and r is not rungs[-1] and settled(
                    done[ks[-2]].claims, done[ks[-1]].claims):
                ladder.stopped[name] = (f"x{ks[-1]} changed no verdict and moved no figure "
                                        f"outside x{ks[-2]}'s interval")
                log(f"[ladder] {name}: settled at x{ks[-1]}; the rungs above are not run")
                break


def command_line(args: argparse.Namespace, plan: bool = False) -> str:
    """The command that climbs the ladder (``plan``: the one that writes its plan)."""
    parts = ["python -m sumo_grid.analysis.budget_ladder", f"--scenario {args.scenario}",
             f"--simulator {args.simulator}", f"--seed {args.seed}",
             f"--axes {','.join(a.name for a in args.axes)}",
             f"--rungs {','.join(map(str, args.rungs))}"]
    ladder_dir = None if args.ladder_dir == Path("runs/ladder") else args.ladder_dir
    for flag, value in (("--base", args.base), ("--ladder-dir", ladder_dir),
                        ("--bundles", args.bundles),
                        ("--same-lr", args.same_lr), ("--same-beta", args.same_beta)):
        if value is not None:
            parts.append(f"{flag} {value}")
    if args.all_rungs:
        parts.append("--all-rungs")
    if args.bundled and not plan:
        parts.append("--bundled")
    if plan:
        parts.append("--plan" + (f" --timings {args.timings}" if args.timings else ""))
    return " ".join([*parts, f"--out {args.out}", *args.overrides])


def parser() -> argparse.ArgumentParser:
    """The command line's options."""
    p = argparse.ArgumentParser(prog="python -m sumo_grid.analysis.budget_ladder",
                                description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="4lane_paper")
    p.add_argument("--simulator", default="sumo")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--axes", default=",".join(AXES), help=f"comma-separated: {','.join(AXES)}")
    p.add_argument("--rungs", default="1,4,16",
                   help="multiples of the base budget, comma-separated (1, the base, is "
                        "always climbed)")
    p.add_argument("--out", type=Path, default=Path("docs/results/budget_ladder.md"),
                   help="the page (its CSV and one PNG per axis beside it)")
    p.add_argument("--base", default=None,
                   help="the base run folder (default: the configuration's out=)")
    p.add_argument("--ladder-dir", type=Path, default=Path("runs/ladder"),
                   help="where the rungs' run folders go")
    p.add_argument("--bundles", type=Path, default=None,
                   help="a folder of bundles: a rung whose bundle there matches is not "
                        "rerun, and every rung's bundle (and the base's) is copied there")
    p.add_argument("--all-rungs", action="store_true",
                   help="climb every rung even where an axis has settled")
    p.add_argument("--bundled", action="store_true",
                   help="run nothing: read the rungs whose bundles exist (an axis up to "
                        "its first rung without one) and write their page")
    p.add_argument("--plan", action="store_true",
                   help="run nothing: the rungs, the stages each reruns, projected cost")
    p.add_argument("--timings", type=Path, default=None,
                   help="the run whose stage times project the cost (default: the base)")
    p.add_argument("--write-preset", type=Path, default=None,
                   help="write the proposed budget preset to this YAML file")
    p.add_argument("--same-lr", type=float, default=None,
                   help="the control's learning rate (default: the run's ippo.learning_rate)")
    p.add_argument("--same-beta", type=float, default=None,
                   help="the control's beta (default: the schema's PriorConfig beta)")
    p.add_argument("--note", default="",
                   help="how the runs (or the timings run) were run, for the page")
    p.add_argument("overrides", nargs="*", help="the base run's overrides (key=value)")
    return p


def main(argv: list[str] | None = None) -> int:
    """The command line: one ``error:`` line and exit 2 on bad input."""
    from sumo_grid.atomic import write_text_atomic, write_with_atomic
    from sumo_grid.console import error_line
    from sumo_grid.launch import current_bundle, error_text
    from sumo_grid.signals import EXIT_CODE, Terminated, end_on_sigterm

    args = parser().parse_intermixed_args(argv)
    end_on_sigterm()  # a rung's pools closed and its stage's time kept, as a run's are
    try:
        args.axes = parse_axes(args.axes)
        args.rungs = parse_rungs(args.rungs)
        ladder = build(args)
        # The base's bundle holds its finished stages' timings: a clone has bundles only,
        # and a base folder here may hold only the stages a rung took from it.
        timings = args.timings or current_bundle(ladder.base_cfg) or ladder.base_dir
        minutes: Minutes | None = None
        if RunLayout(timings).run_json.is_file():
            def minutes(cfg: DictConfig) -> dict[str, tuple[float, str]]:
                return stage_minutes(timings, cfg)
        elif args.timings is not None:
            raise LadderError(f"--timings {args.timings}: no run.json there. Fix: name a "
                              "run folder with finished stages")
        if not args.plan:
            climb(ladder, args.all_rungs, run=not args.bundled)
    except KeyboardInterrupt as err:
        how = "terminated (SIGTERM)" if isinstance(err, Terminated) else "interrupted"
        error_line(f"{how}: finished rungs and stages are kept; rerun the same command "
                   "to resume")
        return EXIT_CODE if isinstance(err, Terminated) else 130
    except Exception as err:  # the command line's contract: one line, no traceback
        text = str(err) if isinstance(err, LadderError) else error_text(err)
        print(text if text.startswith("error:") else f"error: {' '.join(text.split())}",
              file=sys.stderr)
        return 2
    choices = {n: choose({k: verdicts(r.claims) for k, r in by.items()})
               for n, by in ladder.results.items() if by}
    settings = proposal(choices, ladder.rungs)
    note = ("Projected minutes: the stages each rung reruns, each at its CPU minutes in "
            f"the timings run ({'the base' if args.timings is None else args.timings.name}"
            ") times its work at the rung over its work there (`analysis.study_time`), "
            "a stage still under way there at its logged rate (wall minutes); one core-pair "
            "machine." if minutes is not None else
            "No run with stage times to project the cost from (`--timings RUN`).")
    costs = cost_table(ladder, minutes)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    text = page(ladder, command_line(args), args.out, choices, costs, note, settings,
                command_line(args, plan=True) if args.plan else None, args.note)
    for name, by_rung in ladder.results.items():
        if by_rung:
            plot_axis(AXES[name], by_rung, args.out.with_name(f"{args.out.stem}_{name}.png"),
                      f"Budget ladder, {where(ladder.base_cfg)}")
            found = top_curves(name, by_rung)
            if found is not None:
                from sumo_grid.report.figures import finetune_curves

                finetune_curves([found[0].run], curves_png(args.out, name))
    rows = figure_rows(ladder.results)
    if len(rows):
        write_with_atomic(args.out.with_suffix(".csv"), lambda tmp: rows.to_csv(tmp, index=False))
    write_text_atomic(args.out, text + "\n")
    print(f"budget ladder: {args.out}")
    if args.write_preset is not None:
        if not choices:
            print("error: --write-preset: no rung has finished, so there is no proposal. "
                  "Fix: run the ladder without --plan first", file=sys.stderr)
            return 2
        write_text_atomic(args.write_preset,
                          preset_text(str(ladder.base_cfg.budget), settings,
                                      args.out.name if args.out.is_absolute()
                                      else args.out.as_posix(), choices))
        print(f"preset: {args.write_preset}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
