"""The data-scale page (``sumo_grid.analysis.grid_data_scale``) on the session's tiny run:
each scale records that multiple of the run's episodes from the run's own checkpoints,
fits GRID with every GRID seed and trains a generalist, and the page and plot show them."""

from __future__ import annotations

import json

from sumo_grid.analysis.grid_data_scale import main
from sumo_grid.data import read_recordings


def test_two_scales_of_the_tiny_run(tiny_run, tmp_path):
    base, _ = tiny_run
    work, page = tmp_path / "scales", tmp_path / "grid_data_scale.md"
    assert main([str(base), "--scales", "1", "2", "--work", str(work), "--out", str(page),
                 "--override", "progress=false"]) == 0
    config = json.loads((base / "run.json").read_text())["config"]
    per_checkpoint = config["record"]["episodes"]
    checkpoints = json.loads((base / "record" / "metrics.json").read_text())["checkpoints"]
    for scale in (1, 2):
        run = work / f"x{scale}"
        frame = read_recordings(run / "record")
        assert frame.groupby("checkpoint")["episode"].nunique().to_dict() == {
            c: per_checkpoint * scale for c in checkpoints}
        # The same checkpoints as the base run: its ippo stage, copied, not retrained.
        assert (run / "ippo" / "fingerprint").read_text() == (
            base / "ippo" / "fingerprint").read_text()
        grid = json.loads((run / "grid" / "metrics.json").read_text())
        assert grid["presets"][grid["preset"]]["seeds"] == config["grid"]["seeds"]
        assert (run / "generalist" / "policy" / "policy.json").is_file()
        assert not (run / "record" / "expert").exists()
    # Scale 1 records what the base run recorded: the same shards, byte for byte.
    same = sorted(p.name for p in (base / "record" / "shards").glob("*.parquet"))
    assert same == sorted(p.name for p in (work / "x1" / "record" / "shards").glob("*.parquet"))
    for name in same:
        assert (base / "record" / "shards" / name).read_bytes() == (
            work / "x1" / "record" / "shards" / name).read_bytes()
    text = page.read_text()
    assert text.startswith("# GRID against the amount of recorded data")
    assert "python -m sumo_grid.analysis.grid_data_scale" in text
    lines = [ln for ln in text.splitlines() if ln.startswith("| 1x") or ln.startswith("| 2x")]
    assert len(lines) == 2
    assert "return (greedy)" in text and "crash rate (sampled)" in text
    assert page.with_suffix(".png").stat().st_size > 10_000
    # Cached: a second call trains nothing and gives the same page.
    assert main([str(base), "--scales", "1", "2", "--work", str(work), "--out", str(page),
                 "--override", "progress=false"]) == 0
    assert page.read_text() == text


def test_bad_input_is_one_line(tmp_path, capsys):
    assert main([str(tmp_path), "--scales", "1"]) == 2
    assert "no run.json" in capsys.readouterr().err
