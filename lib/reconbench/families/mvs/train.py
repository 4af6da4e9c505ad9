"""train@mvs: the MVS family's training hooks for the shared loop (families.base.train_all).

Each learned run `<name>` of `cfg.models` trains into `ctx.models/<name>/` (run.json, last.pt, model.pt,
train.json; see families.base). A batch is a dict of float32 tensors (FIELDS) of samples drawn
uniformly from the usable training samples; validation scores depth on up to `VAL_SAMPLES` val samples.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from reconbench.families.base import FamilyTraining, RunHooks, TrainData, array_digest, train_run as base_train_run
from reconbench.families.mvs import losses as L
from reconbench.families.mvs import modules as M
from reconbench.families.mvs.predict import _arrays, predict
from reconbench.families.mvs.registry import MODELS, ModelRunConfig

log_module = logging.getLogger(__name__)

FIELDS = ("images", "intrinsics", "extrinsics", "depth_min", "depth_max", "depth_gt")
VAL_SAMPLES = 8


def batch_tensors(arrays: Any, idx: np.ndarray, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
    """The samples `idx` of MVSBatchArrays (or a dict of its fields) as float32 tensors on `device`."""
    return {k: torch.as_tensor(np.ascontiguousarray(_arrays(arrays, k)[idx]), dtype=torch.float32).to(device)
            for k in FIELDS}


def depth_errors(pred: np.ndarray, gt: np.ndarray, depth_min: np.ndarray, depth_max: np.ndarray) -> dict[str, float]:
    """Mean absolute error and AbsRel over valid pixels (finite gt in its sample's range), pooled
    over all samples; pred, gt (N,H,W); depth_min, depth_max (N,). Used for validation only (the
    evaluate stage scores with reconbench.metrics.depth)."""
    lo, hi = depth_min[:, None, None], depth_max[:, None, None]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(gt) & (gt > lo) & (gt <= hi) & np.isfinite(pred)
    if not valid.any():
        return {"mae": float("nan"), "abs_rel": float("nan")}
    err = np.abs(pred[valid] - gt[valid])
    return {"mae": float(err.mean()), "abs_rel": float((err / gt[valid]).mean())}


def usable_samples(arrays: Any) -> np.ndarray:
    """Indices of the samples that pass modules.check_sample; each rejected one is logged by name."""
    images = _arrays(arrays, "images")
    names = M.sample_names(arrays, len(images))
    keep = []
    for i in range(len(images)):
        try:
            M.check_sample(images[i], _arrays(arrays, "intrinsics")[i], _arrays(arrays, "extrinsics")[i],
                           float(_arrays(arrays, "depth_min")[i]), float(_arrays(arrays, "depth_max")[i]), names[i])
            keep.append(i)
        except M.MVSInputError as e:
            log_module.warning("training without %s", e)
    return np.asarray(keep, dtype=np.int64)


def training_data(train_arrays: Any, val_arrays: Any | None) -> TrainData:
    """TrainData of in-memory MVS splits (the dataset part of the fingerprint hashes their arrays)."""
    n = len(_arrays(train_arrays, "images"))
    if n == 0:
        raise ValueError("the MVS train split has no samples; check the dataset@mvs stage")
    return TrainData(train_arrays, val_arrays, None, array_digest({f: _arrays(train_arrays, f) for f in FIELDS},
                                                                  None if val_arrays is None else
                                                                  {f: _arrays(val_arrays, f) for f in FIELDS}))


def load_data(cfg: Any, ctx: Any) -> TrainData:
    """The train split and, where the dataset has one, the val split of ctx.dataset."""
    from reconbench.families.mvs.data import load_samples

    train_arrays = load_samples(ctx.dataset, "train")
    try:
        val_arrays = load_samples(ctx.dataset, "val")
    except (FileNotFoundError, KeyError, ValueError) as e:
        log_module.warning("no val split in %s (%s): training without validation", ctx.dataset, e)
        val_arrays = None
    return training_data(train_arrays, val_arrays)


def hooks(name: str, run: ModelRunConfig, model: torch.nn.Module, data: TrainData, device: torch.device,
          validate: Callable[[Any], dict[str, float]] | None = None) -> RunHooks:
    """Loss, batch sampling and validation of one MVS run."""
    good = usable_samples(data.train)
    if len(good) == 0:
        n = len(_arrays(data.train, "images"))
        raise ValueError(f"run {name!r}: none of the {n} train samples is usable (see the warnings above)")
    loss_of = L.loss_for(run.model, run.options)

    def loss_fn(m, batch):
        out = m(batch["images"], batch["intrinsics"], batch["extrinsics"], batch["depth_min"], batch["depth_max"])
        return loss_of(out, batch)

    def sample_batch(rng: np.random.Generator, bs: int):
        return batch_tensors(data.train, np.sort(rng.choice(good, size=bs, replace=bs > len(good))), device)

    if validate is None and data.val is not None and len(_arrays(data.val, "images")) > 0:
        nv = len(_arrays(data.val, "images"))
        pick = np.unique(np.linspace(0, nv - 1, min(VAL_SAMPLES, nv)).round().astype(int))   # spread over views
        val = {f: _arrays(data.val, f)[pick] for f in FIELDS}

        def validate(m):
            depth, _ = predict(m, val, batch_size=2)
            return depth_errors(depth, val["depth_gt"], val["depth_min"], val["depth_max"])

    return RunHooks(loss_fn, sample_batch, validate)


TRAINING = FamilyTraining("mvs", MODELS, load_data, hooks,
                          code=("reconbench.families.mvs.losses", "reconbench.geometry", __name__))


def train_run(name: str, run: ModelRunConfig, train_arrays: Any, val_arrays: Any | None, out_dir: str | Path,
              log_fn: Callable[[dict[str, float], int], None] | None = None, progress: bool = True,
              validate: Callable[[Any], dict[str, float]] | None = None) -> dict[str, Any]:
    """Train one run on in-memory splits (tests, the training-budget benchmark): `validate(model) ->
    metrics` replaces the default validation when given."""
    if not run.learned:
        raise ValueError(f"run {name!r}: model {run.model!r} is not learned; nothing to train")
    training = TRAINING
    if validate is not None:
        training = FamilyTraining("mvs", MODELS, load_data,
                                  lambda n, r, m, d, dev: hooks(n, r, m, d, dev, validate), TRAINING.code)
    return base_train_run(training, name, run, training_data(train_arrays, val_arrays), out_dir, log=log_fn,
                          progress=progress)
