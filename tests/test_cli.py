"""``python -m sumo_grid.run``: a real subprocess run with a tiny budget, caching, errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sumo_grid.run import compose, expand_sweeps


def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "sumo_grid.run", *args], capture_output=True,
                          text=True, timeout=timeout, check=False)


def test_rollout_stage_smoke(tmp_path):
    out = tmp_path / "run"
    proc = run_cli("scenario=4lane", "budget=tiny", f"out={out}", "stages=[rollout]",
                   "progress=false")
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "rollout" / "metrics.json").read_text())
    assert set(metrics["policies"]) == {"idle", "random"}
    idle = metrics["policies"]["idle"]["per_agent"]["agent_0"]
    assert idle["length"]["mean"] == 5 and len(idle["lane_occupancy_sumo"]) == 4
    assert metrics["policies"]["idle"]["all"]["vehicle_episodes"] == 3
    assert (out / "rollout" / "table.md").read_text().startswith("| policy")
    record = json.loads((out / "run.json").read_text())
    assert record["config"]["seed"] == 0 and record["config"]["budget"] == "tiny"
    again = run_cli("scenario=4lane", "budget=tiny", f"out={out}", "stages=[rollout]",
                    "progress=false")
    assert again.returncode == 0 and "up to date" in again.stdout
    changed = run_cli("scenario=4lane", "budget=tiny", f"out={out}", "stages=[rollout]",
                      "progress=false", "rollout.episodes=2")
    assert changed.returncode == 0 and "running" in changed.stdout


@pytest.mark.parametrize(("args", "fragment"), [
    (["scenaro=4lane"], "unknown key 'scenaro'"),
    (["seed=abc"], "could not be converted"),
    (["scenario=nope"], "no scenario named 'nope'"),
    (["stages=[train]"], "unknown stage(s) train"),
    (["budget=huge"], "budget=huge: no such preset. Fix: use one of default, paper, study, tiny ("),
    (["budget=tinyy"], "Fix: use one of default, paper, study, tiny ("),
    (["-m", "out=/tmp/a=b,c"], "the value of 'out' holds '='"),
    (["simulator=carla"], "simulator=carla"),
    (["grid.overrides.epochs=1"], "+grid.overrides.epochs=1"),
    (["ippo.headway_penalty=3"], "unknown key 'ippo.headway_penalty'"),
    (["record.demonstrators=humans"], "record.demonstrators=humans: not a population. Fix:"),
    (["record.demonstrators=drivers", "record.epsilons=[2]"], "each in [0, 1]"),
])
def test_bad_command_line_is_one_line(tmp_path, capsys, args, fragment):
    """``main``, the function the console script calls, in this process: an interpreter
    start per case would cost seconds each; the next test runs one case as a command."""
    from sumo_grid.run import main

    assert main([*args, f"out={tmp_path}"]) == 2
    assert_one_line(capsys.readouterr().err, fragment)


def test_a_bad_command_line_in_a_shell_is_one_line(tmp_path):
    proc = run_cli("scenario=nope", f"out={tmp_path}")
    assert proc.returncode == 2
    assert_one_line(proc.stderr, "no scenario named 'nope'")


def assert_one_line(stderr: str, fragment: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and fragment in lines[0], stderr
    assert "Traceback" not in stderr


def test_compose_typed_and_budgets():
    cfg = compose(["scenario=4lane", "budget=paper", "seed=3"])
    assert cfg.seed == 3 and cfg.rollout.episodes == 50 and cfg.out.endswith("seed3")
    assert cfg.budget == "paper"  # the resolved config names its preset
    assert compose([]).rollout.episodes == 3 and compose([]).budget == "default"


def test_a_value_holding_an_equals_sign_needs_no_quotes(tmp_path):
    cfg = compose([f"out={tmp_path}/lr=0.1"])
    assert cfg.out == f"{tmp_path}/lr=0.1"
    assert compose([f"out='{tmp_path}/a=b'"]).out == f"{tmp_path}/a=b"  # quoted still works


def test_sweeps_expand():
    assert expand_sweeps(["seed=0,1", "budget=tiny"]) == [["seed=0", "budget=tiny"],
                                                         ["seed=1", "budget=tiny"]]


def test_pipeline_order_is_explicit():
    import sumo_grid.stages  # noqa: F401
    from sumo_grid.pipeline import STAGES, order_stages

    study = ["rollout", "ippo", "record", "grid", "generalist", "baselines", "finetune",
             "evaluate"]
    order = [s for s in study if s in STAGES]  # the stages landed so far, in study order
    assert list(STAGES) == order and order[0] == "rollout" and order[-1] == "evaluate"
    with pytest.raises(ValueError, match="needs"):
        order_stages(tuple(reversed(order)))
    with pytest.raises(ValueError, match="every stage"):
        order_stages(("rollout", "ippo"))
    assert list(STAGES) == order  # a refused order changes nothing


def test_the_layouts_stage_names_are_the_registered_stages():
    """``check`` validates stage names against the run layout's list (so a refused config
    imports no stage): that list must be the registered stages, in their order."""
    import sumo_grid.stages  # noqa: F401
    from sumo_grid.pipeline import STAGES
    from sumo_grid.study.layout import STAGE_ORDER

    assert list(STAGE_ORDER) == list(STAGES)


HEAVY = ("torch", "pandas", "scipy", "highway_env", "libsumo", "ray", "matplotlib",
         "sumo_grid.stages")


def heavy_imports_of(argv: list[str]) -> tuple[int, list[str], str]:
    """``main(argv)`` in a fresh interpreter (this one has the libraries loaded): its exit
    code, the ``HEAVY`` modules it imported, and its stderr."""
    probe = ("import contextlib, io, json, sys\n"
             "from sumo_grid.run import main\n"
             "with contextlib.redirect_stdout(io.StringIO()):\n"
             f"    code = main({argv!r})\n"
             f"print(json.dumps([code, sorted(m for m in {HEAVY!r} if m in sys.modules)]))\n")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    code, imported = json.loads(proc.stdout.strip().splitlines()[-1])
    return code, imported, proc.stderr


def test_refused_config_imports_no_heavy_library():
    """A config refused by the check (here: no such scenario) exits before torch, pandas,
    scipy or the stages are imported."""
    code, imported, stderr = heavy_imports_of(["scenario=nope"])
    assert code == 2 and "no scenario named 'nope'" in stderr
    assert imported == []


def test_help_reads_the_stages_words_without_importing_them():
    """--help lists each stage with its function's docstring, read from the source (so it
    starts in a second, not the stages' import time): the same words an import gives."""
    import sumo_grid.stages  # noqa: F401  (registers the stages)
    from sumo_grid.pipeline import STAGES, stage_summaries

    want = {n: (s.run.__doc__ or "").strip().split("\n")[0] for n, s in STAGES.items()}
    assert stage_summaries(STAGES) == want and all(want.values())
    assert heavy_imports_of(["--help"])[:2] == (0, [])


