"""The one generic training loop every family uses.

Checkpoints every `checkpoint_every` steps (atomically) and resumes from the last one after a
crash; validates every `val_every` steps; shows a progress bar; reports metrics per step to a
logger callback (MLflow in stages); batches are drawn from an RNG seeded by (seed, step), so a
resumed run sees exactly the batches an uninterrupted one would. A NaN/inf loss stops training
with a message naming the model and step.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from tqdm.auto import tqdm

from reconbench.atomic import atomic_path
from reconbench.training.config import TrainConfig, TrainingError


@dataclass
class TrainResult:
    steps: int
    seconds: float
    samples_per_sec: float
    final_loss: float
    history: list[dict[str, float]] = field(default_factory=list)
    val_history: list[dict[str, float]] = field(default_factory=list)
    resumed_from: int = 0


def _lr_factor(cfg: TrainConfig, step: int) -> float:
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "constant":
        return 1.0
    prog = (step - cfg.warmup_steps) / max(1, cfg.steps - cfg.warmup_steps)
    return 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(1.0, prog)))


def train_keys(row: dict[str, float]) -> dict[str, float]:
    """A training log row as MLflow metrics: `lr` as is, every other value as `train_<name>`.

    The keys carry no run name, so every model's child run logs the same keys and MLflow's compare view
    and charts line the models of a family up.

    >>> train_keys({"loss": 0.5, "lr": 0.001})
    {'train_loss': 0.5, 'lr': 0.001}
    """
    return {k if k == "lr" else f"train_{k}": v for k, v in row.items()}


def val_keys(metrics: dict[str, float]) -> dict[str, float]:
    """Validation metrics as MLflow metrics: `val_<name>` (the same keys for every model run).

    >>> val_keys({"mae": 0.01})
    {'val_mae': 0.01}
    """
    return {f"val_{k}": v for k, v in metrics.items()}


def train(
    name: str,
    model: torch.nn.Module,
    loss_fn: Callable[[torch.nn.Module, Any], tuple[torch.Tensor, dict[str, float]]],
    sample_batch: Callable[[np.random.Generator, int], Any],
    cfg: TrainConfig,
    ckpt_dir: str | Path,
    validate: Callable[[torch.nn.Module], dict[str, float]] | None = None,
    log: Callable[[dict[str, float], int], None] | None = None,
    progress: bool = True,
    fingerprint: str | None = None,
) -> TrainResult:
    """Train `model` for `cfg.steps` steps.

    loss_fn(model, batch) -> (scalar loss, {metric: float}); sample_batch(rng, batch_size) -> batch;
    validate(model) -> {metric: float} (called in eval mode under no_grad).
    Checkpoints go to `ckpt_dir/last.pt`; the final weights to `ckpt_dir/model.pt`.
    fingerprint: identifies what is being trained (families.base.fingerprint_hash: config, dataset, code,
    seed); a checkpoint is resumed only when it carries the same one (and the same TrainConfig).
    """
    ckpt_dir = Path(ckpt_dir)
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start, history, val_history, seconds_before = 0, [], [], 0.0
    last = ckpt_dir / "last.pt"
    cfg_dict = dataclasses.asdict(cfg)
    if last.exists():
        state = torch.load(last, map_location="cpu", weights_only=False)
        if state.get("cfg") == cfg_dict and state.get("fingerprint") == fingerprint:
            model.load_state_dict(state["model"])
            opt.load_state_dict(state["opt"])
            start, history, val_history = state["step"], state["history"], state["val_history"]
            seconds_before = float(state.get("seconds", 0.0))
            torch.set_rng_state(state["torch_rng"])
        # a checkpoint of another config, dataset or code is ignored: training restarts cleanly

    def save(step: int, seconds: float | None = None) -> None:
        seconds = seconds_before + time.perf_counter() - t0 if seconds is None else seconds
        with atomic_path(last) as tmp:
            torch.save({"model": model.state_dict(), "opt": opt.state_dict(), "step": step, "cfg": cfg_dict,
                        "fingerprint": fingerprint, "history": history, "val_history": val_history, "torch_rng": torch.get_rng_state(),
                        "seconds": seconds}, tmp)

    t0 = time.perf_counter()
    loss_val = float("nan")
    bar = tqdm(range(start, cfg.steps), initial=start, total=cfg.steps, desc=f"train {name}",
               disable=not progress, dynamic_ncols=True, mininterval=2.0)
    model.train()
    for step in bar:
        for g in opt.param_groups:
            g["lr"] = cfg.lr * _lr_factor(cfg, step)
        rng = np.random.default_rng([cfg.seed, step])
        batch = sample_batch(rng, cfg.batch_size)
        loss, metrics = loss_fn(model, batch)
        if not torch.isfinite(loss):
            save(step) if step > start else None
            raise TrainingError(f"{name}: loss became {loss.item()} at step {step}; lower the learning rate "
                                f"(now {cfg.lr}) or check the inputs for NaN. Last good checkpoint: {last}")
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        loss_val = float(loss.detach())
        done = step + 1
        if done % cfg.log_every == 0 or done == cfg.steps:
            row = {"loss": loss_val, **{k: float(v) for k, v in metrics.items()}, "lr": opt.param_groups[0]["lr"]}
            history.append({"step": done, **row})
            bar.set_postfix(loss=f"{loss_val:.4f}")
            if log:
                log(train_keys(row), done)
        if validate and (done % cfg.val_every == 0 or done == cfg.steps):
            model.eval()
            with torch.no_grad():
                vm = validate(model)
            model.train()
            val_history.append({"step": done, **vm})
            if log:
                log(val_keys(vm), done)
        if done % cfg.checkpoint_every == 0 and done < cfg.steps:
            save(done)
    bar.close()
    model.eval()
    # totals over every invocation that trained this run (a resumed or already finished run reports the
    # whole training, not just this call's share)
    seconds = seconds_before + (time.perf_counter() - t0 if start < cfg.steps else 0.0)
    if start < cfg.steps:
        save(cfg.steps, seconds)
    if start == cfg.steps and history:
        loss_val = history[-1]["loss"]
    with atomic_path(ckpt_dir / "model.pt") as tmp:
        torch.save(model.state_dict(), tmp)
    return TrainResult(cfg.steps, seconds, cfg.steps * cfg.batch_size / max(seconds, 1e-9), loss_val, history,
                       val_history, start)
