"""The budget ladder (``analysis.budget_ladder``): its choice rule and settling rule on toy
claims, the stages each axis reruns (the pipeline's own fingerprints), bad input answered
with one ``error:`` line, and the whole ladder climbed on the tiny drivers' run: its rung
folders, only the affected stages run again, its page, plots, CSV and preset, and a
second climb that reruns nothing."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from omegaconf import OmegaConf

from sumo_grid.analysis import budget_ladder as bl
from sumo_grid.launch import compose
from sumo_grid.report.claims import INCONCLUSIVE, REFUTED, REPRODUCED, Claim
from sumo_grid.report.statistics import EPISODES, Estimate
from sumo_grid.study.layout import RunLayout

TINY = ["scenario=4lane", "simulator=sumo", "seed=0", "budget=tiny",
        "record.demonstrators=drivers", "record.epsilons=[1.0,0.0]"]
"""The ``tiny_drivers_run`` fixture's configuration."""


def est(mean: float, half: float = 1.0) -> Estimate:
    return Estimate(mean, mean - half, mean + half, 30, EPISODES)


def claim(name: str, verdict: str, grid: float, bc: float, mode: str = "greedy") -> Claim:
    return Claim(name, verdict, [], mode, "-", {"GRID": est(grid), "BC": est(bc)})


def test_a_verdict_that_flips_at_the_top_rung_picks_the_top_rung_unconfirmed():
    by_rung = {1: {("a", "greedy"): INCONCLUSIVE, ("b", "greedy"): REPRODUCED},
               4: {("a", "greedy"): INCONCLUSIVE, ("b", "greedy"): REPRODUCED},
               16: {("a", "greedy"): REPRODUCED, ("b", "greedy"): REPRODUCED}}
    choice = bl.choose(by_rung)
    assert (choice.multiple, choice.confirmed) == (16, False)
    assert choice.changes == ((4, 16, "a", "greedy", INCONCLUSIVE, REPRODUCED),)


def test_without_a_flip_the_cheapest_rung_is_chosen_and_confirmed():
    same = {("a", "greedy"): REFUTED, ("a", "sampled"): INCONCLUSIVE}
    choice = bl.choose({1: same, 4: dict(same), 16: dict(same)})
    assert (choice.multiple, choice.confirmed, choice.changes) == (1, True, ())
    alone = bl.choose({1: same})
    assert (alone.multiple, alone.confirmed) == (1, False)  # nothing above it says it holds


def test_a_flip_low_on_the_ladder_picks_the_rung_above_it():
    by_rung = {1: {("a", "greedy"): REFUTED}, 4: {("a", "greedy"): REPRODUCED},
               16: {("a", "greedy"): REPRODUCED}}
    assert (bl.choose(by_rung).multiple, bl.choose(by_rung).confirmed) == (4, True)
    # A claim the report has at one rung only counts as a change.
    missing = {1: {("a", "greedy"): REFUTED}, 4: {}}
    assert bl.choose(missing).changes[0][-1] == bl.NOT_ASSESSED


