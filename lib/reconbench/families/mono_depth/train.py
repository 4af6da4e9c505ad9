"""train@mono_depth: the family's hooks for the shared loop (families.base.train_all).

Each learned run `<name>` of `cfg.models` trains into `ctx.models/<name>/` (run.json, last.pt, model.pt,
train.json). A run's task is its model's `input_kind`:

- digits: cross-entropy (NLL of the softmax) on shifted training digits (the seed's augmentation);
- tokens: cross-entropy on the 16 sum digits of random 15-digit additions (never a held-out one);
- rgb:    the run's depth loss (`si_log` or `l1`) on random training frames, flipped left-right at
          random; validation: median-scaled AbsRel on the val frames. A `pretrained_depth` run with
          options.feature_cache trains its decoder on the dataset's cached frozen-VGG16 maps of those
          frames (the same draws), so the encoder never runs in the training step.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from reconbench.families.base import FamilyTraining, RunHooks, TrainData, array_digest
from reconbench.families.mono_depth.data import (IGNORE, AdditionData, DepthArrays, digit_accuracy, digits_batch,
                                                 load_digits_split, load_split, rgb_tensor, paper_shift)
from reconbench.families.mono_depth.losses import depth_loss
from reconbench.families.mono_depth.predict import predict
from reconbench.families.mono_depth.registry import MODELS, MonoDims, MonoRunConfig

log = logging.getLogger("reconbench.families.mono_depth")
VAL_FRAMES = 32


def _draw(arrays: DepthArrays, rng: np.random.Generator, batch_size: int):
    """Random frames, each flipped left-right with probability 1/2 -> (idx (B,), flip (B,) bool, rgb, depth)."""
    idx = rng.integers(0, len(arrays), batch_size)
    flip = rng.random(batch_size) < 0.5
    rgb, depth = arrays.rgb[idx].copy(), arrays.depth[idx].copy()
    rgb[flip], depth[flip] = rgb[flip][:, :, ::-1], depth[flip][:, :, ::-1]
    return idx, flip, rgb, depth


def depth_batch(arrays: DepthArrays, rng: np.random.Generator, batch_size: int, device: Any = "cpu",
                color_jitter: float = 0.0):
    """Random frames, each flipped left-right with probability 1/2 and (color_jitter > 0) its brightness
    scaled by exp(U(-j, j)) and each channel by exp(U(-j/4, j/4)), clipped to [0, 1]
    -> (rgb (B,3,H,W), depth (B,1,H,W))."""
    _, _, rgb, depth = _draw(arrays, rng, batch_size)
    x = rgb_tensor(rgb, device)
    if color_jitter > 0:
        j = color_jitter
        gain = np.exp(rng.uniform(-j, j, (batch_size, 1)) + rng.uniform(-j / 4, j / 4, (batch_size, 3)))
        x = (x * torch.from_numpy(gain.astype(np.float32)).to(device)[:, :, None, None]).clamp_(0.0, 1.0)
    return x, torch.from_numpy(np.ascontiguousarray(depth)).to(device)[:, None]


def cached_batch(arrays: DepthArrays, feats: dict[str, np.ndarray], rng: np.random.Generator, batch_size: int,
                 device: Any = "cpu"):
    """`depth_batch`'s frames and flips (the same draws), with the frozen encoder's cached maps of each
    (mirrored) frame -> ((relu3_3, relu4_3, rgb), depth (B,1,H,W)); no colour jitter (the maps are fixed)."""
    idx, flip, rgb, depth = _draw(arrays, rng, batch_size)
    which = flip.astype(np.int64)
    f3, f4 = (torch.from_numpy(feats[t][idx, which]).to(device).float() for t in ("relu3_3", "relu4_3"))
    return (f3, f4, rgb_tensor(rgb, device)), torch.from_numpy(np.ascontiguousarray(depth)).to(device)[:, None]


def uses_feature_cache(run: MonoRunConfig) -> bool:
    return run.model == "pretrained_depth" and bool(run.options.feature_cache)


def median_scale(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """pred * median(gt) / median(pred) over the pixels with finite positive gt (per image): (H, W) -> (H, W).
    An image without such pixels is returned unchanged (its metrics are NaN and skipped)."""
    m = np.isfinite(gt) & (gt > 0) & np.isfinite(pred) & (pred > 0)
    if not m.any():
        return pred
    return pred * (np.median(gt[m]) / np.median(pred[m]))


def load_data(cfg: Any, ctx: Any) -> TrainData:
    """Digits, the addition sampler and the depth train / val frames; dims carry the training median depth."""
    digits = load_digits_split(cfg.digits.test_fraction, cfg.digits.seed)
    addition = AdditionData(cfg.addition.digits, cfg.addition.n_test, cfg.addition.seed)
    train, val = load_split(ctx.dataset, "train"), load_split(ctx.dataset, "val")
    finite = train.depth[np.isfinite(train.depth)]
    dims = MonoDims(cfg.data.height, cfg.data.width, float(np.median(finite)) if finite.size else 2.0)
    digest = array_digest({"rgb": train.rgb, "depth": train.depth}, {"rgb": val.rgb, "depth": val.depth},
                          {"x": digits.x_train, "y": digits.y_train}, addition.test_tokens)
    feats = None
    if any(uses_feature_cache(r) for r in cfg.models.values()):
        from reconbench.families.mono_depth.data import FEATURES
        from reconbench.families.mono_depth.registry import ENCODER_TAPS
        from reconbench.pretrained import load_feature_cache

        feats = load_feature_cache(Path(ctx.dataset) / FEATURES, "vgg16", train.rgb, ENCODER_TAPS)
    return TrainData({"digits": digits, "addition": addition, "depth": train, "cfg": cfg, "features": feats},
                     val, dims, digest)


def hooks(name: str, run: MonoRunConfig, model: torch.nn.Module, data: TrainData, device: torch.device) -> RunHooks:
    task = run.task
    if task == "digits":
        split = data.train["digits"]
        ms = data.train["cfg"].digits.max_shift
        shift = paper_shift(split.x_train.shape[-1]) if ms < 0 else ms

        def loss_fn(m, batch):
            x, y = batch
            logits = m(x)
            return F.cross_entropy(logits, y), {"acc": float((logits.argmax(1) == y).float().mean())}

        def sample(rng, bs):
            x, y = digits_batch(split, rng, bs, shift)
            return x.to(device), y.to(device)

        return RunHooks(loss_fn, sample, summary={"max_shift": shift})
    if task == "tokens":
        add: AdditionData = data.train["addition"]

        def loss_fn(m, batch):
            tok, tgt = batch
            logits = m(tok)
            loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), tgt.reshape(-1), ignore_index=IGNORE)
            return loss, {"digit_acc": digit_accuracy(logits.detach(), tgt)}

        def sample(rng, bs):
            tok, tgt = add.batch(rng, bs)
            return tok.to(device), tgt.to(device)

        return RunHooks(loss_fn, sample)
    train: DepthArrays = data.train["depth"]
    if len(train) == 0:
        raise ValueError(f"run {name!r}: the depth train split is empty; check dataset@mono_depth")

    cached = uses_feature_cache(run)

    def loss_fn(m, batch):
        x, depth = batch
        return depth_loss(run.loss, m.decode(*x) if cached else m(x), depth), {}

    val: DepthArrays = data.val
    validate = None
    if val is not None and len(val):
        pick = np.unique(np.linspace(0, len(val) - 1, min(VAL_FRAMES, len(val))).round().astype(int))

        def validate(m):
            from reconbench.metrics.depth import abs_rel

            pred = predict(m, val.rgb[pick])
            vals = [abs_rel(median_scale(p, g), g) for p, g in zip(pred, val.depth[pick])]
            vals = [v for v in vals if np.isfinite(v)]
            return {"abs_rel_median_scaled": float(np.mean(vals)) if vals else float("nan")}

    if cached:
        feats = data.train["features"]
        sample = lambda rng, bs: cached_batch(train, feats, rng, bs, device)  # noqa: E731
    else:
        # a frozen pretrained encoder trains without colour jitter, cached or not (the same function)
        jitter = 0.0 if run.model == "pretrained_depth" else data.train["cfg"].data.color_jitter
        sample = lambda rng, bs: depth_batch(train, rng, bs, device, jitter)  # noqa: E731
    return RunHooks(loss_fn, sample, validate,
                    summary={"loss": run.loss, "init_depth": data.dims.init_depth, "feature_cache": cached})


TRAINING = FamilyTraining("mono_depth", MODELS, load_data, hooks,
                          code=("reconbench.families.mono_depth.losses", "reconbench.families.mono_depth.data",
                                "reconbench.families.mono_depth.predict", __name__))
