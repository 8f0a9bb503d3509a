"""A GRID fit resumes where it stopped (``sumo_grid.grid.fit_state``): a fit continued
from a shorter one's state, or from the state an interruption left, takes the same steps
as one that ran through (weights equal bit for bit), and a state written for another fit
is set aside. The interruption is raised from inside the loss (a ``KeyboardInterrupt``, as
Ctrl-C or a signal raises it) since a real kill cannot be timed to an epoch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import sumo_grid.grid.fit_state as fit_state
import sumo_grid.grid.train as train_mod
from sumo_grid.grid import GridDataset, fit, load_preset
from sumo_grid.grid.train import fit_general_only
from tests.test_grid_stage import SMALL, run_grid_stage

TINY = ["general.hidden=16", "general.depth=2", "specific.hidden=4",
        "embedding_net.hidden=8", "batch_size=32", "progress=false", "threads=1"]


def data(rows: int = 240) -> GridDataset:
    rng = np.random.default_rng(0)
    s = rng.uniform(-1, 1, (rows, 3)).astype(np.float32)
    p, a = rng.integers(0, 3, rows), rng.integers(0, 4, rows)
    r = np.sin(2 * s[:, 0]) - (a == 0) + 0.5 * p * (a == 2)
    return GridDataset.from_arrays(p, s, a, r, n_agents=3, n_actions=4)


def config(*extra: str):
    return load_preset("driving", [*TINY, *extra])


def same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_a_fit_continued_from_a_shorter_fits_state_equals_one_run_through(tmp_path):
    path = str(tmp_path / "fit.pt")
    through = fit(data(), config("epochs=8"))
    short = fit(data(), config("epochs=3", f"resume_path={path}"))
    assert len(short.history) == 3
    longer = fit(data(), config("epochs=8", f"resume_path={path}"))
    assert longer.history == through.history and longer.best_epoch == through.best_epoch
    assert same_weights(longer.model, through.model)
    # A finished fit's state: the same fit again loads it and runs no epoch.
    again = fit(data(), config("epochs=8", f"resume_path={path}"))
    assert again.history == through.history and same_weights(again.model, through.model)


def test_a_fit_stopped_early_stays_stopped_when_resumed(tmp_path):
    path = str(tmp_path / "fit.pt")
    stopped = fit(data(), config("epochs=60", "patience=1", "lr=3e-2", f"resume_path={path}"))
    assert len(stopped.history) < 60  # the early stop happened
    resumed = fit(data(), config("epochs=80", "patience=1", "lr=3e-2", f"resume_path={path}"))
    assert resumed.history == stopped.history and same_weights(resumed.model, stopped.model)


def test_an_interrupted_fit_resumes_to_the_same_weights(tmp_path, monkeypatch, capsys):
    path = str(tmp_path / "fit.pt")
    through = fit(data(), config("epochs=6"))
    monkeypatch.setattr(fit_state, "SAVE_EVERY_S", 0.0)  # a save after every epoch
    real, calls = train_mod.loss_terms, {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 20:  # a few epochs in
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(train_mod, "loss_terms", interrupted)
    with pytest.raises(KeyboardInterrupt):
        fit(data(), config("epochs=6", f"resume_path={path}"))
    monkeypatch.setattr(train_mod, "loss_terms", real)
    resumed = fit(data(), config("epochs=6", f"resume_path={path}"))
    cfg = config("epochs=6")
    per_epoch = -(-len(data().split(cfg.val_fraction, cfg.seed)[0]) // cfg.batch_size)
    assert 0 < 19 // per_epoch < 6  # the interruption came inside the fit
    assert f"resuming the fit after epoch {19 // per_epoch} " in capsys.readouterr().out
    assert resumed.history == through.history and same_weights(resumed.model, through.model)


def test_a_state_written_for_another_fit_is_set_aside(tmp_path, capsys):
    path = str(tmp_path / "fit.pt")
    fit(data(), config("epochs=3", "lr=1e-3", f"resume_path={path}"))
    other = fit(data(), config("epochs=3", "lr=2e-3", f"resume_path={path}"))
    assert "not resuming" in capsys.readouterr().out
    alone = fit(data(), config("epochs=3", "lr=2e-3"))
    assert other.history == alone.history and same_weights(other.model, alone.model)
    # Other data is another fit too.
    fit(data(rows=256), config("epochs=3", "lr=2e-3", f"resume_path={path}"))
    assert "not resuming" in capsys.readouterr().out


def test_a_reference_fit_continues_to_the_same_weights(tmp_path):
    path = str(tmp_path / "ref.pt")
    target = data().r * 2.0
    through = fit_general_only(data(), target, config("epochs=7"))
    fit_general_only(data(), target, config("epochs=2", f"resume_path={path}"))
    longer = fit_general_only(data(), target, config("epochs=7", f"resume_path={path}"))
    assert same_weights(longer, through)


def test_the_grid_stage_keeps_its_fits_states_only_while_it_runs(tmp_path, monkeypatch,
                                                                  capsys):
    """An interrupted grid stage resumes its fits to the same model: the seeds' and the
    references' states each under ``grid/resume/``, removed once the stage is done."""
    monkeypatch.setattr(train_mod, "idle_cores", lambda: 1)  # the fits in this process
    monkeypatch.setattr(fit_state, "SAVE_EVERY_S", 0.0)
    grid = {**SMALL, "epochs": 6}
    (tmp_path / "through").mkdir()
    run_dir, through = run_grid_stage(tmp_path / "through", seeds=[0, 1], overrides=grid)
    assert not (run_dir / "grid" / "resume").exists()
    real, calls = train_mod.loss_terms, {"n": 0}

    def interrupted(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 150:  # in the second seed's fit (18 minibatches per epoch)
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(train_mod, "loss_terms", interrupted)
    (tmp_path / "cut").mkdir()
    with pytest.raises(KeyboardInterrupt):
        run_grid_stage(tmp_path / "cut", seeds=[0, 1], overrides=grid)
    states = sorted(p.name for p in (tmp_path / "cut" / "run" / "grid" / "resume").iterdir())
    preset = through["preset"]
    assert states == [f"{preset}-seed0.pt", f"{preset}-seed1.pt"], states
    monkeypatch.setattr(train_mod, "loss_terms", real)
    cut = tmp_path / "cut" / "run"
    capsys.readouterr()
    metrics = resume_grid_stage(cut, grid)
    printed = capsys.readouterr().out
    assert "resuming the fit after epoch 6 " in printed  # seed 0's, finished: loaded
    assert printed.count("resuming the fit after epoch") == 2  # and seed 1's, cut
    assert not (cut / "grid" / "resume").exists()
    for key in ("pearson_general", "ceiling_pearson_general", "pooled_lane_bias"):
        assert metrics[key] == through[key], key
    assert metrics["presets"][preset]["per_seed"] == through["presets"][preset]["per_seed"]


def resume_grid_stage(run_dir, grid):
    """The grid stage run again in ``run_dir`` (its recording already there)."""
    from omegaconf import OmegaConf

    from sumo_grid.conf.schema import RunConfig
    from sumo_grid.pipeline import StageContext
    from sumo_grid.stages import grid as grid_stage

    cfg = OmegaConf.merge(OmegaConf.structured(RunConfig),
                          {"out": str(run_dir), "progress": False,
                           "grid": {"seeds": [0, 1], "overrides": grid}})
    return grid_stage.run(StageContext(cfg, run_dir, run_dir / "grid"))


def test_a_fitted_model_does_not_carry_its_fits_state_path(tmp_path):
    """A refit from a fitted model's config (its model file's) starts anew, not from the
    run folder its state was kept in."""
    fitted = fit(data(), config("epochs=2", f"resume_path={tmp_path / 'fit.pt'}"))
    assert fitted.model.config.resume_path is None
