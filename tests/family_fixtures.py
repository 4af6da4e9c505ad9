"""Tiny per-family fixtures for the every-model harness (tests/test_every_model.py).

A family registers ONE `FamilyFixture` in `FIXTURES` below, keyed by its name in
`reconbench.families.FAMILIES`; every model of its `registry.MODELS` is then trained, reloaded and
compared by the harness without editing the test. A fixture gives:

- `data()`               tiny TrainData built by the family's own `training_data` (one batch: the
                         harness trains with batch_size = the number of samples)
- `run(spec)`            a tiny RunConfig of a registered model (tiny options; family fields such as
                         the volumetric loss chosen from the spec's kinds, so a new model of a known
                         kind needs no entry here)
- `predict(model, run, data)` the family's `predict` (`base.family_predict`) on `data.train`, as one float array
- `loss_ratio(spec)`     the factor the loss must fall by in `steps` (final < ratio * first)
- `variants(spec)`       optional: option variants of a model (name -> option overrides), each trained,
                         reloaded and compared by the harness too

Keep everything tiny: the whole harness must stay under ~90 s on a shared 2-core CPU.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from reconbench.config import from_dict
from reconbench.families.base import ModelSpec, RunConfig, TrainData, family_predict


def _no_variants(spec: ModelSpec) -> dict[str, dict]:
    return {}


@dataclass(frozen=True)
class FamilyFixture:
    data: Callable[[], TrainData]
    run: Callable[[ModelSpec], RunConfig]
    predict: Callable[[Any, RunConfig, TrainData], np.ndarray]
    loss_ratio: Callable[[ModelSpec], float]
    # option variants of a model, each run by the harness like a model of its own: name -> overrides of
    # the tiny run's options
    variants: Callable[[ModelSpec], dict[str, dict]] = _no_variants


def _train(steps: int, batch_size: int, lr: float) -> dict:
    # constant lr: the cosine schedule's tail would only slow the overfit; log every step so the
    # first logged loss is the loss of the initial weights
    return {"steps": steps, "batch_size": batch_size, "lr": lr, "lr_schedule": "constant", "log_every": 1,
            "checkpoint_every": steps, "val_every": steps, "seed": 0}


# ----------------------------------------------------------------------------- mvs

MVS_SAMPLES = 2
MVS_OPTIONS = {
    "plane_sweep": {"num_depth": 8, "window": 3},
    "mvsnet": {"num_depth": 8, "feat_base": 4, "feat_out": 8, "reg_base": 4, "refine_channels": 8},
    "rmvsnet": {"num_depth": 8, "feat_base": 4, "feat_out": 8, "gru_channels": [4, 2], "refine_channels": 8},
    "casmvsnet": {"num_depth": 8, "hypotheses": [4, 4], "interval_ratios": [2.0, 1.0], "stage_weights": [0.5, 1.0],
                  "feat_base": 4, "reg_base": 4},
}
# Ratios: the loss must fall to below `ratio` x its first value. Measured at seeds 0-3 (last 3 steps'
# mean / first step): MVSNet 0.20-0.25, CasMVSNet 0.18-0.27 in 30 steps (an L1 depth loss that starts at
# ~1/4 of the depth range, the soft-argmin of a near-uniform volume being the range's middle), so 0.5.
# R-MVSNet 0.40-0.51 in 50 steps: cross-entropy against two-hot targets cannot fall below their entropy
# (up to ln 2, against ln 8 at the start), so it gets 50 steps and 0.7.
MVS_RATIO = {"mvsnet": 0.5, "casmvsnet": 0.5, "rmvsnet": 0.7}
MVS_STEPS = {"rmvsnet": 50}
# The papers' options that are not the defaults (registry.py): each a variant run of its own.
MVS_VARIANTS = {
    "mvsnet": {"refine_lowres": {"refine_resolution": "cost"}},
    "rmvsnet": {"paper": {"features": "unet", "pre_conv": True, "negate_cost": True, "refine": "variational",
                          "subhypothesis_window": 0, "label": "nearest", "sampling": "inverse_depth",
                          "variational_iters": 3}},
    "casmvsnet": {"stage_loss": {"loss_resolution": "stage"}},
}


def _mvs_data() -> TrainData:
    from reconbench.families.mvs.train import training_data
    from test_mvs_models import toy_samples

    return training_data(toy_samples(MVS_SAMPLES, V=3, H=24, W=32, seed=21), None)


def _mvs_run(spec: ModelSpec) -> RunConfig:
    from reconbench.families.mvs.registry import ModelRunConfig

    if spec.name not in MVS_OPTIONS:
        raise KeyError(f"tests/family_fixtures.py: add tiny options for mvs model {spec.name!r} to MVS_OPTIONS")
    return from_dict(ModelRunConfig, {"model": spec.name, "options": MVS_OPTIONS[spec.name], "device": "cpu",
                                      "train": _train(MVS_STEPS.get(spec.name, 30), MVS_SAMPLES, 1e-2)}, f"tiny mvs run {spec.name}")


def _mvs_predict(model: Any, run: RunConfig, data: TrainData) -> np.ndarray:
    depth, conf = family_predict("mvs")(model, data.train, batch_size=MVS_SAMPLES)
    return np.stack([depth, conf])                       # (2, N, H, W)


# ----------------------------------------------------------------------------- volumetric

VOL_SAMPLES = 2
VOL_OPTIONS = {"M3DOptions": {"widths": [16, 16], "convs_per_level": 1},    # >= 16 channels: fast CPU conv3d
               "M2DOptions": {"base_width": 8, "latent": 16, "hidden": [32], "n_vertices_subdiv": 1}}
# The first loss of each output kind (bce for voxels, chamfer for points and meshes), 30 steps. Measured
# at seeds 0-3 (last 3 steps' mean / first step): M3D-S 0.06-0.07, M3D-NS 0.20-0.28, M3D-D 0.07-0.10,
# M2D voxel 0.05-0.29, points 0.05-0.10, mesh 0.06-0.12 (on the sphere targets below; on uniform noise
# points the mesh only reached 0.55-0.81): 0.5 for every kind.
VOL_RATIO = {"voxel": 0.5, "points": 0.5, "mesh": 0.5}


def _vol_data() -> TrainData:
    from reconbench.families.volumetric.train import training_data
    from test_volumetric_models import toy_split

    split = toy_split(VOL_SAMPLES, g=8, s=32, p=48, seed=21)
    split.points[:] = sphere_points(VOL_SAMPLES, 48, seed=21)
    return training_data(split, None)


def sphere_points(n: int, p: int, seed: int) -> np.ndarray:
    """(n, p, 3) points on small spheres (radius 0.1-0.15) off the grid cube's centre: a shape the
    mesh template (radius 0.3 at the centre) can fit, unlike uniform noise, so its Chamfer can fall."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, p, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    centre = 0.5 + rng.uniform(-0.15, 0.15, (n, 1, 3))
    return (centre + rng.uniform(0.1, 0.15, (n, 1, 1)) * d).astype(np.float32)


