"""``sumo_grid.study.compare``: what it ignores (clock readings, provenance lines, the run
folder's own path) and what it catches (a changed figure, a renamed folder not mapped).
Two small synthetic run folders: the check is of the comparison, not of a study."""

from __future__ import annotations

import json
import shutil

import pandas as pd

from sumo_grid.study.compare import compare_runs, main


def make_run(root, ret=1.5, seconds=3.0, policy="finetune/wrong"):
    (root / "evaluate").mkdir(parents=True)
    (root / "run.json").write_text("{}")
    pd.DataFrame({"policy": [policy, "random"], "method": [policy, "random"],
                  "simulator": ["sumo", "sumo"], "n_vehicles": [3, 3], "seed": [1, 1],
                  "vehicle": ["agent_0", "agent_0"], "return": [ret, 0.5]}
                 ).to_parquet(root / "evaluate" / "results.parquet")
    (root / "evaluate" / "metrics.json").write_text(json.dumps(
        {"wall_s": seconds, "training": {"seconds": seconds, "time/env": seconds,
                                         "policy": f"{root}/{policy}/policy"},
         "return": ret}))
    (root / "evaluate" / "results.md").write_text(f"<!-- commit abc at {seconds} -->\n"
                                                  f"| {policy} | {ret} |\n")


def test_same_results_different_clocks_and_folders(tmp_path):
    make_run(tmp_path / "a")
    make_run(tmp_path / "b", seconds=9.0)
    assert compare_runs(tmp_path / "a", tmp_path / "b") == []
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0


def test_a_changed_figure_is_caught_everywhere(tmp_path):
    make_run(tmp_path / "a")
    make_run(tmp_path / "b", ret=1.25)
    diffs = compare_runs(tmp_path / "a", tmp_path / "b")
    assert any("results.parquet column return" in d for d in diffs)
    assert any("evaluate/metrics.json.return" in d for d in diffs)
    assert any("evaluate/results.md" in d for d in diffs)
    assert main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1


def test_renamed_folders_are_mapped_only_when_named(tmp_path):
    make_run(tmp_path / "a", policy="finetune/wrong")
    make_run(tmp_path / "b", policy="finetune/wrong_specialist")
    assert compare_runs(tmp_path / "a", tmp_path / "b") != []
    assert compare_runs(tmp_path / "a", tmp_path / "b",
                        {"finetune/wrong": "finetune/wrong_specialist"}) == []


def test_a_missing_weights_file_is_a_difference(tmp_path):
    make_run(tmp_path / "a")
    make_run(tmp_path / "b")
    (tmp_path / "a" / "model.safetensors").write_bytes(b"\x00" * 8)
    shutil.copy(tmp_path / "a" / "model.safetensors", tmp_path / "b" / "model.safetensors")
    assert compare_runs(tmp_path / "a", tmp_path / "b") == []
    (tmp_path / "b" / "model.safetensors").write_bytes(b"\x01" * 8)
    assert compare_runs(tmp_path / "a", tmp_path / "b") == ["model.safetensors: weights differ"]


def test_bad_input_is_one_line(tmp_path, capsys):
    assert main([str(tmp_path), str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err


def test_table_padding_is_not_a_difference(tmp_path):
    make_run(tmp_path / "a", policy="finetune/wrong_specialist")
    make_run(tmp_path / "b", policy="finetune/wrong_prior")
    (tmp_path / "a" / "evaluate" / "results.md").write_text(
        "| policy                    | x |\n|:--------------------------|--:|\n"
        "| finetune/wrong_specialist | 1 |\n")
    (tmp_path / "b" / "evaluate" / "results.md").write_text(
        "| policy               | x |\n|:---------------------|--:|\n"
        "| finetune/wrong_prior | 1 |\n")
    renames = {"finetune/wrong_specialist": "finetune/wrong_prior"}
    assert compare_runs(tmp_path / "a", tmp_path / "b", renames) == []
    (tmp_path / "b" / "evaluate" / "results.md").write_text(
        "| policy               | x |\n|:---------------------|--:|\n"
        "| finetune/wrong_prior | 2 |\n")
    assert compare_runs(tmp_path / "a", tmp_path / "b", renames) == [
        "evaluate/results.md: differs from line 3"]
