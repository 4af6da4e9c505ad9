"""The one generic training loop (`loop.train`) and its config (`config.TrainConfig`).

The config is importable without torch (families' typed configs use it); the loop is loaded on first use.
"""

from reconbench.training.config import DEVICES, TrainConfig, TrainingError, resolve_device

__all__ = ["DEVICES", "TrainConfig", "TrainResult", "TrainingError", "resolve_device", "train"]


def __getattr__(name: str):
    if name in ("train", "TrainResult"):
        from reconbench.training import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'reconbench.training' has no attribute {name!r}")
