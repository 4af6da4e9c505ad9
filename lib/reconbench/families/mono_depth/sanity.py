"""The seed's sanity studies, trained with the repo's one training loop: digits and 15-digit addition.

`train_digits(model, split, cfg, ckpt_dir)` and `train_addition(model, data, cfg, ckpt_dir)` return
the trained model's held-out figures; the family's train stage (and benchmarks/) call them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from reconbench.families.mono_depth.data import (IGNORE, AdditionData, DigitsSplit, digit_accuracy, digits_batch,
                                                 paper_shift)
from reconbench.training import TrainConfig, TrainResult, train


@torch.no_grad()
def digits_accuracy(model: torch.nn.Module, x: np.ndarray, y: np.ndarray, batch: int = 256) -> float:
    """Share of images (N,1,H,W) classified as their label (N,)."""
    model.eval()
    right = 0
    for i in range(0, len(y), batch):
        right += int((model(torch.from_numpy(x[i:i + batch])).argmax(1) == torch.from_numpy(y[i:i + batch])).sum())
    return right / len(y)


@torch.no_grad()
def ms_per_sample(model: torch.nn.Module, x: torch.Tensor, repeats: int = 3) -> float:
    """Inference CPU time per sample (ms) on one thread, best of `repeats` passes over the batch x
    (one thread's CPU time is what the pass costs whatever else a shared machine runs)."""
    model.eval()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model(x[:2])
        best = float("inf")
        for _ in range(repeats):
            t = time.process_time()
            model(x)
            best = min(best, time.process_time() - t)
    finally:
        torch.set_num_threads(threads)
    return 1000.0 * best / len(x)


def train_digits(name: str, model: torch.nn.Module, split: DigitsSplit, cfg: TrainConfig, ckpt_dir: str | Path,
                 max_shift: int | None = None, progress: bool = False) -> tuple[TrainResult, dict[str, float]]:
    """Train a digit classifier (cross-entropy = NLL of the softmax) on shifted training digits.

    -> (training result, {"acc": test accuracy, "train_acc", "ms_per_sample", "steps"}).
    """
    shift = paper_shift(split.x_train.shape[-1]) if max_shift is None else max_shift

    def loss_fn(m, batch):
        x, y = batch
        logits = m(x)
        return F.cross_entropy(logits, y), {"acc": float((logits.argmax(1) == y).float().mean())}

    res = train(name, model, loss_fn, lambda rng, b: digits_batch(split, rng, b, shift), cfg, ckpt_dir,
                progress=progress)
    figs = {"acc": digits_accuracy(model, split.x_test, split.y_test),
            "train_acc": digits_accuracy(model, split.x_train, split.y_train),
            "ms_per_sample": ms_per_sample(model, torch.from_numpy(split.x_test[:128])),
            "steps": cfg.steps, "train_seconds": res.seconds}
    return res, figs


def train_addition(name: str, model: torch.nn.Module, data: AdditionData, cfg: TrainConfig, ckpt_dir: str | Path,
                   progress: bool = False) -> tuple[TrainResult, dict[str, float]]:
    """Train on random sums (never a held-out one) -> (result, {"digit_acc" on the held-out sums, "steps"})."""

    def loss_fn(m, batch):
        tok, tgt = batch
        logits = m(tok)
        loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), tgt.reshape(-1), ignore_index=IGNORE)
        return loss, {"digit_acc": digit_accuracy(logits.detach(), tgt)}

    res = train(name, model, loss_fn, data.batch, cfg, ckpt_dir, progress=progress)
    model.eval()
    with torch.no_grad():
        logits = model(torch.from_numpy(data.test_tokens))
    return res, {"digit_acc": digit_accuracy(logits, torch.from_numpy(data.test_targets)), "steps": cfg.steps,
                 "train_seconds": res.seconds}