def _vol_run(spec: ModelSpec) -> RunConfig:
    from reconbench.families.volumetric.registry import ModelRunConfig

    cls = spec.options.__name__ if spec.options else None
    if cls not in VOL_OPTIONS:
        raise KeyError(f"tests/family_fixtures.py: add tiny options for {cls} (model {spec.name!r}) to VOL_OPTIONS")
    return from_dict(ModelRunConfig, {"model": spec.name, "loss": spec.losses[0], "options": VOL_OPTIONS[cls],
                                      "device": "cpu", "train": _train(30, VOL_SAMPLES, 1e-2)},
                     f"tiny volumetric run {spec.name}")


def _vol_predict(model: Any, run: RunConfig, data: TrainData) -> np.ndarray:
    return family_predict("volumetric")(model, data.train, batch_size=VOL_SAMPLES, run=run)



# ----------------------------------------------------------------------------- splat

SPLAT_SIZE = 32
SPLAT_TEACHER = {"dim": 16, "depth": 4, "heads": 2, "decoder_width": 8}
SPLAT_NET = {"teacher": "teacher", "decoder_width": 8, "sem_dim": 4, "ins_dim": 4, "reg_dim": 4, "rank": 2,
             "window": 2, "intra_layers": 1, "gaussian_stride": 2, "scale_max": 0.06, "depth_min": 0.2,
             "depth_max": 1.5, "context": 2, "targets": 2, "tile_size": 8}
