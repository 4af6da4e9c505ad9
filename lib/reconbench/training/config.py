"""The generic training loop's typed config and the device switch (pure: no torch at import time)."""

from __future__ import annotations

from dataclasses import dataclass

DEVICES = ("auto", "cpu", "cuda")


class TrainingError(RuntimeError):
    """Training cannot go on (e.g. the loss became NaN); the message names the model, step and fix."""


def resolve_device(device: str):
    """A run's `device` param -> torch.device: "auto" = CUDA when torch sees one, else the CPU."""
    import torch

    if device not in DEVICES:
        raise ValueError(f"device must be one of {list(DEVICES)}, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device; use 'auto' or 'cpu'")
    return torch.device("cuda" if device != "cpu" and torch.cuda.is_available() else "cpu")


@dataclass
class TrainConfig:
    steps: int = 1000
    batch_size: int = 8
    lr: float = 1e-3
    weight_decay: float = 0.0
    lr_schedule: str = "cosine"   # "cosine" | "constant"
    warmup_steps: int = 0
    grad_clip: float = 0.0        # 0 = off
    checkpoint_every: int = 200
    val_every: int = 200
    log_every: int = 10
    seed: int = 0
    threads: int = 0              # torch intra-op threads; 0 = leave as is

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError(f"steps and batch_size must be >= 1 (got {self.steps}, {self.batch_size})")
        if self.lr_schedule not in ("cosine", "constant"):
            raise ValueError(f"lr_schedule must be 'cosine' or 'constant', got {self.lr_schedule!r}")
