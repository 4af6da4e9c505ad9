"""Prediction of the splat family (`base.Predict`): teacher logits of images, and the renders of episodes'
target views by a splatnet or the per-scene baseline (which fits its Gaussians to the context views first)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from reconbench.families.base import predict_batches
from reconbench.families.splat.models import PerScene, Teacher2D
from reconbench.families.splat.nets.model import render_episode
from reconbench.families.splat.nets.per_scene import render as render_per_scene
from reconbench.metrics.images import psnr
from reconbench.render import RasterConfig

NUM_CLASSES = 5


def as_numpy(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy()


def fit_render_per_scene(model, b: dict[str, torch.Tensor], size: int, seed: int, curve: dict | None = None
                         ) -> dict[str, torch.Tensor]:
    """The per-scene baseline on one episode: fit Gaussians to the context views, render the targets.

    curve: when a dict, gets "points" [(step, fit seconds so far, mean target PSNR)] at every step of the
    options' `curve`, and "pause", the seconds that scoring took (not part of the fit's time)."""
    callback = None
    if curve is not None:
        t0 = time.perf_counter()
        curve.update(points=[], pause=0.0)

        def callback(step, g):
            t1 = time.perf_counter()
            with torch.no_grad():
                r = render_per_scene(g, b["tgt_vm"], b["tgt_K"], size, model.options.tile_size)
            p = [psnr(np.clip(as_numpy(r["rgb"][i].permute(1, 2, 0)), 0, 1), as_numpy(b["tgt_img"][i].permute(1, 2, 0)))
                 for i in range(len(r["rgb"]))]
            curve["points"].append((step, t1 - t0 - curve["pause"], float(np.mean(p))))
            curve["pause"] += time.perf_counter() - t1
    g = model.fit(b["ctx_img"], b["ctx_depth"], b["ctx_cls"], b["ctx_vm"], b["ctx_K"], NUM_CLASSES, seed,
                  callback=callback)
    with torch.no_grad():
        return render_per_scene(g, b["tgt_vm"], b["tgt_K"], size, model.options.tile_size)


def predict(model, inputs: Any, *, batch_size: int = 1, progress: bool = False, seed: int = 0,
            tile_size: int | None = None) -> Any:
    """The family's `base.Predict`.

    teacher2d: images (N, H, W, 3) uint8 -> class logits (N, C, H, W) float32.
    splatnet, per_scene: episodes (dicts of `train.episode` tensors; targets S x S, S = the context
    images' side) -> per episode its targets' renders as numpy: rgb (T, 3, S, S), depth (T, 1, S, S),
    sem_logits (T, C, S, S). seed: the per-scene fit's; tile_size: the rasterizer's (default: the run's
    options when the model came from `load_model`, else 8).
    """
    if isinstance(model, Teacher2D):
        imgs, dev = np.asarray(inputs), next(model.parameters()).device

        def logits(idx: np.ndarray) -> np.ndarray:
            x = torch.as_tensor(imgs[idx]).permute(0, 3, 1, 2).float().div(255).to(dev)
            return as_numpy(model(x)["logits"])

        out = predict_batches(model, len(imgs), logits, batch_size=batch_size, progress=progress, desc="predict teacher2d")
        return np.concatenate(out) if out else np.zeros((0,), np.float32)
    keys = ("rgb", "depth", "sem_logits")
    tile = tile_size or getattr(getattr(getattr(model, "run_config", None), "options", None), "tile_size", 8)

    def renders(idx: np.ndarray) -> list[dict[str, np.ndarray]]:
        res = []
        for i in idx:
            b = inputs[int(i)]
            S = b["ctx_img"].shape[-1]
            if isinstance(model, PerScene):
                with torch.enable_grad():
                    r = fit_render_per_scene(model, b, S, seed)
            else:
                r = render_episode(model, b, RasterConfig(tile_size=tile))[1]
            res.append({k: as_numpy(r[k]) for k in keys})
        return res

    batches = predict_batches(model, len(inputs), renders, batch_size=batch_size, progress=progress,
                              desc="predict splat")
    return [r for batch in batches for r in batch]