# Ratios (last 3 steps' mean / first step, measured at seeds 0-1): teacher2d 0.52-0.55 in 30 steps
# (cross-entropy + depth on 4 views), so 0.7; splatnet 0.62-0.67 (its episodes rotate which of the 4 views
# are context and which are rendered), so 0.8.
SPLAT_RATIO = {"teacher2d": 0.7, "splatnet": 0.8}


def _splat_data() -> TrainData:
    """One tiny tabletop scene (4 views, 32x32) and a teacher run folder with untrained weights (the
    splatnet runs load their teacher from it, as in the pipeline where the teacher run trains first)."""
    import tempfile
    import types
    from pathlib import Path

    import torch

    from reconbench.digest import file_digest
    from reconbench.families.splat.data import Views
    from reconbench.families.splat.dataset import scene_views
    from reconbench.families.splat.models import SplatDims, Teacher2D
    from reconbench.families.splat.nets.backbone import ViTConfig
    from reconbench.families.splat.train import Splits
    from reconbench.scene import Scene
    from reconbench.synthetic.tabletop import ingest

    root = Path(tempfile.mkdtemp(prefix="splat_fixture_"))
    src = types.SimpleNamespace(name="tt", options={"n_scenes": 1, "views": 4, "width": 48, "height": 40,
                                                    "supersample": 1})
    (name,) = ingest(src, root / "scenes", types.SimpleNamespace(seed=0))
    sc = Scene.open(root / "scenes" / name)
    arrays = scene_views(sc, sc.cameras(), SPLAT_SIZE)
    arrays["scene"] = np.zeros(len(arrays["view"]), np.int32)
    views = Views(**arrays, names=[name])
    dims = SplatDims(SPLAT_SIZE, 5, SPLAT_TEACHER["dim"], SPLAT_TEACHER["depth"], SPLAT_TEACHER["heads"])
    torch.manual_seed(0)
    teacher = Teacher2D(ViTConfig(image_size=SPLAT_SIZE, patch=8, dim=16, depth=4, heads=2), 5, 8)
    (root / "models" / "teacher").mkdir(parents=True)
    torch.save(teacher.state_dict(), root / "models" / "teacher" / "model.pt")
    return TrainData(Splits(views, None, root / "models"), None, dims,
                     file_digest(*sorted((root / "scenes" / name / "images").glob("*.png"))))


def _splat_run(spec: ModelSpec) -> RunConfig:
    from reconbench.families.splat.registry import SplatRunConfig

    opts = {"teacher2d": SPLAT_TEACHER, "splatnet": SPLAT_NET, "per_scene": {"steps": 2}}.get(spec.name)
    if opts is None:
        raise KeyError(f"tests/family_fixtures.py: add tiny options for splat model {spec.name!r}")
    bs = 4 if spec.name == "teacher2d" else 1
    return from_dict(SplatRunConfig, {"model": spec.name, "options": opts, "device": "cpu",
                                      "train": _train(30, bs, 3e-3)}, f"tiny splat run {spec.name}")


def _splat_predict(model: Any, run: RunConfig, data: TrainData) -> np.ndarray:
    from reconbench.families.splat.data import episode_views
    from reconbench.families.splat.train import episode

    v, predict = data.train.train, family_predict("splat")
    if run.model == "teacher2d":
        return predict(model, v.images, batch_size=len(v.view))
    c, t = episode_views(v.viewmats, 2, 2, anchor=0)
    return predict(model, [episode(v, c, t)], tile_size=8)[0]["rgb"]


# ----------------------------------------------------------------------------- mono_depth

MONO_GRID = {"hidden": 8, "layers": 2, "directions": 2}
MONO_OPTIONS = {
    "grid_lstm_digits": {"grid": MONO_GRID, "patch": 2, "width": 32},
    "lenet": {"channels": [4, 8], "width": 16},
    "grid_lstm_addition": {"hidden": 16, "layers": 2},
    "stacked_lstm": {"hidden": 16, "layers": 2},
    "grid_lstm_depth": {"grid": MONO_GRID, "patch": 4, "refine_channels": 4},
    "eigen": {"coarse_channels": [4, 8, 8], "coarse_fc": 16, "fine_channels": 8},
    # the live frozen encoder (the feature cache is a dataset output; test_mono_pretrained checks the cached path)
    "pretrained_depth": {"context": "grid_lstm", "grid": MONO_GRID, "width": 8, "refine_channels": 4,
                         "feature_cache": False},
}
MONO_SAMPLES = 8
MONO_STEPS = 80
# Ratios (last 3 steps' mean / first step, measured at seed 0): digits (cross-entropy on 8 fixed images,
# shift off) in 80 steps fall below 0.5, depth (L1 on 4 fixed frames, from the median-depth start) below 0.7;
# the addition models
# see fresh random sums every step, so their cross-entropy can only fall from ln 13 (uniform over the
# vocabulary) towards ln 10 (uniform over the digits) in so few steps: 0.95.
MONO_RATIO = {"class": 0.5, "depth": 0.7, "tokens": 0.95}


