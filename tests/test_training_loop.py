import numpy as np
import pytest
import torch

from reconbench.training import TrainConfig, TrainingError, train


def _problem():
    """Linear regression y = X w* with a known w*; the loop must find it."""
    w_true = torch.tensor([[2.0], [-3.0]])

    def sample(rng: np.random.Generator, n: int):
        x = torch.from_numpy(rng.normal(size=(n, 2)).astype(np.float32))
        return x, x @ w_true

    def loss_fn(model, batch):
        x, y = batch
        loss = torch.nn.functional.mse_loss(model(x), y)
        return loss, {"mse": float(loss.detach())}

    return w_true, sample, loss_fn


def test_loop_learns_known_weights(tmp_path):
    w_true, sample, loss_fn = _problem()
    torch.manual_seed(0)
    model = torch.nn.Linear(2, 1, bias=False)
    cfg = TrainConfig(steps=300, batch_size=16, lr=0.05, checkpoint_every=100, val_every=100, log_every=50)
    res = train("lin", model, loss_fn, sample, cfg, tmp_path, validate=lambda m: {"w0": float(m.weight[0, 0])},
                progress=False)
    assert torch.allclose(model.weight.detach().T, w_true, atol=0.05)
    assert res.steps == 300 and len(res.val_history) == 3 and (tmp_path / "model.pt").exists()


def test_resume_after_crash_matches_uninterrupted_run(tmp_path):
    _, sample, loss_fn = _problem()
    cfg = TrainConfig(steps=40, batch_size=8, lr=0.01, checkpoint_every=10, val_every=1000, log_every=5)

    torch.manual_seed(0)
    ref = torch.nn.Linear(2, 1, bias=False)
    train("ref", ref, loss_fn, sample, cfg, tmp_path / "ref", progress=False)

    calls = {"n": 0}

    def crashing_sample(rng, n):
        calls["n"] += 1
        if calls["n"] == 25:
            raise KeyboardInterrupt("simulated crash")
        return sample(rng, n)

    torch.manual_seed(0)
    model = torch.nn.Linear(2, 1, bias=False)
    with pytest.raises(KeyboardInterrupt):
        train("crash", model, loss_fn, crashing_sample, cfg, tmp_path / "run", progress=False)
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=False)
    assert state["step"] == 20  # last checkpoint before the crash at step 25

    torch.manual_seed(123)  # a fresh process: different init, weights must come from the checkpoint
    model2 = torch.nn.Linear(2, 1, bias=False)
    res = train("crash", model2, loss_fn, sample, cfg, tmp_path / "run", progress=False)
    assert res.resumed_from == 20
    assert torch.allclose(model2.weight, ref.weight, atol=1e-6)


def test_rerun_of_a_finished_run_reports_the_whole_training(tmp_path, monkeypatch):
    from types import SimpleNamespace

    from reconbench.training import loop

    _, sample, loss_fn = _problem()
    cfg = TrainConfig(steps=30, batch_size=8, lr=0.01, checkpoint_every=10, val_every=1000, log_every=5)
    # a fake clock that advances 0.01 s per batch drawn: the loop's timing becomes exact, no wall time involved
    clock = SimpleNamespace(now=0.0)
    monkeypatch.setattr(loop, "time", SimpleNamespace(perf_counter=lambda: clock.now))

    def timed_sample(rng, n):
        clock.now += 0.01
        return sample(rng, n)

    first = train("lin", torch.nn.Linear(2, 1, bias=False), loss_fn, timed_sample, cfg, tmp_path, progress=False)
    assert first.resumed_from == 0 and first.seconds == pytest.approx(0.3)
    again = train("lin", torch.nn.Linear(2, 1, bias=False), loss_fn, timed_sample, cfg, tmp_path, progress=False)
    assert clock.now == pytest.approx(0.3)                     # the rerun drew no batch ...
    assert again.resumed_from == 30 and again.seconds == first.seconds   # ... and reports the first call's time
    assert again.final_loss == first.final_loss and np.isfinite(again.final_loss)
    assert again.samples_per_sec == pytest.approx(30 * 8 / 0.3)


def test_nan_loss_stops_with_message(tmp_path):
    def loss_fn(model, batch):
        return model(batch).sum() * float("nan"), {}

    with pytest.raises(TrainingError, match=r"nanmodel: loss became nan at step 0"):
        train("nanmodel", torch.nn.Linear(2, 1), loss_fn, lambda rng, n: torch.ones(n, 2),
              TrainConfig(steps=5, batch_size=2), tmp_path, progress=False)


def test_bad_train_config_rejected():
    with pytest.raises(ValueError, match="steps"):
        TrainConfig(steps=0)
