"""GRID model plumbing: configs, determinism, save/load, rescaling, GeneralReward."""

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf.errors import ConfigKeyError, ValidationError

import sumo_grid.grid.config as grid_config
from sumo_grid.grid import (
    GeneralReward,
    GridDataset,
    GridFileError,
    Rescaling,
    fit,
    load,
    load_preset,
    preset_names,
    save,
)

TINY = [
    "general.hidden=16",
    "general.depth=2",
    "specific.hidden=4",
    "embedding_net.hidden=8",
    "epochs=3",
    "batch_size=32",
    "progress=false",
    "threads=1",
]


def _data(seed: int = 0, rows: int = 240) -> GridDataset:
    rng = np.random.default_rng(seed)
    s = rng.uniform(-1, 1, (rows, 3)).astype(np.float32)
    p = rng.integers(0, 3, rows)
    a = rng.integers(0, 4, rows)
    r = np.sin(2 * s[:, 0]) - (a == 0) + 0.5 * p * (a == 2)
    return GridDataset.from_arrays(p, s, a, r, n_agents=3, n_actions=4)


def _fit(extra=()):
    return fit(_data(), load_preset("driving", [*TINY, *extra]))


def test_presets_are_typed_and_compose_with_hydra():
    assert {"synthetic", "driving", "synthetic_recommended"} <= set(preset_names())
    syn = load_preset("synthetic")
    assert (syn.embedding_dim, syn.lr, syn.batch_size, syn.epochs) == (2, 1e-3, 128, 100)
    assert (syn.specific.hidden, syn.specific.depth) == (4, 2)
    drv = load_preset("driving")
    assert (drv.embedding_dim, drv.lr, drv.batch_size) == (1, 1e-4, 256)
    assert (drv.general.hidden, drv.general.depth, drv.specific.hidden) == (1024, 4, 64)
    assert (drv.emphasis_weight, drv.embedding_weight) == (0.05, 0.1)
    with pytest.raises(ConfigKeyError):
        load_preset("synthetic", ["emphasis_wieght=0.1"])
    with pytest.raises(ValidationError):
        load_preset("synthetic", ["epochs=many"])
    with pytest.raises(ValueError, match="unknown GRID preset"):
        load_preset("no_such_preset")
    # The same YAML files work as a Hydra config group, schema included.
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(grid_config.PRESET_DIR.parent), version_base="1.3"):
        cfg = compose(config_name="grid/driving", overrides=["grid.seed=3"])
    assert cfg.grid.general.hidden == 1024 and cfg.grid.seed == 3
    GlobalHydra.instance().clear()


def test_same_seed_same_result_and_other_seed_differs():
    m1, m2, m3 = _fit(), _fit(), _fit(["seed=1"])
    assert m1.history == m2.history
    for (k, v1), v2 in zip(m1.model.state_dict().items(), m2.model.state_dict().values(),
                           strict=True):
        assert torch.equal(v1, v2), k
    assert m1.history != m3.history


def test_early_stopping_and_tensorboard(tmp_path: Path):
    model = _fit(["epochs=50", "patience=2", "lr=0.3", f"log_dir={tmp_path / 'tb'}"])
    assert len(model.history) < 50  # a huge lr stops improving quickly
    assert 0 <= model.best_epoch < len(model.history)
    assert any((tmp_path / "tb").iterdir())
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"losses/reconstruction", "losses/emphasis", "losses/embedding"} <= tags


def test_save_load_round_trip_is_bit_identical(tmp_path: Path):
    model = _fit(["normalise_targets=true", "centring_weight=1.0"])
    data = _data(seed=5)
    before = GeneralReward(model)(data.s, data.a)
    raw_before = GeneralReward(model).raw(data.s, data.a)
    folder = save(model, tmp_path / "grid")
    again = load(folder)
    assert np.array_equal(before, GeneralReward(again)(data.s, data.a))
    assert np.array_equal(raw_before, GeneralReward(again).raw(data.s, data.a))
    for (k, v1), v2 in zip(model.model.state_dict().items(), again.model.state_dict().values(),
                           strict=True):
        assert torch.equal(v1, v2), k
    assert again.model.config == model.model.config and again.rescaling == model.rescaling
    assert again.history == model.history and again.best_epoch == model.best_epoch
    # Either file inside the folder names the model too.
    load(folder / "grid.json")
    assert np.array_equal(before, GeneralReward.from_file(folder)(data.s, data.a))


