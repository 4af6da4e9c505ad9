"""MLflow tracking for stage executions.

Every stage execution is one MLflow run in experiment "reconbench", tagged with:
`stage`, `git_commit`, `dvc_lock_hash` (sha256 of dvc.lock when the stage started), `params_hash` (of the
stage's effective params), `profile`, and `pipeline_id`, which groups the runs of one pipeline execution:
it is `$RECONBENCH_PIPELINE_ID` when set (the `reconbench run` command and the Prefect flow set it), otherwise
derived from the enclosing `dvc repro` process, so a plain `dvc repro` groups its stages too.
Find them with `mlflow.search_runs(filter_string="tags.pipeline_id = '<id>'")`.

The store defaults to SQLite in the repo root (`sqlite:///mlflow.db`), overridable by `MLFLOW_TRACKING_URI`.
A stage that raises marks its run FAILED and re-raises.

A stage killed outright (`kill -9`, OOM) cannot end its run, so each run also carries `pid`, `pid_start` and
`host` tags, and when a stage starts, `end_orphaned_runs` ends the runs of that stage still RUNNING whose
process is gone (same host; PID not alive, or alive with another start time, i.e. reused) as KILLED, tagged
`killed_reason`; their RUNNING child runs (`mlflow.parentRunId`) go with them. Runs from another host, or
without these tags, are left alone: their process cannot be checked from here.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import resource
import socket
import subprocess
import time
import uuid
from pathlib import Path
from typing import Any, Iterable, Iterator

from reconbench.config import REPO_ROOT, flatten, params_hash
from reconbench.procs import is_alive, start_time

EXPERIMENT = "reconbench"
# No telemetry from anything the project starts (MLflow 3 sends usage data unless told not to).
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DO_NOT_TRACK", "true")
log = logging.getLogger("reconbench.tracking")


def tracking_uri(root: Path = REPO_ROOT) -> str:
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{root / 'mlflow.db'}"


def git_commit(root: Path = REPO_ROOT) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12] if path.is_file() else "none"


def pipeline_id() -> str:
    """Id shared by all stage runs of one pipeline execution (see module docstring)."""
    env = os.environ.get("RECONBENCH_PIPELINE_ID")
    if env:
        return env
    try:
        import psutil

        proc = psutil.Process().parent()
        while proc is not None:
            cmd = " ".join(proc.cmdline())
            if "dvc" in Path(proc.exe() or "").name or " dvc " in f" {cmd} " or "/dvc " in cmd or cmd.startswith("dvc"):
                return f"dvc-{proc.pid}-{int(proc.create_time())}"
            proc = proc.parent()
    except Exception:  # psutil may lack permission on some systems; fall back to a fresh id
        pass
    return f"adhoc-{uuid.uuid4().hex[:12]}"


class Tracker:
    """Thin wrapper over the active MLflow run; all methods are no-ops if tracking is disabled."""

    def __init__(self, mlflow_module: Any | None) -> None:
        self._mlflow = mlflow_module

    def log_metrics(self, metrics: dict[str, float], step: int | None = None) -> None:
        if not self._mlflow:
            return
        clean = {_key(k): float(v) for k, v in flatten(metrics).items()
                 if isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float("inf")}
        if clean:
            self._mlflow.log_metrics(clean, step=step)

    def log_params(self, params: dict[str, Any]) -> None:
        if self._mlflow:
            flat = {_key(k): str(v)[:500] for k, v in flatten(params).items()}
            items = list(flat.items())
            for i in range(0, len(items), 100):
                self._mlflow.log_params(dict(items[i:i + 100]))

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        p = Path(path)
        if not self._mlflow or not p.exists():
            return
        if p.is_dir():
            self._mlflow.log_artifacts(str(p), artifact_path)
        else:
            self._mlflow.log_artifact(str(p), artifact_path)

    def set_tags(self, tags: dict[str, str]) -> None:
        if self._mlflow:
            self._mlflow.set_tags(tags)

    @contextlib.contextmanager
    def child_run(self, name: str, params: dict[str, Any]) -> Iterator["ModelRunTracker | None"]:
        """A nested MLflow run for one model run of a family stage (FAILED if the body raises), so the
        MLflow UI's compare view puts the models of a family side by side. Yields None when not tracking."""
        if not self._mlflow:
            yield None
            return
        mlflow = self._mlflow
        parent = mlflow.active_run()
        tags = {k: v for k, v in (parent.data.tags if parent else {}).items() if not k.startswith("mlflow.")}
        tags.update({"model_run": name, "model": name, "parent_stage": tags.get("stage", "")})
        mlflow.start_run(run_name=name, nested=True, tags=tags)
        child = ModelRunTracker(mlflow)
        try:
            child.log_params(params)
            yield child
        except BaseException:
            mlflow.end_run(status="FAILED")
            raise
        mlflow.end_run(status="FINISHED")


