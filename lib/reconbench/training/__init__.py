from reconbench.training.loop import DEVICES, TrainConfig, TrainingError, TrainResult, resolve_device, train

__all__ = ["DEVICES", "TrainConfig", "TrainResult", "TrainingError", "resolve_device", "train"]
