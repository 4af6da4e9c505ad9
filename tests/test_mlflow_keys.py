"""MLflow logs the same key for the same quantity in every model's run: two tiny runs trained through the
shared loop in one stage run share their metric keys (`train_loss`, `lr`, `val_<metric>`), and the
evaluate stage's per-model child runs share their `test_<metric>` keys."""

import mlflow
import numpy as np
import torch
from test_tracking import store  # noqa: F401  (the sqlite MLflow store in a tmp dir)

from reconbench import tracking
from reconbench.training.config import TrainConfig
from reconbench.training.loop import train


def fit_line(name: str, width: int, tracker, out_dir) -> None:
    """A tiny regression run through the shared loop, logging through `tracker`'s child run `name`."""
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(1, width), torch.nn.Linear(width, 1))

    def loss_fn(m, batch):
        x, y = batch
        loss = torch.nn.functional.mse_loss(m(x), y)
        return loss, {"mse": float(loss.detach())}

    def sample(rng: np.random.Generator, n: int):
        x = torch.as_tensor(rng.normal(size=(n, 1)), dtype=torch.float32)
        return x, 2 * x

    def validate(m):
        x = torch.linspace(-1, 1, 8)[:, None]
        return {"mae": float((m(x) - 2 * x).abs().mean())}

    cfg = TrainConfig(steps=4, batch_size=4, log_every=2, val_every=2, checkpoint_every=100)
    with tracker.child_run(name, {"model": "line"}) as child:
        train(name, model, loss_fn, sample, cfg, out_dir / name, validate=validate, log=child.log_metrics,
              progress=False)


def child_runs(uri: str, stage: str):
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string=f"tags.stage = '{stage}'")
    return runs[runs["tags.mlflow.parentRunId"].notna()]


def metric_keys(row) -> set[str]:
    return {c[len("metrics."):] for c, v in row.items() if c.startswith("metrics.") and v == v}


def test_two_training_runs_share_their_metric_keys(store):
    root, uri = store
    with tracking.stage_run("train@fam", {}, "tiny", root) as tr:
        fit_line("small", 2, tr, root)
        fit_line("wide", 8, tr, root)
    kids = child_runs(uri, "train@fam")
    assert sorted(kids["tags.model"]) == ["small", "wide"]
    keys = [metric_keys(row) for _, row in kids.iterrows()]
    assert keys[0] == keys[1] == {"train_loss", "train_mse", "lr", "val_mae"}
    client = mlflow.tracking.MlflowClient(uri)
    steps = [[m.step for m in client.get_metric_history(r, "train_loss")] for r in kids["run_id"]]
    assert steps[0] == steps[1] == [2, 4]


def test_each_models_test_metrics_go_to_its_own_evaluate_child_run(store):
    root, uri = store
    metrics = {"runs": {"small": {"model": "line", "mae": 0.1, "by_cut": {"10mm": {"acc": 0.2}}, "lr": 1e-3},
                        "wide": {"model": "line", "mae": 0.05, "by_cut": {"10mm": {"acc": 0.1}}, "lr": 1e-3}},
               "difficulty": {"n_test": 3}}
    with tracking.stage_run("evaluate@fam", {}, "tiny", root) as tr:
        tracking.log_model_tests(tr, metrics, {"small": "line", "wide": "line", "absent": "line"})
    kids = child_runs(uri, "evaluate@fam")
    assert sorted(kids["tags.model"]) == sorted(kids["tags.mlflow.runName"]) == ["small", "wide"]
    for _, row in kids.iterrows():
        assert metric_keys(row) == {"test_mae", "test_by_cut_10mm_acc"}
        assert row["metrics.test_mae"] == metrics["runs"][row["tags.model"]]["mae"]


def test_model_records_prefers_the_shallowest_record():
    metrics = {"a": {"x": 1}, "probe": {"a": {"x": 2}, "b": {"x": 3}}}
    assert tracking.model_records(metrics, ["a", "b"]) == {"a": {"x": 1}, "b": {"x": 3}}