class ModelRunTracker(Tracker):
    """The tracker of one model run (a child run): also logs the trained weights as an MLflow model."""

    def log_model(self, run_dir: str | Path) -> None:
        """Log the run folder's trained model (families.base.load_model) as an MLflow PyTorch model, with
        run.json and train.json beside it."""
        if not self._mlflow:
            return
        import mlflow.pytorch
        import torch

        from reconbench.families.base import load_model

        run_dir = Path(run_dir)
        model = load_model(run_dir, device="cpu")
        extra = [str(p) for p in (run_dir / "run.json", run_dir / "train.json") if p.is_file()]
        mlflow.pytorch.log_model(model, name="model", pip_requirements=[f"torch=={torch.__version__.split('+')[0]}"],
                                 extra_files=extra, serialization_format="pickle")


# what a model's metrics record says about the run rather than its test result (settings, the training
# record, the benchmark setup): not logged as test metrics
RUN_FIELDS = frozenset({"model", "options", "train", "lr", "steps", "batch_size", "curve_hash", "bench", "config_hash"})


def as_test_metrics(record: dict[str, Any]) -> dict[str, float]:
    """One model's evaluation record -> flat MLflow metrics `test_<name>` (nested names joined by `_`),
    numeric leaves only, run fields (RUN_FIELDS) left out; the same quantity gets the same key in
    every model's run.

    >>> as_test_metrics({"overall": 0.004, "by_cut": {"100mm": {"acc": 0.003}}, "lr": 0.001, "model": "m"})
    {'test_overall': 0.004, 'test_by_cut_100mm_acc': 0.003}
    """
    def leaves(d: dict[str, Any], prefix: str) -> dict[str, float]:
        out: dict[str, float] = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(leaves(v, f"{prefix}{k}_"))
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                out[f"{prefix}{k}"] = v
        return out

    return leaves({k: v for k, v in record.items() if k not in RUN_FIELDS}, "test_")


def model_records(metrics: dict[str, Any], names: Iterable[str]) -> dict[str, dict]:
    """{run name: its evaluation record} for the `names` found in a family's metrics: the first dict
    under a key equal to the name, searched breadth first (families nest runs under groups such as
    `runs` or a study name)."""
    wanted, found = set(names), {}
    level = [metrics]
    while level and wanted - set(found):
        nxt = []
        for d in level:
            for k, v in d.items():
                if not isinstance(v, dict):
                    continue
                if k in wanted and k not in found:
                    found[k] = v
                else:
                    nxt.append(v)
        level = nxt
    return found


def log_model_tests(tracker: "Tracker", metrics: dict[str, Any], models: dict[str, str]) -> None:
    """Log each model's test metrics on its own child run of the evaluate stage's run (named after the
    model run, tag `model`), so MLflow's compare view lines the models of a family up.
    `models`: run name -> architecture (logged as param `model`, as the training child runs do)."""
    for name, record in model_records(metrics, models).items():
        with tracker.child_run(name, {"model": models[name]}) as child:
            if child:
                child.log_metrics(as_test_metrics(record))


def _key(k: str) -> str:
    # MLflow keys allow alphanumerics, _ - . space / only
    return "".join(c if c.isalnum() or c in "_-. /" else "_" for c in k)


def process_tags() -> dict[str, str]:
    """Tags that identify this stage process: `pid`, `pid_start` (its start time, s) and `host`."""
    pid = os.getpid()
    return {"pid": str(pid), "pid_start": str(start_time(pid) or 0), "host": socket.gethostname()}


