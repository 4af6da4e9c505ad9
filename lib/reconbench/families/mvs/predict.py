"""Prediction of the MVS family (`base.Predict`): batched depth and confidence for every MVS model
(learned networks and the plane sweep), each sample checked first."""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from reconbench.families.mvs import modules as M
from reconbench.families.mvs.models import model_device

log = logging.getLogger(__name__)


def _arrays(arrays: Any, name: str):
    return arrays[name] if isinstance(arrays, dict) else getattr(arrays, name)


def predict(model, arrays, batch_size: int = 1, on_bad: str = "raise", progress: bool = False
            ) -> tuple[np.ndarray, np.ndarray]:
    """Depth and confidence for every sample of `arrays` (MVSBatchArrays or a dict of its fields).

    Returns depth (N,H,W) float32 and confidence (N,H,W) float32 in [0,1]. Each sample is checked
    first (`modules.check_sample`): a bad one raises MVSInputError naming it (on_bad="raise") or is
    logged and skipped (on_bad="skip": depth NaN, confidence 0). A model output that is not finite
    raises as well, so NaN depth maps are never returned silently.
    """
    if on_bad not in ("raise", "skip"):
        raise ValueError(f"on_bad must be 'raise' or 'skip', got {on_bad!r}")
    images = _arrays(arrays, "images")
    K, E = _arrays(arrays, "intrinsics"), _arrays(arrays, "extrinsics")
    dmin, dmax = _arrays(arrays, "depth_min"), _arrays(arrays, "depth_max")
    N, V, _, H, W = images.shape
    names = M.sample_names(arrays, N)
    depth = np.full((N, H, W), np.nan, np.float32)
    conf = np.zeros((N, H, W), np.float32)
    good = []
    for i in range(N):
        try:
            M.check_sample(images[i], K[i], E[i], float(dmin[i]), float(dmax[i]), names[i])
            good.append(i)
        except M.MVSInputError as e:
            if on_bad == "raise":
                raise
            log.warning("skipping %s", e)
    was_training = getattr(model, "training", False)
    if isinstance(model, nn.Module):
        model.eval()
    dev = model_device(model)
    with torch.no_grad():
        for s in tqdm(range(0, len(good), batch_size), desc="predict", disable=not progress, mininterval=2.0):
            idx = good[s:s + batch_size]
            t = lambda a: torch.as_tensor(np.ascontiguousarray(a[idx]), dtype=torch.float32).to(dev)
            out = model(t(images), t(K), t(E), t(dmin), t(dmax))
            d, c = out["depth"].cpu().numpy(), out["confidence"].cpu().numpy()
            bad = [names[j] for j, dj in zip(idx, d) if not np.all(np.isfinite(dj))]
            if bad:
                raise M.MVSInputError(f"model produced non-finite depth for sample(s) {bad}; check their "
                                      f"cameras and images (the model's weights may be corrupt)")
            depth[idx], conf[idx] = d, c
    if was_training and isinstance(model, nn.Module):
        model.train()
    return depth, conf
