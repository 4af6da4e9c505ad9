"""Tiny per-family fixtures for the every-model harness (tests/test_every_model.py).

A family registers ONE `FamilyFixture` in `FIXTURES` below, keyed by its name in
`reconbench.families.FAMILIES`; every model of its `registry.MODELS` is then trained, reloaded and
compared by the harness without editing the test. A fixture gives:

- `data()`               tiny TrainData built by the family's own `training_data` (one batch: the
                         harness trains with batch_size = the number of samples)
- `run(spec)`            a tiny RunConfig of a registered model (tiny options; family fields such as
                         the volumetric loss chosen from the spec's kinds, so a new model of a known
                         kind needs no entry here)
- `predict(model, run, data)` the family's prediction on `data.train` as one float array
- `loss_ratio(spec)`     the factor the loss must fall by in `steps` (final < ratio * first)

Keep everything tiny: the whole harness must stay under ~90 s on a shared 2-core CPU.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from reconbench.config import from_dict
from reconbench.families.base import ModelSpec, RunConfig, TrainData


@dataclass(frozen=True)
class FamilyFixture:
    data: Callable[[], TrainData]
    run: Callable[[ModelSpec], RunConfig]
    predict: Callable[[Any, RunConfig, TrainData], np.ndarray]
    loss_ratio: Callable[[ModelSpec], float]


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
    from reconbench.families.mvs.models import predict

    depth, conf = predict(model, data.train, batch_size=MVS_SAMPLES)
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
    from reconbench.families.volumetric.train import predict

    return predict(run.model, model, data.train, batch_size=VOL_SAMPLES, run=run, progress=False)


# ----------------------------------------------------------------------------- the registry of fixtures

FIXTURES: dict[str, FamilyFixture] = {
    "mvs": FamilyFixture(_mvs_data, _mvs_run, _mvs_predict, lambda spec: MVS_RATIO.get(spec.name, 0.5)),
    "volumetric": FamilyFixture(_vol_data, _vol_run, _vol_predict, lambda spec: VOL_RATIO[spec.output_kind]),
}