def test_a_control_that_replaces_its_axis_is_proposed_with_its_own_settings(tmp_path):
    """The AIRL axis' verdicts judge the termination bias, so its absorbing-state control
    stands in for it: the control's rung and its absorbing state are proposed, not the
    axis' (larger) rung; the fine-tuning control, which replaces nothing, adds nothing."""
    base = compose(TINY)
    updates = base.baselines.airl.ppo.updates

    def rungs(name: str) -> list[bl.Rung]:
        return bl.rungs_of(bl.AXES[name], base, [1, 4, 16], tmp_path / "base", tmp_path / "l")

    names = ("airl", "airl_absorbing", "finetune", "finetune_same")
    ladder = {n: rungs(n) for n in names}
    choices = {"airl": bl.Choice(16, False, ()), "airl_absorbing": bl.Choice(4, True, ()),
               "finetune": bl.Choice(4, True, ()), "finetune_same": bl.Choice(16, False, ())}
    settings = bl.proposal(choices, ladder)
    assert settings["baselines.airl.ppo.updates"] == 4 * updates
    assert settings["baselines.airl.absorbing"] is True
    # finetune_same's keys are the fine-tuning axis' (the larger: x16); its learning
    # rates and betas stay out.
    assert settings["finetune.ppo.updates"] == 16 * base.finetune.ppo.updates
    assert not any(k.endswith(("learning_rate", "beta")) for k in settings)
    # Without its control climbed, the AIRL axis is proposed as it is.
    alone = bl.proposal({"airl": choices["airl"]}, ladder)
    assert alone == {"baselines.airl.ppo.updates": 16 * updates}
    # The preset says what it stands on: every axis' rung, and what was not climbed.
    text = bl.preset_text("tiny", settings, "ladder.md", choices)
    header = " ".join(line[2:] for line in text.splitlines() if line.startswith("# "))
    assert "airl x16 (unconfirmed; replaced by airl_absorbing)" in header
    assert "airl_absorbing x4 (confirmed)" in header
    assert "Not climbed, left at budget=tiny's value: recorded, generalist, bc_demos" in header
    preset = OmegaConf.create(text)
    assert preset.baselines.airl.absorbing is True
    assert preset.baselines.airl.ppo.updates == 4 * updates


def test_an_axis_settles_where_no_verdict_changes_and_no_figure_leaves_its_interval():
    low = [claim("GRID above BC", INCONCLUSIVE, 10.0, 9.5)]
    near = [claim("GRID above BC", INCONCLUSIVE, 10.6, 9.0)]  # inside [9, 11], [8.5, 10.5]
    far = [claim("GRID above BC", INCONCLUSIVE, 12.0, 9.0)]  # GRID left its interval
    flipped = [claim("GRID above BC", REPRODUCED, 10.2, 9.4)]
    assert bl.settled(low, near)
    assert not bl.settled(low, far)
    assert bl.compared(low, far) == {"GRID above BC (greedy): GRID": True,
                                     "GRID above BC (greedy): BC": False}
    assert not bl.settled(low, flipped)
    # A figure without an interval (a reward claim of one run) cannot be judged: passed
    # over beside judged ones, and alone it settles nothing.
    no_interval = Claim("R_g rewards speed", INCONCLUSIVE, [], "recordings", "-",
                        {"R_g": Estimate(0.2, None, None, 1, "runs")})
    assert bl.settled([*low, no_interval], [*near, no_interval])
    assert bl.compared([no_interval], [no_interval]) == {}
    assert not bl.settled([no_interval], [no_interval])


def test_the_claims_a_rung_moves_are_those_whose_figures_differ_between_rungs():
    def result(k: int, finetuned: float) -> bl.RungResult:
        rung = bl.Rung("finetune", k, {}, Path(f"rung-x{k}"))
        return bl.RungResult(rung, [claim("GRID above BC", INCONCLUSIVE, 10.0, 9.5),
                                    claim("GRID fine-tunes best", INCONCLUSIVE, finetuned, 0.3),
                                    claim("GRID fine-tunes best", INCONCLUSIVE, finetuned, 0.3,
                                          mode="sampled")], [])

    moving, still = bl.moving_claims({1: result(1, 0.2), 4: result(4, 0.6)})
    assert (moving, still) == (["GRID fine-tunes best"], ["GRID above BC"])
    # A claim the report has at one rung only moves; one rung alone moves nothing.
    gone = result(4, 0.2)
    gone.claims = gone.claims[:1]
    assert bl.moving_claims({1: result(1, 0.2), 4: gone})[0] == ["GRID fine-tunes best"]
    assert bl.moving_claims({1: result(1, 0.2)})[0] == []