def orphan_reason(tags: dict[str, str], host: str) -> str | None:
    """Why a RUNNING run with these tags has no process any more, or None if it may still be running
    (or cannot be checked from `host`)."""
    try:
        pid, start = int(tags["pid"]), int(tags.get("pid_start") or 0)
    except (KeyError, ValueError):
        return None
    if tags.get("host") != host:
        return None
    if is_alive(pid):
        if not start or is_alive(pid, start):
            return None
        return f"PID {pid} on {host} now belongs to another process (start time differs from {start})"
    return f"process {pid} on {host} is gone"


def end_orphaned_runs(client: Any, experiment_id: str, stage: str, host: str | None = None) -> list[str]:
    """End as KILLED the RUNNING runs of `stage` whose process is gone, and their RUNNING child runs.

    client: an `mlflow.tracking.MlflowClient`. Returns the ended run ids."""
    from mlflow.entities import ViewType

    host = host or socket.gethostname()
    ended: list[str] = []
    running = client.search_runs([experiment_id], f"tags.stage = '{stage}' and attributes.status = 'RUNNING'",
                                 run_view_type=ViewType.ACTIVE_ONLY, max_results=1000)
    for run in running:
        reason = orphan_reason(run.data.tags, host)
        if reason is None:
            continue
        children = client.search_runs([experiment_id], f"tags.`mlflow.parentRunId` = '{run.info.run_id}' "
                                      "and attributes.status = 'RUNNING'", max_results=1000)
        for r in [*children, run]:
            client.set_tag(r.info.run_id, "killed_reason", f"{reason}; ended by the next `{stage}` run (pid "
                                                           f"{os.getpid()})")
            client.set_terminated(r.info.run_id, status="KILLED")
            ended.append(r.info.run_id)
        log.warning("MLflow run %s (%s) was left RUNNING: %s; marked KILLED", run.info.run_id, stage, reason)
    return ended


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of the child processes it has waited for."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


@contextlib.contextmanager
def stage_run(stage: str, params: dict[str, Any], profile: str = "default", root: Path = REPO_ROOT,
              hashed: dict[str, Any] | None = None) -> Iterator[Tracker]:
    """Open an MLflow run for one stage execution; FAILED if the body raises.

    `params` are logged as MLflow params; the `params_hash` tag hashes `hashed` (the stage's own params
    section, as DVC tracks it) when given, else `params`.

    Set RECONBENCH_TRACKING=0 to disable tracking (e.g. a quick local debug run).
    """
    if os.environ.get("RECONBENCH_TRACKING", "1") == "0":
        yield Tracker(None)
        return
    for name in ("alembic", "mlflow", "urllib3"):
        logging.getLogger(name).setLevel(logging.WARNING)
    import mlflow

    mlflow.set_tracking_uri(tracking_uri(root))
    if mlflow.get_experiment_by_name(EXPERIMENT) is None:
        artifacts = (root / "mlartifacts").as_uri() if "MLFLOW_TRACKING_URI" not in os.environ else None
        try:
            mlflow.create_experiment(EXPERIMENT, artifact_location=artifacts)
        except Exception:  # another stage created it concurrently
            pass
    experiment = mlflow.set_experiment(EXPERIMENT)
    end_orphaned_runs(mlflow.tracking.MlflowClient(), experiment.experiment_id, stage)
    tags = {
        "stage": stage,
        "git_commit": git_commit(root),
        "dvc_lock_hash": file_hash(root / "dvc.lock"),
        "params_hash": params_hash(params if hashed is None else hashed),
        "profile": profile,
        "pipeline_id": pipeline_id(),
        **process_tags(),
    }
    run = mlflow.start_run(run_name=f"{stage}-{time.strftime('%Y%m%d-%H%M%S')}", tags=tags)
    tracker = Tracker(mlflow)
    t0, c0 = time.perf_counter(), cpu_seconds()

    def log_times() -> None:
        mlflow.log_metrics({"stage_seconds": time.perf_counter() - t0, "stage_cpu_seconds": cpu_seconds() - c0})

    try:
        tracker.log_params(params)
        yield tracker
    except BaseException:
        log_times()
        mlflow.end_run(status="FAILED")
        raise
    log_times()
    mlflow.end_run(status="FINISHED")
    log.info("MLflow run %s (%s) finished", run.info.run_id, stage)