def test_not_a_grid_model_gives_a_clear_error(tmp_path: Path):
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x00not a model")
    with pytest.raises(GridFileError, match=r"junk\.bin"):
        load(junk)
    with pytest.raises(ValueError, match="no such file"):
        load(tmp_path / "missing")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(GridFileError, match=r"grid\.json"):
        load(empty)
    folder = save(_fit(), tmp_path / "good")
    (folder / "grid.safetensors").write_bytes(b"garbage")
    with pytest.raises(GridFileError, match="safetensors"):
        load(folder)
    (folder / "grid.json").write_text('{"format": "something else"}')
    with pytest.raises(GridFileError, match="format"):
        load(folder)


def test_rescaling_maps_training_range_onto_unit_interval():
    model = _fit(["rescale_percentiles=[0.0,100.0]"])
    data = _data()  # the training rows (val_fraction 0.1: these include the held-out ones)
    reward = GeneralReward(model)
    raw = reward.raw(data.s, data.a)
    scaled = reward(data.s, data.a)
    lo, hi = model.rescaling.lo, model.rescaling.hi
    inside = (raw >= lo) & (raw <= hi)
    assert scaled.min() >= -1.0 and scaled.max() <= 1.0
    # the extremes of the training rows land on the ends of [-1, 1]
    assert np.isclose(scaled[inside][np.argmin(raw[inside])], -1.0, atol=1e-5)
    assert np.isclose(scaled[inside][np.argmax(raw[inside])], 1.0, atol=1e-5)
    # percentile fitting clips outliers instead of squashing the bulk
    values = np.concatenate([np.linspace(0, 1, 1000), [1e6]])
    r = Rescaling.fit(values, (1.0, 99.0))
    out = r.apply(torch.tensor(values, dtype=torch.float32)).numpy()
    assert out.max() == 1.0 and out.min() == -1.0
    assert np.isclose(np.median(out), 0.0, atol=0.05)


def test_general_reward_single_and_batch():
    model = _fit()
    data = _data(seed=2, rows=10)
    reward = GeneralReward(model)
    batch = reward(data.s, data.a)
    assert batch.shape == (10,) and batch.dtype == np.float32
    one = reward(data.s[0], int(data.a[0]))
    assert isinstance(one, float) and abs(one - batch[0]) < 1e-5
    with pytest.raises(ValueError, match="action"):
        reward(data.s, None)
    with pytest.raises(ValueError, match="features"):
        reward(np.zeros((2, 7), np.float32), np.zeros(2, int))


def test_decompose_adds_up():
    model = _fit(["normalise_targets=true"])
    data = _data(seed=3, rows=20)
    parts = model.model.decompose(data.s, data.a, data.p)
    assert parts["general"].shape == (20,)
    assert np.allclose(parts["general"] + parts["specific"], parts["total"])
    assert np.allclose(parts["general"], GeneralReward(model).raw(data.s, data.a), atol=1e-5)


def test_dataset_validation():
    with pytest.raises(ValueError, match="one row each"):
        GridDataset.from_arrays(np.zeros(3), np.zeros((2, 1)), None, np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        GridDataset.from_arrays(np.zeros(2), np.array([[0.0], [np.nan]]), None, np.zeros(2))
    d = GridDataset.from_arrays([0, 1], np.zeros((2, 5, 5)), [0, 4], [0.0, 1.0])
    assert d.state_dim == 25 and d.n_actions == 5 and d.n_agents == 2


def test_early_stopping_follows_the_chosen_held_out_loss():
    # The kept epoch is the best held-out value of the chosen loss.
    for loss in ("reconstruction", "total"):
        fitted = _fit(["epochs=6", "patience=null", f"stop_on={loss}"])
        values = [h[f"val/{loss}"] for h in fitted.history]
        assert fitted.best_epoch == int(np.argmin(values))
    with pytest.raises(ValueError, match="stop_on"):
        _fit(["stop_on=emphasis"])
