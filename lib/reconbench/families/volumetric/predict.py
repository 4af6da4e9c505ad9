"""Prediction of the volumetric family (`base.Predict`): a trained or fresh model's outputs for a split."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from reconbench.families.base import predict_batches
from reconbench.families.volumetric.registry import ModelRunConfig
from reconbench.families.volumetric.train import model_input


def predict(model: torch.nn.Module, split: Any, *, batch_size: int = 8, progress: bool = False,
            run: ModelRunConfig | None = None) -> np.ndarray:
    """Model outputs for every sample of `split` (`base.Predict`): (N, G, G, G) float32 probabilities for
    voxel models, (N, P, 3) points for m2d_points, (N, V, 3) vertices (faces: model.faces) for m2d_mesh.
    run: the run's config (default: the one `load_model` attached); it picks the input image."""
    run = run or model.run_config
    x_all = model_input(model, run, split)
    dev = next(model.parameters()).device

    def step(idx: np.ndarray) -> np.ndarray:
        y = model(torch.from_numpy(np.ascontiguousarray(x_all[idx], dtype=np.float32)).to(dev))
        return (torch.sigmoid(y) if model.output_kind == "voxel" else y).cpu().numpy().astype(np.float32)

    outs = predict_batches(model, x_all.shape[0], step, batch_size=batch_size, progress=progress,
                           desc=f"predict {run.model}")
    return np.concatenate(outs) if outs else np.zeros((0,), np.float32)
