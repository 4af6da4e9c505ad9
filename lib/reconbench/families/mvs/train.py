"""train@mvs: train every learned model run through the shared loop (reconbench.training.train).

Each run `<name>` of `cfg.models` goes to `ctx.models/<name>/`: `last.pt` (resumable checkpoint),
`model.pt` (final weights) and `train.json` (the TrainResult summary, model, options, size).
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from reconbench.atomic import write_json
from reconbench.families.mvs import losses as L
from reconbench.families.mvs import modules as M
from reconbench.families.mvs.models import ModelRunConfig, build, count_parameters, predict, _arrays
from reconbench.training import resolve_device, train

log_module = logging.getLogger(__name__)

FIELDS = ("images", "intrinsics", "extrinsics", "depth_min", "depth_max", "depth_gt")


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
        valid = np.isfinite(gt) & (gt >= lo) & (gt <= hi) & np.isfinite(pred)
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


def train_run(name: str, run: ModelRunConfig, train_arrays: Any, val_arrays: Any | None, out_dir: str | Path,
              log_fn: Callable[[dict[str, float], int], None] | None = None, progress: bool = True,
              val_samples: int = 8, validate: Callable[[Any], dict[str, float]] | None = None) -> dict[str, Any]:
    """Train one learned run on `train_arrays` (validated on up to `val_samples` of `val_arrays`, or
    by `validate(model) -> metrics` when given); write model.pt, last.pt and train.json into `out_dir`;
    return the train.json contents."""
    if not run.learned:
        raise ValueError(f"run {name!r}: model {run.model!r} is not learned; nothing to train")
    out_dir = Path(out_dir)
    n = len(_arrays(train_arrays, "images"))
    if n == 0:
        raise ValueError(f"run {name!r}: the train split has no samples; check the dataset@mvs stage")
    good = usable_samples(train_arrays)
    if len(good) == 0:
        raise ValueError(f"run {name!r}: none of the {n} train samples is usable (see the warnings above)")
    device = resolve_device(run.device)
    model = build(run).to(device)
    opts = model.opt
    loss_of = L.loss_for(run.model, opts)

    def loss_fn(m, batch):
        out = m(batch["images"], batch["intrinsics"], batch["extrinsics"], batch["depth_min"], batch["depth_max"])
        return loss_of(out, batch)

    def sample_batch(rng: np.random.Generator, bs: int):
        return batch_tensors(train_arrays, np.sort(rng.choice(good, size=bs, replace=bs > len(good))), device)

    if validate is None and val_arrays is not None and len(_arrays(val_arrays, "images")) > 0:
        nv = len(_arrays(val_arrays, "images"))
        pick = np.unique(np.linspace(0, nv - 1, min(val_samples, nv)).round().astype(int))   # spread over views
        val = {f: _arrays(val_arrays, f)[pick] for f in FIELDS}

        def validate(m):
            depth, _ = predict(m, val, batch_size=2)
            return depth_errors(depth, val["depth_gt"], val["depth_min"], val["depth_max"])

    result = train(name, model, loss_fn, sample_batch, run.train, out_dir, validate=validate, log=log_fn,
                   progress=progress)
    summary = {
        "run": name, "model": run.model, "options": dataclasses.asdict(opts),
        "train": dataclasses.asdict(run.train), "parameters": count_parameters(model), "device": str(device),
        **{k: v for k, v in dataclasses.asdict(result).items()},
        "final_val": result.val_history[-1] if result.val_history else None,
    }
    write_json(out_dir / "train.json", summary)
    return summary


def _load_split(dataset_dir: Path, split: str):
    from reconbench.families.mvs.data import load_samples
    return load_samples(dataset_dir, split)


def train_all(cfg: Any, ctx: Any, log: Callable[[dict[str, float], int], None] | None = None,
              progress: bool = True) -> dict[str, Any]:
    """Train every learned run of `cfg.models` (MVSConfig) on ctx.dataset's train split; validate on
    its val split where there is one. Returns {run name: train.json contents}."""
    runs = {name: run for name, run in cfg.models.items() if run.learned}
    if not runs:
        return {}
    train_arrays = _load_split(ctx.dataset, "train")
    try:
        val_arrays = _load_split(ctx.dataset, "val")
    except (FileNotFoundError, KeyError, ValueError) as e:
        log_module.warning("no val split in %s (%s): training without validation", ctx.dataset, e)
        val_arrays = None
    out = {}
    for name, run in runs.items():
        out[name] = train_run(name, run, train_arrays, val_arrays, ctx.models / name, log_fn=log, progress=progress)
    return out
