"""The synthetic basis-function task at a reduced setting, and the basis CLI.

Reduced setting: 500 shared x values, R_g 64x2 (the paper: 1024x4), batch 32, the
presets' 100 epochs. Thresholds come from seeds 0-4 at exactly this setting (measured
worst in brackets): recommended r2_general 0.913, r2_reconstruction 0.994; ablation A
general_variance_ratio 0.249 (mean 0.09), r2_reconstruction 0.998; the recommended
configuration's r2_general beat ablation A's by at least 0.27 on every seed.
"""

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from sumo_grid.analysis.grid_basis import make_dataset, split_metrics
from sumo_grid.grid import fit, load_preset

REDUCED = ["general.hidden=64", "general.depth=2", "batch_size=32", "progress=false", "threads=1"]
N_SAMPLES = 500


def _metrics(preset: str, seed: int = 0) -> dict:
    data, x = make_dataset(N_SAMPLES, seed)
    return split_metrics(fit(data, load_preset(preset, [*REDUCED, f"seed={seed}"])).model, x)


@pytest.fixture(scope="module")
def recommended() -> dict:
    return _metrics("synthetic_recommended")


@pytest.fixture(scope="module")
def ablation_a() -> dict:
    return _metrics("synthetic_ablation_capacity")


def test_ablation_a_collapses(ablation_a):
    assert ablation_a["general_variance_ratio"] < 0.3
    assert ablation_a["r2_reconstruction"] > 0.99


def test_recommended_separates_and_beats_ablation_a(recommended, ablation_a):
    assert recommended["r2_general"] > 0.85
    assert recommended["r2_reconstruction"] > 0.98
    assert min(recommended["r2_specific"][0], recommended["r2_specific"][2]) > 0.95
    assert recommended["r2_general"] - ablation_a["r2_general"] > 0.25


def test_cli_writes_metrics_and_plots(tmp_path: Path):
    out = tmp_path / "basis"
    args = [
        f"out={out}",
        "seeds=[0,1]",
        "epochs=1",
        "n_samples=60",
        "progress=false",
        "threads=1",
        "+grid.general.hidden=8",
        "+grid.general.depth=1",
        "+grid.embedding_net.hidden=8",
    ]
    cmd = [sys.executable, "-m", "sumo_grid.analysis.grid_basis", *args]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["full"]) == {"r2_general", "r2_specific", "r2_reconstruction"}
    assert len(metrics["full"]["r2_specific"]) == 3
    assert set(metrics["ablation_capacity"]) >= {"general_variance_ratio", "r2_reconstruction"}
    assert set(metrics["ablation_emphasis"]) >= {"r2_general", "leak_into_specific"}
    block = metrics["variants"]["synthetic_recommended"]["metrics"]["r2_general"]
    assert len(block["per_seed"]) == 2 and block["worst"] == min(block["per_seed"])
    for name in ("synthetic", "synthetic_recommended", "synthetic_ablation_capacity"):
        assert (out / f"{name}.png").stat().st_size > 1000
    # A typo in an override fails loudly instead of being ignored.
    bad = subprocess.run([*cmd[:3], f"out={out}", "+grid.emphasis_wieght=1"], capture_output=True)
    assert bad.returncode != 0 and b"emphasis_wieght" in bad.stderr


def test_stacked_seeds_equal_one_seed_fits():
    """fit_seeds (the seeds' weights stacked, one batched matmul) gives each seed the fit
    that fit() gives it alone, up to floating-point order."""
    from sumo_grid.grid.train import fit_seeds

    seeds = [0, 3]
    over = [*REDUCED, "epochs=3", "general.hidden=32"]
    data = [make_dataset(200, s)[0] for s in seeds]
    configs = [load_preset("synthetic_recommended", [*over, f"seed={s}"]) for s in seeds]
    together = fit_seeds(data, configs)
    for d, c, t in zip(data, configs, together, strict=True):
        alone = fit(d, c)
        for (k, v1), v2 in zip(alone.model.state_dict().items(),
                               t.model.state_dict().values(), strict=True):
            assert torch.allclose(v1, v2, atol=1e-5), k
        assert abs(alone.history[-1]["train/total"] - t.history[-1]["train/total"]) < 1e-5
    with pytest.raises(ValueError, match="only in their seed"):
        fit_seeds(data, [configs[0], load_preset("synthetic", [*over, "seed=3"])])


def test_fits_in_two_processes_equal_fits_here():
    """fit_in_processes (the grid stage's seeds and references, one process each) gives
    bit for bit the fits that one process makes one after another; ``device=auto`` on a
    machine without a GPU is the CPU fit, handed back on the CPU."""
    from sumo_grid.grid.train import fit_general_only, fit_in_processes

    over = [*REDUCED, "epochs=2", "general.hidden=16", "val_fraction=0.2", "threads=1"]
    data = make_dataset(120, 0)[0]
    configs = [load_preset("synthetic_recommended", [*over, f"seed={s}"]) for s in (0, 1)]
    jobs = [(fit, (c,)) for c in configs] + [(fit_general_only, (data.r, configs[0]))]
    apart = fit_in_processes(data, jobs, workers=2)
    here = fit_in_processes(data, jobs, workers=1)
    models = [(a.model if hasattr(a, "model") else a, h.model if hasattr(h, "model") else h)
              for a, h in zip(apart, here, strict=True)]
    for a, h in models:
        for (k, v1), v2 in zip(a.state_dict().items(), h.state_dict().values(), strict=True):
            assert torch.equal(v1, v2), k
    assert apart[0].history == here[0].history and apart[0].history != apart[1].history
    if not torch.cuda.is_available():
        auto = fit(data, replace(configs[0], device="auto"))
        assert next(auto.model.parameters()).device.type == "cpu"
        assert auto.history == here[0].history


def test_variants_in_two_processes_give_the_same_metrics(tmp_path: Path):
    """workers=2 fits the variants in two processes (one thread each): every variant's
    per-seed figures equal those of one process fitting them one after another."""
    tiny = ["seeds=[0,1]", "epochs=1", "n_samples=60", "progress=false", "plots=false",
            "threads=1", "+grid.general.hidden=8", "+grid.general.depth=1",
            "+grid.embedding_net.hidden=8"]
    runs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        subprocess.run([sys.executable, "-m", "sumo_grid.analysis.grid_basis", f"out={out}",
                        f"workers={workers}", *tiny], check=True, capture_output=True,
                       timeout=300)
        runs[workers] = json.loads((out / "metrics.json").read_text())
    for name, variant in runs[1]["variants"].items():
        assert runs[2]["variants"][name]["metrics"] == variant["metrics"], name
    assert {k: v for k, v in runs[2].items() if k not in ("settings", "variants")} == \
        {k: v for k, v in runs[1].items() if k not in ("settings", "variants")}


@pytest.mark.skipif(not Path("/proc/stat").is_file(), reason="reads /proc/stat")
def test_busy_cores_sees_a_process_that_just_started():
    """``busy_cores`` samples the CPU now, so a spinning process counts at once (the
    1-minute load average would still read the idle minute before it)."""
    from sumo_grid.grid.train import busy_cores

    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        subprocess.run([sys.executable, "-c", "pass"], check=True)  # let it start
        assert busy_cores(0.5) >= 0.6
    finally:
        spinner.kill()
        spinner.wait()
