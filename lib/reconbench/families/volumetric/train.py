"""Training, loading and prediction for every run in `volumetric.models` (train@volumetric).

Each run trains through the one generic loop (reconbench.training.train) into
`ctx.models/<run_name>/`: `last.pt` (checkpoint, resumable), `model.pt` (final weights),
`run.json` (the run config, data shapes and class weight, written first so a resumed run can tell
whether its checkpoint is still valid) and `train.json` (the TrainResult summary).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from reconbench.atomic import write_json
from reconbench.config import ConfigError, from_dict
from reconbench.families.volumetric.losses import (LOSSES, POINT_LOSSES, VOXEL_LOSSES, LossOptions,
                                                   mesh_edge_length, occupancy_pos_weight,
                                                   sample_mesh_surface)
from reconbench.families.volumetric.models import (MODELS, OUTPUT_OF, Dims, ModelRunConfig, build_model,
                                                   count_params, resolve_device)
from reconbench.metrics import voxels as voxel_metrics
from reconbench.training import train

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


def check_run(name: str, run: ModelRunConfig) -> None:
    """The model/loss pairing must make sense: voxel losses for voxel outputs, point losses for points/meshes."""
    where = f"volumetric.models.{name}"
    if run.model not in MODELS:
        raise ConfigError(f"{where}.model: unknown model {run.model!r}; registered: {sorted(MODELS)}")
    if run.loss not in LOSSES:
        raise ConfigError(f"{where}.loss: unknown loss {run.loss!r}; registered: {sorted(LOSSES)}")
    wanted = VOXEL_LOSSES if OUTPUT_OF[run.model] == "voxel" else POINT_LOSSES
    if run.loss not in wanted:
        raise ConfigError(f"{where}.loss: {run.model} outputs {OUTPUT_OF[run.model]}s; use one of {list(wanted)}")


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


def make_validate(model: torch.nn.Module, run: ModelRunConfig, split: Any | None, opts: LossOptions,
                  pos_weight: float, max_samples: int) -> Callable[[torch.nn.Module], dict[str, float]] | None:
    """validate(model) -> {"loss", and for voxel models "f1@0.5" and "f1_best" over a small threshold sweep}."""
    if split is None or split.partial.shape[0] == 0:
        return None
    n = min(split.partial.shape[0], max_samples)
    loss_fn = make_loss_fn(model, run, opts, pos_weight)
    x_all = model_input(model, run, split)[:n]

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
            out["f1_best"] = max(voxel_metrics.f1(p >= t, g > 0) for t in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7))
        return out

    return validate


def _fingerprint(run: ModelRunConfig, dims: Dims, pos_weight: float) -> dict:
    return {"run": dataclasses.asdict(run), "dims": dataclasses.asdict(dims), "pos_weight": pos_weight}


def train_run(name: str, run: ModelRunConfig, train_split: Any, val_split: Any | None, out_dir: Path,
              log: Callable[[dict[str, float], int], None] | None = None, progress: bool = True,
              val_samples: int = 32, checked: bool = False) -> dict:
    """Train one run into `out_dir`; returns the train.json summary (also written there).
    `checked`: the splits already passed check_split (train_all checks them once for all runs)."""
    check_run(name, run)
    if not checked:
        check_split(train_split, "train split")
        if val_split is not None:
            check_split(val_split, "val split")
    dims = dims_of(train_split)
    opts = from_dict(LossOptions, run.loss_options, f"volumetric.models.{name}.loss_options")
    pos_weight = opts.pos_weight or occupancy_pos_weight(train_split.target, opts.weight_power)
    torch.manual_seed(run.train.seed)
    device = resolve_device(run)
    model = build_model(run, dims, f"volumetric.models.{name}").to(device)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fp = _fingerprint(run, dims, pos_weight)
    run_json = out_dir / "run.json"
    if run_json.exists() and json.loads(run_json.read_text()) != json.loads(json.dumps(fp)):
        (out_dir / "last.pt").unlink(missing_ok=True)  # config changed: the checkpoint is not this run's
    write_json(run_json, fp)
    result = train(name, model, make_loss_fn(model, run, opts, pos_weight),
                   make_sample_batch(model, run, train_split, device), run.train, out_dir,
                   validate=make_validate(model, run, val_split, opts, pos_weight, val_samples),
                   log=log, progress=progress)
    summary = {"run": name, "model": run.model, "loss": run.loss, "image": run.image, "device": str(device),
               "params": count_params(model), "pos_weight": pos_weight, "dims": dataclasses.asdict(dims),
               **dataclasses.asdict(result)}
    previous = out_dir / "train.json"
    if result.resumed_from == result.steps and previous.exists():
        # nothing left to train: keep the timings of the run that did the work
        old = json.loads(previous.read_text())
        summary.update({k: old[k] for k in ("seconds", "samples_per_sec") if k in old})
    write_json(previous, summary)
    return summary


def train_all(cfg: Any, ctx: Any, log: Callable[[dict[str, float], int], None] | None = None,
              progress: bool = True) -> dict:
    """Train every run of `cfg.models` (VolumetricConfig) on the dataset at ctx.dataset -> {run_name: summary}."""
    from reconbench.families.volumetric.data import load_split

    if not cfg.models:
        raise ConfigError("volumetric.models is empty: nothing to train")
    for name, run in cfg.models.items():
        check_run(name, run)
    train_split = load_split(ctx.dataset, "train")
    try:
        val_split = load_split(ctx.dataset, "val")
    except (FileNotFoundError, KeyError, ValueError) as e:
        log_module.warning("no validation split (%s): training without validation", e)
        val_split = None
    check_split(train_split, f"{ctx.dataset} train split")
    if val_split is not None:
        check_split(val_split, f"{ctx.dataset} val split")
    out = {}
    for name, run in cfg.models.items():
        t0 = time.perf_counter()
        out[name] = train_run(name, run, train_split, val_split, ctx.models / name, log=log,
                               progress=progress, checked=True)
        out[name]["wall_seconds"] = time.perf_counter() - t0
    return out


def load_model(cfg: Any, ctx: Any, run_name: str) -> torch.nn.Module:
    """Rebuild a trained run's network from its config and saved data shapes; load model.pt; eval mode."""
    if run_name not in cfg.models:
        raise KeyError(f"run {run_name!r} is not in volumetric.models; runs: {sorted(cfg.models)}")
    run = cfg.models[run_name]
    folder = Path(ctx.models) / run_name
    weights, meta = folder / "model.pt", folder / "run.json"
    if not weights.exists() or not meta.exists():
        raise FileNotFoundError(f"{folder}: no trained model (model.pt/run.json); run the train@volumetric stage")
    saved = json.loads(meta.read_text())
    if saved["run"] != json.loads(json.dumps(dataclasses.asdict(run))):
        raise ValueError(f"{meta}: run {run_name!r} was trained with a different config than "
                         f"volumetric.models.{run_name} now has; rerun the train@volumetric stage")
    dims = Dims(**saved["dims"])
    model = build_model(run, dims, f"volumetric.models.{run_name}")
    model.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    model.to(resolve_device(run))
    model.run_config = run
    return model.eval()


@torch.no_grad()
def predict(run_name: str, model: torch.nn.Module, split: Any, batch_size: int = 8,
            run: ModelRunConfig | None = None, progress: bool = True) -> np.ndarray:
    """Model outputs for every sample of `split`: (N, G, G, G) float32 probabilities for voxel models,
    (N, P, 3) points for m2d_points, (N, V, 3) vertices (faces: model.faces) for m2d_mesh."""
    run = run or getattr(model, "run_config", None) or ModelRunConfig(model="m3d_s")
    x_all = model_input(model, run, split)
    model.eval()
    dev = next(model.parameters()).device
    outs = []
    for s in tqdm(range(0, x_all.shape[0], batch_size), desc=f"predict {run_name}", disable=not progress,
                  mininterval=2.0):
        x = torch.from_numpy(np.ascontiguousarray(x_all[s:s + batch_size], dtype=np.float32)).to(dev)
        y = model(x)
        outs.append((torch.sigmoid(y) if model.output_kind == "voxel" else y).cpu().numpy().astype(np.float32))
    return np.concatenate(outs) if outs else np.zeros((0,), np.float32)
