"""Volumetric networks, training runs, loading and prediction (tiny sizes, seconds on a CPU)."""

import json
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from reconbench.config import ConfigError, from_dict
from reconbench.families.volumetric.data import VoxelSplit
from reconbench.families.base import build_model, load_model
from reconbench.families.base import count_parameters as count_params
from reconbench.families.volumetric.models import ResNet18Encoder, encode_partial
from reconbench.families.volumetric.registry import MODELS, Dims, ModelRunConfig
from reconbench.families.volumetric.predict import predict
from reconbench.families.volumetric.train import check_split, train_run
from reconbench.training import TrainingError


def toy_split(n=12, g=8, s=32, p=20, seed=0) -> VoxelSplit:
    """Random occupied/free/unknown grids whose target is exactly the occupied input voxels (a copy task)."""
    rng = np.random.default_rng(seed)
    u = rng.random((n, g, g, g))
    partial = np.where(u < 0.1, 1.0, np.where(u < 0.6, 0.5, 0.0)).astype(np.float32)
    img = rng.random((n, 3, s, s), dtype=np.float32)
    return VoxelSplit(partial, partial == 0.5, (partial == 1).astype(np.uint8), img, img[:, ::-1].copy(),
                      rng.random((n, p, 3), dtype=np.float32), np.arange(n), np.zeros(n, int), np.zeros(n, int),
                      np.array([f"toy_{i:02d}" for i in range(n)]))


SMALL_M3D = {"widths": [16, 16], "convs_per_level": 1}  # >= 16 channels: the fast CPU conv3d path
SMALL_M2D = {"base_width": 16, "latent": 16, "hidden": [32], "n_vertices_subdiv": 1}


def run_of(model, loss, steps=5, **kw):
    options = SMALL_M3D if model.startswith("m3d") else SMALL_M2D
    return from_dict(ModelRunConfig, {"model": model, "loss": loss, "options": options,
                                      "train": {"steps": steps, "batch_size": 4, "lr": 1e-2, "val_every": steps,
                                                "checkpoint_every": 2, "log_every": 1}, **kw}, "test")


def test_encode_partial_one_hot():
    grid = torch.tensor([0.0, 0.5, 1.0]).view(1, 1, 1, 3)
    enc = encode_partial(grid, one_hot=True)
    assert enc.shape == (1, 3, 1, 1, 3)
    # channels [occupied, unknown, free] for the voxels (free, unknown, occupied)
    assert enc[0, :, 0, 0].T.tolist() == [[0, 0, 1], [0, 1, 0], [1, 0, 0]]
    assert encode_partial(grid, one_hot=False).shape == (1, 1, 1, 1, 3)


def test_resnet18_trunk_has_the_standard_parameter_count():
    # torchvision's resnet18 has 11,689,512 parameters, 513,000 of them in its 1000-class fc layer
    assert count_params(ResNet18Encoder(3, base_width=64, latent=512)) == 11_689_512 - 513_000
    assert ResNet18Encoder(4, 8, 32)(torch.rand(2, 4, 32, 32)).shape == (2, 32)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_model_builds_and_has_the_output_shape(name):
    dims = Dims(grid=16, image_channels=3, image_size=32, n_points=20)
    net = build_model(run_of(name, MODELS[name].losses[0]), dims).eval()
    x = torch.rand(2, 16, 16, 16) if net.input_kind == "partial" else torch.rand(2, 3, 32, 32)
    y = net(x)
    want = {"voxel": (2, 16, 16, 16), "points": (2, 20, 3), "mesh": (2, 42, 3)}[net.output_kind]
    assert tuple(y.shape) == want


def test_m3d_variants_differ_as_the_seed_says():
    dims = Dims(grid=16)
    s = build_model(run_of("m3d_s", "wbce"), dims)
    ns = build_model(run_of("m3d_ns", "wbce"), dims)
    d = build_model(run_of("m3d_d", "wbce"), dims)
    assert s.skips and not ns.skips and d.skips
    assert count_params(ns) < count_params(s)
    assert d.widths == [16, 16, 32] and d.stride == 8 and s.stride == 4
    # without skips, what reaches the output passes the bottleneck: 2 convs per block in S, 3 in D
    assert sum(isinstance(m, torch.nn.Conv3d) for m in d.modules()) > sum(
        isinstance(m, torch.nn.Conv3d) for m in s.modules())


def test_grid_not_a_multiple_of_the_stride_is_a_clear_error():
    with pytest.raises(ValueError, match="not a multiple of the network's stride 4"):
        build_model(run_of("m3d_s", "wbce"), Dims(grid=18))
    net = build_model(run_of("m3d_s", "wbce"), Dims(grid=16))
    with pytest.raises(ValueError, match="stride"):
        net(torch.zeros(1, 10, 10, 10))