def _mono_data() -> TrainData:
    from types import SimpleNamespace

    from reconbench.families.base import array_digest
    from reconbench.families.mono_depth.data import AdditionData, DepthArrays, DigitsSplit, load_digits_split
    from reconbench.families.mono_depth.registry import MonoDims

    d = load_digits_split(0.2, 0)
    digits = DigitsSplit(d.x_train[:MONO_SAMPLES], d.y_train[:MONO_SAMPLES], d.x_test[:4], d.y_test[:4])
    addition = AdditionData(4, 8, 0)
    rng = np.random.default_rng(3)
    h, w = 16, 16
    yy = np.linspace(0, 1, h)[:, None] * np.ones((1, w))
    depth = np.stack([(1.0 + k * 0.5 + 1.5 * yy).astype(np.float32) for k in range(4)])   # floors of 4 tilts
    # brightness encodes depth pixel by pixel (plus a little noise): learnable by both nets in a few steps
    gray = (depth - 1.0) / 3.0 + 0.02 * rng.standard_normal(depth.shape)
    rgb = np.clip(255 * np.repeat(gray[..., None], 3, -1), 0, 255).astype(np.uint8)
    frames = DepthArrays(rgb, depth, np.array(["toy"] * 4), np.arange(4))
    cfg = SimpleNamespace(digits=SimpleNamespace(max_shift=0), data=SimpleNamespace(color_jitter=0.0))
    dims = MonoDims(h, w, float(np.median(depth)))
    return TrainData({"digits": digits, "addition": addition, "depth": frames, "cfg": cfg}, None, dims,
                     array_digest({"x": digits.x_train, "rgb": rgb, "depth": depth}))


def _mono_run(spec: ModelSpec) -> RunConfig:
    from reconbench.families.mono_depth.registry import MonoRunConfig

    if spec.name not in MONO_OPTIONS:
        raise KeyError(f"tests/family_fixtures.py: add tiny options for mono_depth model {spec.name!r} to MONO_OPTIONS")
    bs = 4 if spec.output_kind == "depth" else MONO_SAMPLES
    extra = {"loss": "l1"} if spec.output_kind == "depth" else {}   # scale-invariant log starts near 0 on the toy
    return from_dict(MonoRunConfig, {"model": spec.name, "options": MONO_OPTIONS[spec.name], "device": "cpu",
                                     "train": _train(MONO_STEPS, bs, 2e-3 if extra else 1e-2), **extra}, f"tiny mono_depth run {spec.name}")


def _mono_predict(model: Any, run: RunConfig, data: TrainData) -> np.ndarray:
    x = {"digits": lambda: data.train["digits"].x_train, "tokens": lambda: data.train["addition"].test_tokens,
         "rgb": lambda: data.train["depth"].rgb}[run.spec.input_kind]()
    return family_predict("mono_depth")(model, x)


# ----------------------------------------------------------------------------- the registry of fixtures

FIXTURES: dict[str, FamilyFixture] = {
    "mvs": FamilyFixture(_mvs_data, _mvs_run, _mvs_predict, lambda spec: MVS_RATIO.get(spec.name, 0.5),
                         lambda spec: MVS_VARIANTS.get(spec.name, {})),
    "volumetric": FamilyFixture(_vol_data, _vol_run, _vol_predict, lambda spec: VOL_RATIO[spec.output_kind]),
    "splat": FamilyFixture(_splat_data, _splat_run, _splat_predict, lambda spec: SPLAT_RATIO.get(spec.name, 0.8)),
    "mono_depth": FamilyFixture(_mono_data, _mono_run, _mono_predict, lambda spec: MONO_RATIO[spec.output_kind]),
}