def test_help_lists_groups_stages_and_every_key_with_its_docstring(capsys):
    from sumo_grid.conf.reference import keys
    from sumo_grid.conf.schema import RunConfig
    from sumo_grid.run import main

    assert main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "budget=default|paper|study|tiny" in text and "rollout " in text
    for key, doc in keys(RunConfig):
        if not key.endswith("."):
            assert f" {key} = " in text, key
        assert doc and doc in text, key  # every field of the schema has its docstring


def test_progress_bars_only_on_a_terminal_unless_asked(tmp_path, monkeypatch):
    from sumo_grid.console import PROGRESS_ENV, show_progress

    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    assert compose([]).progress is None  # the default: decided at run time
    assert show_progress(None) is sys.stderr.isatty()
    assert show_progress(True) and not show_progress(False)
    monkeypatch.setenv(PROGRESS_ENV, "1")
    assert show_progress(None) and not show_progress(False)
    monkeypatch.setenv(PROGRESS_ENV, "maybe")
    with pytest.raises(ValueError, match="use 1 or 0"):
        show_progress(None)
    # A run with stderr in a file: no bar in it, and run.json records that choice.
    out = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != PROGRESS_ENV}
    proc = subprocess.run([sys.executable, "-m", "sumo_grid.run", "budget=tiny", f"out={out}",
                           "stages=[rollout]"], capture_output=True, text=True, timeout=300,
                          check=False, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "it/s" not in proc.stderr and "%|" not in proc.stderr, proc.stderr
    assert json.loads((out / "run.json").read_text())["config"]["progress"] is False
    asked = subprocess.run([sys.executable, "-m", "sumo_grid.run", "budget=tiny", f"out={out}",
                            "stages=[rollout]", "force=true"], capture_output=True, text=True,
                           timeout=300, check=False, env={**env, PROGRESS_ENV: "1"})
    assert asked.returncode == 0 and "%|" in asked.stderr, asked.stderr


def test_cfg_job_prints_the_resolved_config(capsys):
    import yaml

    from sumo_grid.run import main

    assert main(["--cfg", "job", "seed=4", "budget=tiny"]) == 0
    cfg = yaml.safe_load(capsys.readouterr().out)
    assert cfg["seed"] == 4 and cfg["out"] == "runs/4lane-sumo-tiny-seed4"
    assert cfg["rollout"]["episodes"] == 1
    assert main(["--cfg", "hydra"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--cfg job" in err[0]


def test_a_scenario_path_names_the_run_directory(tmp_path):
    path = tmp_path / "roads" / "my_road.xml"
    assert compose([f"scenario={path}"]).out == "runs/my_road-sumo-seed0"
    assert compose(["scenario=scenarios/4lane.xml", "seed=2"]).out == "runs/4lane-sumo-seed2"
    assert compose(["scenario=4lane", "simulator=highway"]).out == "runs/4lane-highway-seed0"
    assert compose(["budget=paper", "record.demonstrators=drivers"]).out == \
        "runs/4lane-sumo-drivers-paper-seed0"
