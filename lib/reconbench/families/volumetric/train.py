"""train@volumetric: the family's training hooks for the shared loop (families.base.train_all) and the
model input they and prediction (predict.py) share.

Each run trains into `ctx.models/<run_name>/` (run.json, last.pt, model.pt, train.json; families.base).
A voxel batch is {"x", "target", "mask"}, a point/mesh batch {"x", "points"}, drawn uniformly with
replacement; the WBCE class weight comes from the training targets and is part of the fingerprint.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from reconbench.families.base import FamilyTraining, RunHooks, TrainData, array_digest, jsonable
from reconbench.families.base import train_run as base_train_run
from reconbench.families.volumetric.losses import (LOSSES, LossOptions, mesh_edge_length, occupancy_pos_weight,
                                                   sample_mesh_surface)
from reconbench.families.volumetric.registry import MODELS, Dims, ModelRunConfig
from reconbench.metrics import voxels as voxel_metrics

Batch = dict[str, torch.Tensor]
log_module = logging.getLogger(__name__)


def dims_of(split: Any) -> Dims:
    """Data shapes of a VoxelSplit (partial (N,G,G,G), image_leafy (N,C,S,S), points (N,P,3))."""
    n, g = split.partial.shape[0], split.partial.shape[-1]
    if split.partial.shape[1:] != (g, g, g):
        raise ValueError(f"partial grids must be (N, G, G, G), got {split.partial.shape}")
    if n == 0:
        raise ValueError("the split has no samples; check the dataset's splits")
    img = split.image_leafy
    return Dims(grid=int(g), image_channels=int(img.shape[1]), image_size=int(img.shape[-1]),
                n_points=int(split.points.shape[1]))


def check_split(split: Any, where: str) -> None:
    """Reject inputs that would train into NaN or nonsense, naming the first bad sample."""
    n = split.partial.shape[0]
    for field in ("target", "image_leafy", "image_leafless", "points"):
        if getattr(split, field).shape[0] != n:
            raise ValueError(f"{where}: {field} has {getattr(split, field).shape[0]} rows, partial has {n}")
    bad = ~np.isin(split.partial, (0.0, 0.5, 1.0)).reshape(n, -1).all(1)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}: partial grid of sample {i} (tree {split.tree_id[i]}, view {split.view[i]}) has "
                         "values other than 0 (free), 0.5 (unknown), 1 (occupied) or NaN; rebuild the dataset")
    if split.target.shape != split.partial.shape:
        raise ValueError(f"{where}: target {split.target.shape} and partial {split.partial.shape} grids differ")
    for field in ("image_leafy", "image_leafless", "points"):
        arr = getattr(split, field)
        finite = np.isfinite(arr.reshape(n, -1)).all(1)
        if not finite.all():
            i = int(np.argmin(finite))
            raise ValueError(f"{where}: {field} of sample {i} (tree {split.tree_id[i]}, view {split.view[i]}) "
                             "has NaN/inf values; rebuild the dataset")


def model_input(model: torch.nn.Module, run: ModelRunConfig, split: Any) -> np.ndarray:
    """The array a model reads: the partial grids (M3D) or the leafy / leafless images (M2D)."""
    if model.input_kind == "partial":
        return split.partial
    return split.image_leafy if run.image == "leafy" else split.image_leafless


def make_sample_batch(model: torch.nn.Module, run: ModelRunConfig, split: Any,
                      device: torch.device = torch.device("cpu")) -> Callable[[np.random.Generator, int], Batch]:
    """sample_batch(rng, batch_size) -> {"x", "target" or "points", "mask"} drawn uniformly with replacement,
    on `device`."""
    x_all = model_input(model, run, split)
    n = x_all.shape[0]
    voxel = model.output_kind == "voxel"

    def sample_batch(rng: np.random.Generator, batch_size: int) -> Batch:
        idx = np.sort(rng.integers(0, n, size=batch_size))
        batch = {"x": torch.from_numpy(np.ascontiguousarray(x_all[idx], dtype=np.float32))}
        if voxel:
            batch["target"] = torch.from_numpy(split.target[idx].astype(np.float32))
            # the seed's mask: every voxel not known to be free (unknown or seen occupied)
            batch["mask"] = torch.from_numpy(split.partial[idx] > 0.25)
        else:
            batch["points"] = torch.from_numpy(np.ascontiguousarray(split.points[idx], dtype=np.float32))
        return {k: v.to(device) for k, v in batch.items()}

    return sample_batch


def make_loss_fn(model: torch.nn.Module, run: ModelRunConfig, opts: LossOptions, pos_weight: float
                 ) -> Callable[[torch.nn.Module, Batch], tuple[torch.Tensor, dict[str, float]]]:
    loss = LOSSES[run.loss]

    def loss_fn(net: torch.nn.Module, batch: Batch) -> tuple[torch.Tensor, dict[str, float]]:
        out = net(batch["x"])
        if net.output_kind == "voxel":
            return loss(out, batch["target"], batch["mask"], opts, pos_weight), {}
        gt = batch["points"]
        if net.output_kind == "points":
            return loss(out, gt, None, opts, pos_weight), {}
        surface = sample_mesh_surface(out, net.faces, gt.shape[1])
        fit = loss(surface, gt, None, opts, pos_weight)
        edge = mesh_edge_length(out, net.faces)
        return fit + opts.mesh_edge_weight * edge, {"fit": float(fit.detach()), "edge": float(edge.detach())}

    return loss_fn


VAL_THRESHOLDS = (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)


def _best_f1(net: torch.nn.Module, x: np.ndarray, target: np.ndarray) -> float:
    """Best pooled F1 over VAL_THRESHOLDS of a voxel model on inputs x (n, ...) against target (n, G, G, G)."""
    dev = next(net.parameters()).device
    p = np.concatenate([torch.sigmoid(net(torch.from_numpy(np.asarray(x[s:s + 8], np.float32)).to(dev))).cpu().numpy()
                        for s in range(0, len(x), 8)])
    return max(voxel_metrics.f1(p >= t, target > 0) for t in VAL_THRESHOLDS)


def make_validate(model: torch.nn.Module, run: ModelRunConfig, split: Any | None, opts: LossOptions,
                  pos_weight: float, max_samples: int, train_split: Any | None = None
                  ) -> Callable[[torch.nn.Module], dict[str, float]] | None:
    """validate(model) -> {"loss", and for voxel models "f1@0.5" and "f1_best" over a small threshold sweep,
    and with `train_split` "train_f1_best", the same on a fixed spread of up to `max_samples // 2` training
    samples (the train-vs-held-out curves of the overfitting claim)}."""
    if split is None or split.partial.shape[0] == 0:
        return None
    n = min(split.partial.shape[0], max_samples)
    loss_fn = make_loss_fn(model, run, opts, pos_weight)
    x_all = model_input(model, run, split)[:n]
    train_idx = None
    if train_split is not None and model.output_kind == "voxel" and len(train_split) > 0:
        # half as many as validated: the curve only needs the level, and this runs at every validation
        n_train = min(len(train_split), max(1, max_samples // 2))
        train_idx = np.unique(np.linspace(0, len(train_split) - 1, n_train).astype(int))
        x_train, t_train = model_input(model, run, train_split)[train_idx], train_split.target[train_idx]

    def validate(net: torch.nn.Module) -> dict[str, float]:
        total, probs = 0.0, []
        dev = next(net.parameters()).device
        for s in range(0, n, 8):
            sl = slice(s, min(n, s + 8))
            vb = {"x": torch.from_numpy(np.asarray(x_all[sl], dtype=np.float32)).to(dev)}
            if net.output_kind == "voxel":
                logits = net(vb["x"])
                target = torch.from_numpy(split.target[sl].astype(np.float32)).to(dev)
                mask = torch.from_numpy(split.partial[sl] > 0.25).to(dev)
                loss = LOSSES[run.loss](logits, target, mask, opts, pos_weight)
                probs.append(torch.sigmoid(logits).cpu().numpy())
            else:
                vb["points"] = torch.from_numpy(np.asarray(split.points[sl], dtype=np.float32)).to(dev)
                loss = loss_fn(net, vb)[0]
            total += float(loss.detach()) * (sl.stop - sl.start)
        out = {"loss": total / n}
        if probs:
            p, g = np.concatenate(probs), split.target[:n]
            # pooled over the validation samples (the reported scores are per-sample means, evaluate.py)
            out["f1@0.5"] = voxel_metrics.f1(p >= 0.5, g > 0)
            out["f1_best"] = max(voxel_metrics.f1(p >= t, g > 0) for t in VAL_THRESHOLDS)
        if train_idx is not None:
            out["train_f1_best"] = _best_f1(net, x_train, t_train)
        return out

    return validate


def load_data(cfg: Any, ctx: Any) -> TrainData:
    """The train split and (where present) the val split of ctx.dataset, checked once for all runs."""
    from reconbench.families.volumetric.data import load_split

    train_split = load_split(ctx.dataset, "train")
    try:
        val_split = load_split(ctx.dataset, "val")
    except (FileNotFoundError, KeyError, ValueError) as e:
        log_module.warning("no validation split (%s): training without validation", e)
        val_split = None
    return training_data(train_split, val_split, str(ctx.dataset))


def training_data(train_split: Any, val_split: Any | None, where: str = "dataset") -> TrainData:
    check_split(train_split, f"{where} train split")
    if val_split is not None:
        check_split(val_split, f"{where} val split")
    return TrainData(train_split, val_split, dims_of(train_split), array_digest(train_split, val_split))


def hooks(name: str, run: ModelRunConfig, model: torch.nn.Module, data: TrainData, device: torch.device,
          val_samples: int = 32) -> RunHooks:
    """Loss, batches and validation of one volumetric run."""
    opts = run.loss_options
    train = data.train.for_input(run.input)
    val = data.val.for_input(run.input) if data.val is not None else None
    pos_weight = opts.pos_weight or occupancy_pos_weight(train.target, opts.weight_power)
    return RunHooks(make_loss_fn(model, run, opts, pos_weight), make_sample_batch(model, run, train, device),
                    make_validate(model, run, val, opts, pos_weight, val_samples, train),
                    summary={"loss": run.loss, "image": run.image, "input": run.input, "pos_weight": pos_weight,
                             "dims": jsonable(data.dims)},
                    fingerprint={"pos_weight": pos_weight})


TRAINING = FamilyTraining("volumetric", MODELS, load_data, hooks,
                          code=("reconbench.families.volumetric.losses", "reconbench.geometry", __name__))


def train_run(name: str, run: ModelRunConfig, train_split: Any, val_split: Any | None, out_dir: Path,
              log: Callable[[dict[str, float], int], None] | None = None, progress: bool = True) -> dict:
    """Train one run on in-memory splits (tests, benchmarks); returns its train.json summary."""
    return base_train_run(TRAINING, name, run, training_data(train_split, val_split), out_dir, log=log,
                          progress=progress)