def test_a_curve_has_plateaued_where_its_last_change_is_inside_its_interval():
    def point(policy, update, lane, lane_se, ret, ret_se):
        return {"policy": policy, "update": update, "held_out_abs": lane,
                "held_out_abs_se": lane_se, "return": ret, "return_se": ret_se}

    curves = pd.DataFrame([
        point("grid", 0, 0.0, 0.01, 30.0, 1.0), point("grid", 32, 0.50, 0.05, 28.0, 1.0),
        point("grid", 64, 0.55, 0.05, 27.0, 1.0),          # +0.05 < 1.96 * 0.071
        point("bc", 32, 0.30, 0.02, 20.0, 1.0), point("bc", 64, 0.60, 0.02, 20.5, 1.0),
        point("right", 32, 0.10, 0.05, 20.0, 0.5), point("right", 64, 0.12, 0.05, 26.0, 0.5),
        point("airl", 64, 0.5, 0.1, 10.0, 1.0)])          # one point: nothing to compare
    table = bl.curve_plateau(curves).set_index("updates", append=True)["plateaued"]
    assert list(table) == ["yes", "no (held-out lane moved)", "no (return moved)"]
    assert [u for _, u in table.index] == ["32 -> 64"] * 3


def test_bad_input_is_one_error_line(capsys, tmp_path):
    out = str(tmp_path / "l.md")
    for argv, words in ((["--axes", "finetune,speed"], "unknown axis speed"),
                        (["--rungs", "0,4"], "at least 1"),
                        (["--rungs", "1,x"], "whole multiples"),
                        (["--axes", ""], "unknown axis")):
        assert bl.main([*argv, "--out", out]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and words in err, err
        assert len(err.strip().splitlines()) == 1
    assert bl.main(["--plan", "--out", out, "budget=nosuch"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "budget=nosuch" in err
    assert not Path(out).exists()


def test_each_axis_reruns_the_stages_its_keys_feed(tmp_path):
    base = compose([*TINY, f"out={tmp_path / 'base'}"])
    expected = {
        "recorded": ["record", "grid", "generalist", "baselines", "finetune", "evaluate"],
        "generalist": ["generalist", "finetune", "evaluate"],
        "finetune": ["finetune", "evaluate"],
        "finetune_same": ["finetune", "evaluate"],
        "bc_demos": ["record", "grid", "generalist", "baselines", "finetune", "evaluate"],
        "airl": ["baselines", "finetune", "evaluate"],
        "airl_absorbing": ["baselines", "finetune", "evaluate"]}
    assert list(expected) == list(bl.AXES)
    for name, stages in expected.items():
        rungs = bl.rungs_of(bl.AXES[name], base, [1, 4], tmp_path / "base", tmp_path / "l")
        assert rungs[0].base is not bl.AXES[name].control
        top = rungs[-1]
        assert top.out == tmp_path / "l" / f"base-{name}-x4"
        for key in bl.AXES[name].keys:
            assert top.settings[key] == 4 * OmegaConf.select(base, key)
        cfg = bl.compose_rung([*TINY, f"out={tmp_path / 'base'}"], top, None)
        assert bl.reruns(base, cfg) == stages, name
    control = bl.rungs_of(bl.AXES["finetune_same"], base, [1], tmp_path / "base",
                          tmp_path / "l")[0]
    # Every prior at the run's IPPO learning rate and one beta; the specialist keeps its own.
    assert {control.settings[f"finetune.{p}.learning_rate"]
            for p in ("grid", "bc", "airl", "wrong")} == {float(base.ippo.learning_rate)}
    assert len({control.settings[f"finetune.{p}.beta"] for p in ("grid", "bc", "airl",
                                                                  "wrong")}) == 1
    assert not any(k.startswith("finetune.right") for k in control.settings)
    # The AIRL control: an absorbing state at every rung, the base's included.
    absorbing = bl.rungs_of(bl.AXES["airl_absorbing"], base, [1], tmp_path / "base",
                            tmp_path / "l")[0]
    assert absorbing.settings == {"baselines.airl.ppo.updates": base.baselines.airl.ppo.updates,
                                  "baselines.airl.absorbing": True}


def test_a_rung_with_its_taken_stages_in_its_own_folder_needs_no_base_run(tmp_path):
    """A rung unpacked from its carry on a new machine (no base run folder there) goes on
    without running the base: only a stage it takes from the base and finds finished in
    neither folder makes the base run first, and then only the stages the rung takes."""
    from sumo_grid.launch import config_prints

    base_dir, rung_dir = tmp_path / "base", tmp_path / "rung"
    cfg = compose([*TINY, f"out={rung_dir}", "record.episodes=4"])
    prints = config_prints(cfg)
    runs = bl.reruns(compose(TINY), cfg)
    taken = [s for s in prints if s not in runs]
    assert "record" in runs and "rollout" in taken

    def finish(folder: Path, stages: list[str], print_of=prints.get) -> None:
        for stage in stages:
            layout = RunLayout(folder)
            layout.stage(stage).mkdir(parents=True, exist_ok=True)
            layout.fingerprint(stage).write_text(print_of(stage))
            layout.metrics(stage).write_text("{}")

    assert bl.base_stages(base_dir, cfg, runs) == taken  # nothing anywhere: run them
    finish(rung_dir, taken)
    assert bl.base_stages(base_dir, cfg, runs) == []  # the carry has them
    shutil.rmtree(rung_dir)
    finish(base_dir, taken)
    assert bl.base_stages(base_dir, cfg, runs) == []  # the base has them, to copy
    finish(base_dir, taken[:1], print_of=lambda s: "another budget's")
    assert bl.base_stages(base_dir, cfg, runs) == taken  # another fingerprint does not do


def test_a_rung_seeded_from_the_bases_bundle_alone_runs_only_the_stages_it_takes(
        tiny_drivers_run, tmp_path, capsys):
    """On a new machine the base run is its bundle alone (no run folder): a rung that
    takes the base's rollout makes the base run its rollout, not its whole study (at the
    study's budgets: not its generalists' hours)."""
    base, _ = tiny_drivers_run
    bundles, gone = tmp_path / "bundles", tmp_path / "runs" / base.name
    shutil.copytree(base / "bundle", bundles / base.name)
    argv = ["--scenario", "4lane", "--simulator", "sumo", "--seed", "0", "--axes",
            "recorded", "--rungs", "1,2", "--all-rungs", "--base", str(gone),
            "--ladder-dir", str(tmp_path / "ladder"), "--bundles", str(bundles),
            "--out", str(tmp_path / "page.md"), *TINY[3:], "progress=false"]
    assert bl.main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert f"base run {gone}: running (or resuming) its rollout stages" in printed
    assert sorted(p.name for p in gone.iterdir() if p.is_dir()) == ["rollout"]
    rung = tmp_path / "ladder" / f"{base.name}-recorded-x2"
    assert (bundles / rung.name / "manifest.json").is_file()
    assert timing(rung, "rollout") == timing(gone, "rollout")  # copied from the base
    # The plan projects from the base's bundle, not from the rollout-only folder here.
    top = argv.index("--rungs") + 1
    assert bl.main([*argv[:top], "1,2,4", *argv[top + 1:], "--plan"]) == 0
    plan = (tmp_path / "page.md").read_text()
    assert "not measured" not in plan and "record.episodes=" in plan


def timing(run: Path, stage: str) -> dict:
    return json.loads((run / stage / "timing.json").read_text())


def climb(base: Path, tmp_path: Path, axes: str) -> tuple[list[str], Path, Path]:
    """The ladder's command line over the tiny drivers' run (rungs 1 and 2)."""
    ladder_dir, out = tmp_path / "ladder", tmp_path / "docs" / "budget_ladder.md"
    return (["--scenario", "4lane", "--simulator", "sumo", "--seed", "0", "--axes", axes,
             "--rungs", "1,2", "--base", str(base), "--ladder-dir", str(ladder_dir),
             "--out", str(out), "--write-preset", str(tmp_path / "study.yaml"), *TINY[3:],
             "progress=false"], ladder_dir, out)


STAGES_RUN = {"finetune": {"finetune", "evaluate"},
              "airl": {"baselines", "finetune", "evaluate"}}


def check_ladder(base: Path, tmp_path: Path, axes: list[str], capsys) -> None:
    argv, ladder_dir, out = climb(base, tmp_path, ",".join(axes))
    assert bl.main(argv) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    rungs = {a: ladder_dir / f"{base.name}-{a}-x2" for a in axes}
    for axis, rung in rungs.items():
        assert (rung / "bundle" / "manifest.json").is_file(), axis
        assert f"[ladder] {axis} x2" in printed
        for stage in ("rollout", "record", "grid", "generalist", "baselines", "finetune",
                      "evaluate"):
            same = timing(rung, stage) == timing(base, stage)
            assert same is (stage not in STAGES_RUN[axis]), (axis, stage)  # copied, or run
    config = json.loads((rungs[axes[0]] / "run.json").read_text())["config"]
    if "finetune" in rungs:
        assert (config["finetune"]["ppo"]["updates"], config["finetune"]["curve_every"]) \
            == (4, 2)  # tiny's 2 and 1, doubled
    text = out.read_text()
    for part in ("# Budget ladder", "Regenerate with: `python -m sumo_grid.analysis."
                 "budget_ladder", "## Proposed `budget=study`", "| x1 ", "| x2 ",
                 "Every figure at every rung", "GRID's return is above BC's",
                 "training env steps"):
        assert part in text, part
    for axis in axes:
        assert f"## {bl.AXES[axis].label} (`{axis}`)" in text
        assert out.with_name(f"budget_ladder_{axis}.png").stat().st_size > 10_000
    if "finetune" in axes:  # the top rung's curves, and whether they have plateaued
        assert "Fine-tuning curves at the top rung (x2)" in text and "plateaued" in text
        assert out.with_name("budget_ladder_finetune_curves.png").stat().st_size > 10_000
    rows = pd.read_csv(out.with_suffix(".csv"))
    assert set(rows["axis"]) == set(axes) and set(rows["rung"]) == {1, 2}
    assert set(rows["verdict"]) <= {REPRODUCED, REFUTED, INCONCLUSIVE}
    preset = OmegaConf.load(tmp_path / "study.yaml")
    assert preset.finetune.ppo.updates in (2, 4) and list(preset.grid.seeds) == [0, 1]
    # Climbed again: every rung is read from its bundle, nothing runs.
    before = {a: timing(r, "evaluate") for a, r in rungs.items()}
    assert bl.main(argv) == 0
    again = capsys.readouterr().out
    assert "running" not in again and again.count("not rerun") == len(axes)
    assert {a: timing(r, "evaluate") for a, r in rungs.items()} == before
    # --bundled runs nothing: a rung above without a bundle is marked "not run yet", and
    # the page is made from the rungs that have one (--all-rungs: x2 may have settled).
    top = argv.index("--rungs") + 1
    bundled = [*argv[:top], "1,2,4", *argv[top + 1:], "--bundled", "--all-rungs"]
    assert bl.main(bundled) == 0, capsys.readouterr().err
    printed = capsys.readouterr().out
    assert "running" not in printed and printed.count("no bundle, not run") == len(axes)
    assert not any(ladder_dir.glob("*-x4"))
    text = out.read_text()
    assert "x4 not run yet" in text and "--rungs 1,2,4" in text and "--bundled" in text
    assert set(pd.read_csv(out.with_suffix(".csv"))["rung"]) == {1, 2}
    nothing = [*bundled, "--base", str(tmp_path / "no-such-run")]
    assert bl.main(nothing) == 2
    assert "--bundled: the base run no-such-run has no bundle" in capsys.readouterr().err


def test_the_ladder_on_the_tiny_run(tiny_drivers_run, tmp_path, capsys):
    check_ladder(tiny_drivers_run[0], tmp_path, ["finetune"], capsys)


@pytest.mark.expensive
def test_two_axes_of_the_ladder_on_the_tiny_run(tiny_drivers_run, tmp_path, capsys):
    check_ladder(tiny_drivers_run[0], tmp_path, ["finetune", "airl"], capsys)


def test_the_plan_runs_nothing_and_names_each_rungs_stages(tiny_drivers_run, tmp_path, capsys):
    base, _ = tiny_drivers_run
    out = tmp_path / "plan.md"
    argv = ["--scenario", "4lane", "--axes", "generalist", "--rungs", "1,4", "--base",
            str(base), "--ladder-dir", str(tmp_path / "l"), "--out", str(out), "--plan",
            *TINY[3:]]
    assert bl.main(argv) == 0, capsys.readouterr().err
    text = out.read_text()
    assert "Not yet run" in text and "generalist.ppo.updates=8" in text
    assert "generalist, finetune, evaluate" in text
    assert not (tmp_path / "l").exists()
    # The projection scales the base's measured CPU time by the stages' work.
    minutes = bl.stage_minutes(base, compose([*TINY, "generalist.ppo.updates=8"]))
    assert minutes["generalist"][1] == "CPU"
    measured = timing(base, "generalist")["cpu_s"] / 60
    assert minutes["generalist"][0] == pytest.approx(4 * measured)


class CountingRelabel:
    """The identity relabelling with resumable counters, as the generalists' hooks
    (``rl.general_reward_hook``) count their calls into the stage's metrics."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, learner, batch):
        self.calls += 1
        return batch.rewards

    def state_dict(self):
        return {"calls": self.calls}

    def load_state_dict(self, state):
        self.calls = int(state["calls"])


@pytest.mark.parametrize("overlap", [False, True], ids=["lockstep", "overlap"])
def test_a_continued_generalist_rung_equals_one_trained_from_scratch(tmp_path, overlap):
    """The generalist axis' rung x2 continued from x1's training state
    (``continue_training``) ends with the same weights, checkpoints and counters as x2
    trained from scratch, on the tiny budget's PPO settings in real SUMO. The trainings
    are ``rl.training.train``'s, as the stage calls it, on the environment's reward (the
    stage's GRID reward needs a fitted model; the relabelling is orthogonal to what is
    tested); the lower rung's stage is marked finished by hand. A lower rung whose training
    state has another resume key is not continued (it would start over)."""
    import torch

    from sumo_grid.envs.pool import EnvPool, EnvSpec
    from sumo_grid.policies.folder import load_policy
    from sumo_grid.policies.team import LearnerMap
    from sumo_grid.rl import checkpoint as ckpt
    from sumo_grid.rl import training
    from sumo_grid.rl.ppo_settings import generalist_settings
    from sumo_grid.rl.resume import generalist_key
    from sumo_grid.stages.generalist import LEARNER
    from sumo_grid.study.layout import RunLayout

    GRID_PRINT = "tiny grid"  # the grid stage's fingerprint both rungs take
    extra = [f"ippo.overlap={str(overlap).lower()}"]
    low, high, scratch = (RunLayout(tmp_path / n) for n in ("low", "high", "scratch"))
    cfgs = {low: compose([*TINY, *extra, f"out={low.root}"]),
            high: compose([*TINY, *extra, f"out={high.root}", "generalist.ppo.updates=4"])}
    cfgs[scratch] = cfgs[high]
    assert generalist_settings(cfgs[low]).updates == 2

    def train(layout: RunLayout) -> tuple[dict, CountingRelabel, list[str]]:
        hook, logs = CountingRelabel(), []
        ppo = generalist_settings(cfgs[layout])
        key = generalist_key(cfgs[layout], GRID_PRINT, "generalist")  # the stage's key
        out = training.train(ppo, pool, layout.training("generalist"), seed=0, key=key,
                             learners=LearnerMap.shared(list(pool.possible_agents), LEARNER),
                             relabel=hook, trainer="generalist", progress=False,
                             log=logs.append, policy_dirs={LEARNER: layout.policy("generalist")})
        return out, hook, logs

    with EnvPool(EnvSpec("4lane", "sumo", {"duration": 5}), 2) as pool:
        train(low)
        assert not bl.continue_training(low.root, cfgs[high])  # the stage is not finished
        (low.stage("generalist") / "metrics.json").write_text("{}")
        low.fingerprint("generalist").write_text("lower rung\n")
        low.fingerprint("grid").parent.mkdir(parents=True)
        # A training state of another resume key (an older key rule) would not resume:
        # nothing is copied, and the ladder says which file holds which key.
        low.fingerprint("grid").write_text("another grid\n")
        stale = bl.stale_training(low.root, cfgs[high])
        assert stale and str(low.training("generalist") / "resume.pt") in stale
        assert not bl.continue_training(low.root, cfgs[high])
        assert not high.stage("generalist").exists()
        low.fingerprint("grid").write_text(GRID_PRINT + "\n")
        assert bl.stale_training(low.root, cfgs[high]) is None
        assert bl.continue_training(low.root, cfgs[high])
        # The lower rung's final checkpoint is one a 4-update training does not keep.
        assert ckpt.saved_updates(high.training("generalist") / "checkpoints") == []
        continued, continued_hook, logs = train(high)
        fresh, fresh_hook, _ = train(scratch)
    assert any("resuming after update 2 of 4" in m for m in logs)
    assert continued["updates"] == fresh["updates"] == 4
    assert continued["env_steps"] == fresh["env_steps"]
    assert continued["checkpoints"] == fresh["checkpoints"] == [4]
    assert continued_hook.calls == fresh_hook.calls == 4
    a = load_policy(high.policy("generalist")).module.state_dict()
    b = load_policy(scratch.policy("generalist")).module.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    columns = ["update", "env_steps"]
    assert (pd.read_csv(high.training("generalist") / "updates.csv")[columns]
            .equals(pd.read_csv(scratch.training("generalist") / "updates.csv")[columns]))
    # A rung that has a generalist folder of its own keeps it.
    assert not bl.continue_training(low.root, cfgs[high])


def test_a_continued_rung_is_projected_at_the_cost_of_its_extra_updates(tmp_path):
    """The plan's cost of a generalist rung counts the generalist stage's updates beyond
    the rung below's (it continues those trainings); other axes' rungs cost whole."""
    args = bl.parser().parse_intermixed_args(
        ["--scenario", "4lane", "--base", str(tmp_path / "base"), "--ladder-dir",
         str(tmp_path / "l"), "--out", str(tmp_path / "plan.md"), *TINY[3:]])
    args.axes, args.rungs = bl.parse_axes("generalist,finetune"), [1, 4, 16]
    ladder = bl.build(args)

    def minutes(cfg):  # a stage's minutes: one per PPO update of the stage
        return {"generalist": (float(cfg.generalist.ppo.updates), "CPU"),
                "finetune": (float(cfg.finetune.ppo.updates), "CPU"), "evaluate": (1.0, "CPU")}

    table = bl.cost_table(ladder, minutes).set_index(["axis", "rung"])["projected (min)"]
    # tiny: generalist.ppo.updates 2 and finetune.ppo.updates 2 at x1
    assert table[("generalist", "x4")] == str((8 - 2) + 2 + 1)
    assert table[("generalist", "x16")] == str((32 - 8) + 2 + 1)
    assert table[("finetune", "x4")] == str(8 + 1)
    assert table[("finetune", "x16")] == str(32 + 1)


def test_a_rung_above_one_done_only_in_its_bundle_is_projected_whole(tmp_path):
    """A rung below that is done in its bundle (run on another machine: no folder here)
    holds no training state, so the rung above trains from scratch: the plan projects its
    whole cost and says why; the rungs whose lower rung runs here first still continue."""
    from sumo_grid import launch
    from sumo_grid.study import bundle as bundles

    args = bl.parser().parse_intermixed_args(
        ["--scenario", "4lane", "--base", str(tmp_path / "base"), "--ladder-dir",
         str(tmp_path / "l"), "--bundles", str(tmp_path / "b"),
         "--out", str(tmp_path / "plan.md"), *TINY[3:]])
    args.axes, args.rungs = bl.parse_axes("generalist"), [1, 4, 16]
    ladder = bl.build(args)
    x4 = ladder.cfgs[("generalist", 4)]
    # x4's bundle as another machine published it; a bundle's manifest lists its files
    # (none needed here) and the stage prints the reader matches.
    published = tmp_path / "b" / Path(str(x4.out)).name
    published.mkdir(parents=True)
    (published / bundles.MANIFEST).write_text(json.dumps(
        {"bundle_format": bundles.BUNDLE_FORMAT, "stages": launch.config_prints(x4),
         "files": {}}))
    assert launch.current_bundle(x4) == published

    def minutes(cfg):
        return {"generalist": (float(cfg.generalist.ppo.updates), "CPU"),
                "finetune": (float(cfg.finetune.ppo.updates), "CPU"), "evaluate": (1.0, "CPU")}

    table = bl.cost_table(ladder, minutes).set_index(["axis", "rung"])["projected (min)"]
    assert table[("generalist", "x4")] == str((8 - 2) + 2 + 1)  # the base runs here first
    assert table[("generalist", "x16")] == str(32 + 2 + 1)
    x4_rung = next(r for r in ladder.rungs["generalist"] if r.multiple == 4)
    why = bl.will_not_continue(x4_rung, x4, ladder.cfgs[("generalist", 16)])
    assert why is not None and "holds no training state" in why


@pytest.mark.expensive
def test_the_generalist_axis_continues_the_rung_below_to_the_same_weights(
        tiny_drivers_run, tmp_path, capsys):
    """On the tiny drivers' run: the generalist axis' rung x2 continues the base's
    generalist trainings (its GRID reward and controls included) and ends with the
    weights of the same rung's generalist stage trained from scratch."""
    import torch

    from sumo_grid import launch
    from sumo_grid.policies.folder import load_policy
    from sumo_grid.stages.generalist import generalists
    from sumo_grid.study.layout import RunLayout

    base, _ = tiny_drivers_run
    argv, ladder_dir, _ = climb(base, tmp_path, "generalist")
    assert bl.main(argv) == 0, capsys.readouterr().err
    assert "the generalist trainings from x1 to continue" in capsys.readouterr().out
    rung = RunLayout(ladder_dir / f"{base.name}-generalist-x2")
    scratch = compose([*TINY, "generalist.ppo.updates=4", f"out={tmp_path / 'scratch'}",
                       "stages=[generalist]", "progress=false"])
    assert "generalist" not in bl.seed_from_base(base, scratch)
    launch.run(scratch)
    fresh = RunLayout(tmp_path / "scratch")
    continued, scratch_metrics = (json.loads(r.metrics("generalist").read_text())
                                  for r in (rung, fresh))
    assert continued["evaluation"] == scratch_metrics["evaluation"]
    for key in ("updates", "env_steps", "checkpoints"):
        assert continued["training"][key] == scratch_metrics["training"][key], key
    assert continued["grid_calls"] == scratch_metrics["grid_calls"]
    assert continued["training"]["env_steps_this_run"] \
        == continued["training"]["env_steps"] // 2  # it trained the extra updates only
    for g in generalists():
        if not rung.policy(g.method).is_dir():
            continue
        a = load_policy(rung.policy(g.method)).module.state_dict()
        b = load_policy(fresh.policy(g.method)).module.state_dict()
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), g.method


def test_the_committed_budget_study_is_the_ladders_proposal_from_its_committed_page():
    """``budget=study`` is written by the ladder, never by hand: the choice rule over the
    verdicts of the committed page's CSV (every rung of every axis climbed) proposes
    exactly the settings where the preset differs from budget=default."""
    root = Path(__file__).resolve().parents[1]
    rows = pd.read_csv(root / "docs" / "results" / "budget_ladder.csv")
    base = compose(["scenario=4lane_paper", "simulator=sumo", "seed=0",
                    "record.demonstrators=drivers"])
    choices, rungs = {}, {}
    for name, axis_rows in rows.groupby("axis", sort=False):
        by_rung = {int(k): {(c, m): v for c, m, v in zip(g["claim"], g["mode"], g["verdict"],
                                                         strict=True)}
                   for k, g in axis_rows.groupby("rung")}
        choices[name] = bl.choose(by_rung)
        rungs[name] = bl.rungs_of(bl.AXES[name], base, sorted(by_rung), Path("base"),
                                  Path("ladder"))
    settings = bl.proposal(choices, rungs)
    assert settings  # the page has climbed rungs
    study = compose(["scenario=4lane_paper", "simulator=sumo", "seed=0",
                     "record.demonstrators=drivers", "budget=study"])
    for key, value in settings.items():
        assert OmegaConf.select(study, key) == value, key
    default = OmegaConf.to_container(base, resolve=True)
    mine = OmegaConf.to_container(study, resolve=True)

    def flat(node: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in node.items():
            out |= flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
        return out

    differ = {k for k, v in flat(mine).items() if flat(default).get(k) != v}
    assert differ - {"budget", "out"} == set(settings)
