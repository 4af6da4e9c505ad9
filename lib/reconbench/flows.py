"""Prefect orchestration of the DVC pipeline. Prefect calls DVC, never around it.

`pipeline_flow` runs every DVC stage as a Prefect task, one at a time in graph order
(`dvc repro -s <stage>`: DVC alone decides whether the stage is stale; it holds a repo lock, so
stages run sequentially), streams each stage's output into the Prefect log, fails on a non-zero
exit, and retries a failed stage `flow.retries` times. `serve()` serves it as a deployment on a cron
schedule (`flow.cron` in params.yaml); a schedule needs a running Prefect server (`PREFECT_API_URL`),
so `serve()` refuses to start without one and names the commands that start it.

Every Prefect client and server the project starts runs with telemetry off (`offline_env`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from reconbench.config import REPO_ROOT, ConfigError, from_dict, load_raw, resolve
from reconbench.procs import dvc_bin

# Prefect phones home unless told not to: server analytics (PREFECT_SERVER_ANALYTICS_ENABLED) and the
# client SDK's usage events (DO_NOT_TRACK). Set for this process before Prefect is imported, and
# inherited by every child (prefect server, flow-run subprocesses, DVC stages).
TELEMETRY_OFF = {"PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1"}


class ServeError(ConfigError):
    """`reconbench serve` cannot schedule anything (no Prefect server, bad schedule); names the fix."""


def offline_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """Turn Prefect telemetry off in `env` (default: os.environ, changed in place) and return it."""
    env = os.environ if env is None else env
    env.update(TELEMETRY_OFF)
    return env


@dataclass
class FlowConfig:
    retries: int = 1
    retry_delay_s: int = 10
    cron: str = "0 3 * * *"
    deployment: str = "reconbench-nightly"
    # `reconbench deploy` (more than one machine, see reconbench.multi): the pool pipeline deployment's
    # name, the work queue it and the unlisted family chains go to, and family -> work queue (e.g.
    # {mvs: gpu}: the mvs chain runs only on workers started with `--work-queue gpu`)
    pool_deployment: str = "reconbench-pool"
    pipeline_queue: str = "default"
    queues: dict[str, str] = field(default_factory=dict)


def flow_config(root: Path = REPO_ROOT) -> FlowConfig:
    return from_dict(FlowConfig, resolve(load_raw(root / "params.yaml")).get("flow", {}), "flow")


def stage_order(root: Path = REPO_ROOT) -> list[str]:
    """DVC stage names (e.g. "train@mvs") in an order where every stage follows its dependencies."""
    import networkx as nx
    from dvc.repo import Repo

    with Repo(str(root)) as repo:
        graph = repo.index.graph  # edges point from a stage to the stages it depends on
        order = list(reversed(list(nx.topological_sort(graph))))
        return [_address(s, root) for s in order if s.addressing not in ("dvc.yaml",) and not s.is_data_source]


def pipeline_plan(root: Path = REPO_ROOT):
    """The DVC pipeline split into stages before the family chains, the chains, and stages after
    (multi.split_plan over DVC's own graph)."""
    from dvc.repo import Repo

    from reconbench.multi import split_plan

    with Repo(str(root)) as repo:
        _, _, order, ancestors = stage_graph(repo, root)
    return split_plan(order, ancestors)


def stage_graph(repo, root: Path):
    """(stages, stage -> address, addresses in dependency order, address -> its ancestors' addresses) of an
    open DVC repo's pipeline, data sources and the dvc.yaml pseudo-stage left out."""
    import networkx as nx

    graph = repo.index.graph
    stages = [s for s in graph.nodes if s.addressing != "dvc.yaml" and not s.is_data_source]
    names = {s: _address(s, root) for s in stages}
    order = [names[s] for s in reversed(list(nx.topological_sort(graph))) if s in names]
    # edges point from a stage to its dependencies, so a stage's ancestors are its graph descendants
    ancestors = {names[s]: {names[d] for d in nx.descendants(graph, s) if d in names} for s in stages}
    return stages, names, order, ancestors


def _address(stage, root: Path) -> str:
    """The stage's `dvc repro -s` address relative to `root` (DVC's own `addressing` is relative to the cwd,
    which for a flow run started by a Prefect server is not the repo)."""
    rel = Path(os.path.relpath(stage.path, root))
    return stage.name if rel == Path("dvc.yaml") else f"{rel.as_posix()}:{stage.name}"


def run_dvc_stage(stage: str, root: Path, pipeline_id: str, echo=print) -> None:
    """`dvc repro -s <stage>` with its output streamed line by line; raises on a non-zero exit."""
    env = dict(os.environ, RECONBENCH_PIPELINE_ID=pipeline_id)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    from reconbench.procs import run_group

    def emit(line: str) -> None:
        if line.strip():
            echo(f"[{stage}] {line.rstrip()}")

    # own process group: SIGTERM/SIGINT of the flow reach dvc and its stage, and this returns only once they
    # have stopped (then raises procs.Interrupted, which Prefect does not retry)
    rc = run_group([dvc_bin(), "repro", "-s", stage], cwd=root, env=env, on_line=emit)
    if rc != 0:
        raise RuntimeError(f"DVC stage {stage!r} failed with exit code {rc}; see its log above")


def _make_flow():
    offline_env()
    from prefect import flow, get_run_logger, task

    @task(name="dvc-stage", task_run_name="{stage}")
    def dvc_stage(stage: str, root: str, pipeline_id: str) -> str:
        logger = get_run_logger()
        run_dvc_stage(stage, Path(root), pipeline_id, echo=logger.info)
        return stage

    @flow(name="reconbench-pipeline", log_prints=True)
    def pipeline_flow(root: str = str(REPO_ROOT), stages: list[str] | None = None) -> list[str]:
        """Run the DVC pipeline stage by stage in graph order."""
        from reconbench.config import validate_params
        from reconbench.procs import run_lock

        # one run per checkout (a second run, or `reconbench run --profile X`, is refused while this one runs);
        # every params file is checked before the first stage
        with run_lock(Path(root), "the reconbench Prefect flow"):
            validate_params(Path(root) / "params.yaml")
            cfg = flow_config(Path(root))
            pid = os.environ.get("RECONBENCH_PIPELINE_ID") or f"prefect-{uuid.uuid4().hex[:12]}"
            order = stage_order(Path(root))
            if stages:
                unknown = sorted(set(stages) - set(order))
                if unknown:
                    raise ValueError(f"unknown stage(s) {unknown}; stages: {order}")
                order = [s for s in order if s in stages]
            done = []
            task_fn = dvc_stage.with_options(retries=cfg.retries, retry_delay_seconds=cfg.retry_delay_s)
            for st in order:
                done.append(task_fn(st, root, pid))
            return done

    return pipeline_flow


_FLOW = None


def get_flow():
    """The Prefect flow object (built lazily so importing this module does not import Prefect)."""
    global _FLOW
    if _FLOW is None:
        _FLOW = _make_flow()
    return _FLOW


def __getattr__(name: str):
    # `reconbench.flows.pipeline_flow` is the served deployment's entrypoint (module path): a flow run
    # started by the server imports it from here, without Prefect being imported on plain module import.
    if name == "pipeline_flow":
        return get_flow()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


SERVER_HINT = ("start one in another shell with `PREFECT_SERVER_ANALYTICS_ENABLED=false .venv/bin/prefect server "
               "start --host 127.0.0.1 --port 4200`, then run `PREFECT_API_URL=http://127.0.0.1:4200/api "
               "reconbench serve`")


def server_url() -> str:
    """The API URL of the running Prefect server that PREFECT_API_URL (env or Prefect profile) names.

    ServeError (with the commands to run) when it is unset, because Prefect then uses an ephemeral
    in-process server that never runs schedules, or when that server does not answer /health.
    """
    offline_env()
    import httpx
    from prefect.settings import PREFECT_API_URL

    url = PREFECT_API_URL.value()
    if not url:
        raise ServeError(f"no Prefect server: PREFECT_API_URL is not set, and an ephemeral server never runs "
                         f"schedules; {SERVER_HINT}")
    try:
        ok = httpx.get(f"{url.rstrip('/')}/health", timeout=5.0).status_code == 200
    except httpx.HTTPError as e:
        raise ServeError(f"no Prefect server answers at PREFECT_API_URL={url} ({type(e).__name__}); "
                         f"{SERVER_HINT}") from e
    if not ok:
        raise ServeError(f"the Prefect server at PREFECT_API_URL={url} is not healthy (GET /health failed); "
                         f"{SERVER_HINT}")
    return url


SERVE_STOP_GRACE_S = 15.0   # how long `serve` waits for Prefect's runner to stop after SIGTERM / Ctrl-C


def _exit_soon(signum: int, grace_s: float) -> None:
    """Arm a daemon timer: if this process still runs `grace_s` after signal `signum` (Prefect's shutdown
    waits on a server that has gone), stop its child processes and exit with 128 + signum."""
    def _exit() -> None:
        import psutil

        try:
            print(f"[reconbench] serve: the Prefect runner did not stop within {grace_s:g} s of "
                  f"{signal.Signals(signum).name} (its server gone?); exiting", file=sys.stderr, flush=True)
        except (OSError, ValueError):
            pass
        kids = psutil.Process().children(recursive=True)
        for k in kids:
            with contextlib.suppress(psutil.Error):
                k.terminate()
        psutil.wait_procs(kids, timeout=5)
        for k in kids:
            with contextlib.suppress(psutil.Error):
                k.kill()
        os._exit(128 + signum)

    t = threading.Timer(grace_s, _exit)
    t.daemon = True
    t.start()


@contextlib.contextmanager
def stop_guard(grace_s: float = SERVE_STOP_GRACE_S):
    """While serving: SIGTERM and Ctrl-C always end the process. Prefect's runner handles SIGTERM by stopping
    its loops gracefully, which talks to the server; when that server stops at the same moment the
    shutdown waits on it for minutes. Each signal first arms `_exit_soon`, then Prefect's own handling runs."""
    from prefect.runner import Runner

    original = Runner.handle_sigterm

    def handle_sigterm(self, *args, **kwargs):
        _exit_soon(signal.SIGTERM, grace_s)
        return original(self, *args, **kwargs)

    def on_interrupt(signum, frame):
        _exit_soon(signum, grace_s)
        raise KeyboardInterrupt

    Runner.handle_sigterm = handle_sigterm
    previous = signal.signal(signal.SIGINT, on_interrupt) if threading.current_thread() is threading.main_thread() \
        else None
    try:
        yield
    finally:
        Runner.handle_sigterm = original
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def serve(root: Path = REPO_ROOT, cron: str | None = None, interval_s: float | None = None) -> None:
    """Serve the flow as a deployment on a cron schedule, or every `interval_s` seconds (blocks; Ctrl-C to stop).

    Needs a running Prefect server (see `server_url`); raises ServeError before serving anything otherwise.
    """
    cfg = flow_config(root)
    if interval_s is not None and not interval_s > 0:
        raise ServeError(f"--interval must be a positive number of seconds, got {interval_s}")
    schedule = {"interval": interval_s} if interval_s else {"cron": cron or cfg.cron}
    if "cron" in schedule:
        from prefect.client.schemas.schedules import CronSchedule

        try:
            CronSchedule(cron=schedule["cron"])
        except ValueError as e:
            raise ServeError(f"invalid cron schedule {schedule['cron']!r} (flow.cron or --cron); use five fields "
                             f"such as '0 3 * * *'") from e
    server_url()
    from prefect.types.entrypoint import EntrypointType

    with stop_guard():
        get_flow().serve(name=cfg.deployment, parameters={"root": str(root)},
                         entrypoint_type=EntrypointType.MODULE_PATH, **schedule)
