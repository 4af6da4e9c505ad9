import pytest

from reconbench import tracking


@pytest.fixture
def store(tmp_path, monkeypatch):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("RECONBENCH_PIPELINE_ID", "pipe-test-1")
    (tmp_path / "dvc.lock").write_text("schema: '2.0'\n")
    return tmp_path, uri


def test_stage_runs_are_tagged_and_grouped(store):
    import mlflow

    root, uri = store
    with tracking.stage_run("ingest", {"a": 1}, "tiny", root) as tr:
        tr.log_metrics({"n_scenes": 3, "nested": {"x": 0.5}, "skip": "text"})
    with tracking.stage_run("poses", {"b": 2}, "tiny", root):
        pass
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string="tags.pipeline_id = 'pipe-test-1'")
    assert sorted(runs["tags.stage"]) == ["ingest", "poses"]
    row = runs[runs["tags.stage"] == "ingest"].iloc[0]
    assert row["status"] == "FINISHED" and row["metrics.n_scenes"] == 3 and row["metrics.nested.x"] == 0.5
    assert row["tags.dvc_lock_hash"] == tracking.file_hash(root / "dvc.lock") != "none"
    assert len(row["tags.params_hash"]) == 12 and row["tags.profile"] == "tiny"
    assert row["tags.git_commit"]
    assert row["params.a"] == "1"


def test_crashing_stage_marks_run_failed(store):
    import mlflow

    root, uri = store
    with pytest.raises(RuntimeError):
        with tracking.stage_run("train@x", {}, "tiny", root):
            raise RuntimeError("boom")
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["reconbench"], filter_string="tags.stage = 'train@x'")
    assert list(runs["status"]) == ["FAILED"]
