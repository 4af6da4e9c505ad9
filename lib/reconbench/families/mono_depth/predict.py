"""Prediction of the mono_depth family (`base.Predict`): depth of RGB frames, raw outputs of the sanity models."""

from __future__ import annotations

import numpy as np
import torch

from reconbench.families.base import predict_batches
from reconbench.families.mono_depth.data import rgb_tensor


def predict(model: torch.nn.Module, inputs: np.ndarray, *, batch_size: int = 16, progress: bool = False,
            flip_average: bool = False) -> np.ndarray:
    """The family's `base.Predict`. RGB frames (N, H, W, 3) uint8 -> depth in metres (N, H, W) float32;
    any other array (digits (N, 1, 8, 8) float32, addition tokens (N, L) int64) -> the model's raw outputs
    (class logits) as float32. flip_average (frames only): the geometric mean of the depth of the frame and
    the mirrored depth of its mirror image (training flips frames at random, so both are in distribution)."""
    inputs = np.asarray(inputs)
    frames = inputs.dtype == np.uint8 and inputs.ndim == 4 and inputs.shape[-1] == 3
    dev = next(model.parameters()).device

    def step(idx: np.ndarray) -> np.ndarray:
        if frames:
            x = rgb_tensor(inputs[idx], dev)
            log_depth = model(x)
            if flip_average:
                log_depth = 0.5 * (log_depth + model(x.flip(-1)).flip(-1))
            return torch.exp(log_depth)[:, 0].cpu().numpy()
        return model(torch.from_numpy(np.ascontiguousarray(inputs[idx])).to(dev)).float().cpu().numpy()

    out = predict_batches(model, len(inputs), step, batch_size=batch_size, progress=progress)
    if out:
        return np.concatenate(out).astype(np.float32)
    return np.zeros((0, *inputs.shape[1:3]), np.float32)