def test_unknown_option_or_model_fails_when_params_load():
    params = {"model": "m3d_s", "options": {"widht": [8]}}
    with pytest.raises(ConfigError, match="valid keys: .*'widths'"):
        from_dict(ModelRunConfig, params, "volumetric.models.r")
    with pytest.raises(ConfigError, match="valid keys: .*'pos_weight'"):
        from_dict(ModelRunConfig, {"model": "m3d_s", "loss_options": {"pos_wieght": 2}}, "volumetric.models.r")
    with pytest.raises(ConfigError, match="valid models"):
        from_dict(ModelRunConfig, {"model": "m4d"}, "volumetric.models.r")


def test_m3d_learns_the_copy_task(tmp_path):
    """A trivially learnable target (the occupied input voxels) must be learned: F1 > 0.9 on held-out grids."""
    train_split, val_split = toy_split(32, seed=1), toy_split(8, seed=2)
    run = run_of("m3d_s", "wbce", steps=60)
    summary = train_run("copy", run, train_split, val_split, tmp_path, progress=False)
    assert summary["val_history"][-1]["f1@0.5"] > 0.9
    assert summary["steps"] == 60 and summary["samples_per_sec"] > 0


def test_train_run_writes_outputs_resumes_and_restarts_on_config_change(tmp_path):
    split = toy_split()
    run = run_of("m3d_s", "bce", steps=4)
    first = train_run("r", run, split, None, tmp_path, progress=False)
    for f in ("model.pt", "last.pt", "run.json", "train.json"):
        assert (tmp_path / f).exists()
    assert json.loads((tmp_path / "train.json").read_text())["steps"] == 4
    again = train_run("r", run, split, None, tmp_path, progress=False)
    assert again["resumed_from"] == 4 and again["seconds"] == first["seconds"]
    changed = run_of("m3d_s", "bce", steps=4, loss_options={"pos_weight": 2.0})
    assert train_run("r", changed, split, None, tmp_path, progress=False)["resumed_from"] == 0


@pytest.mark.parametrize("model,loss", [("m2d_voxel", "hybrid"), ("m2d_points", "chamfer"),
                                        ("m2d_mesh", "emd"), ("m3d_ns", "masked_l1"), ("m3d_d", "f1")])
def test_train_load_predict_round_trip(tmp_path, model, loss):
    split = toy_split()
    run = run_of(model, loss, steps=2, image="leafless")
    train_run(model, run, split, split, tmp_path / "models" / model, progress=False)
    net = load_model(tmp_path / "models" / model, run)
    out = predict(net, split, batch_size=5)
    if net.output_kind == "voxel":
        assert out.shape == split.target.shape and out.min() >= 0 and out.max() <= 1
    else:
        assert out.shape[0] == 12 and out.shape[2] == 3
    # the loaded weights are the trained ones (not the seeded initialisation a fresh build gives),
    # and M2D reads the image the run names
    saved = torch.load(tmp_path / "models" / model / "model.pt", weights_only=True)
    dims = Dims(**json.loads((tmp_path / "models" / model / "run.json").read_text())["dims"])
    fresh = build_model(run, dims).eval()
    assert all(torch.equal(v, saved[k]) for k, v in net.state_dict().items())
    assert any(not torch.equal(v, fresh.state_dict()[k]) for k, v in saved.items() if v.is_floating_point())
    x = torch.from_numpy(split.image_leafless[:2] if net.input_kind == "image" else split.partial[:2])
    fresh.load_state_dict(saved)
    y = fresh(x)
    ref = torch.sigmoid(y) if net.output_kind == "voxel" else y
    np.testing.assert_allclose(out[:2], ref.detach().numpy(), atol=1e-5)


def test_mismatched_loss_and_bad_inputs_are_rejected(tmp_path):
    split = toy_split()
    with pytest.raises(ConfigError, match="does not fit m2d_points"):
        run_of("m2d_points", "wbce")
    split.partial[3, 0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="sample 3"):
        check_split(split, "train split")
    bad = toy_split()
    bad.points[5, 0, 0] = np.inf
    with pytest.raises(ValueError, match="points of sample 5"):
        check_split(bad, "train split")
    with pytest.raises(ValueError, match="occupancy frequency"):
        empty = toy_split()
        empty.target[:] = 0
        train_run("x", run_of("m3d_s", "wbce"), empty, None, tmp_path, progress=False)


def test_nan_loss_stops_training_with_a_message(tmp_path):
    split = toy_split()
    run = from_dict(ModelRunConfig, {"model": "m3d_s", "loss": "bce", "options": SMALL_M3D,
                                     "train": {"steps": 3, "batch_size": 2, "lr": 1e30}}, "test")
    with pytest.raises(TrainingError, match="loss became"):
        train_run("nan", run, split, None, tmp_path, progress=False)


def test_load_model_refuses_weights_of_another_config(tmp_path):
    split = toy_split()
    run = run_of("m3d_s", "bce", steps=1)
    train_run("r", run, split, None, tmp_path / "r", progress=False)
    other = run_of("m3d_s", "bce", steps=1, options={"widths": [16, 16, 16]})
    with pytest.raises(ValueError, match="another config"):
        load_model(tmp_path / "r", other)
    with pytest.raises(FileNotFoundError, match="no trained run"):
        load_model(tmp_path / "q", run)
