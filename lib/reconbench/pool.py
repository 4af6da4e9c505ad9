"""Prefect deployments on a work pool: the pipeline on more than one machine (see reconbench.multi).

`reconbench deploy --pool NAME` registers two kinds of deployment on a work pool (type `process` unless
told otherwise; a Docker or Kubernetes pool takes the same deployments):

- `reconbench-pool-pipeline/<flow.pool_deployment>`: runs the stages before the family chains (ingest,
  poses) in its worker's clone, then one run of each family-chain deployment (in parallel, on whichever
  workers take them), waits for them, then the stages after (report); `publish` commits the merged dvc.lock
  and metrics files to that branch of `origin`.
- `reconbench-family-chain/chain-<family>`: one per family, the family's stages (dataset, train, evaluate)
  in order, on the work queue params.yaml `flow.queues` names for the family (default `flow.pipeline_queue`).

Every stage is one Prefect task that, in the worker's clone and holding the clone's lock, checks out the
flow's commit, writes the upstream stages' results, `dvc pull`s the stage's deps, runs
`dvc repro -s <stage>`, `dvc push`es its outputs, and returns its result (multi.stage_result). A chain
flow stores the results of its stages as a Prefect artifact of its flow run (type `reconbench-result`),
which the pipeline flow reads: Prefect's own result storage is local to each worker.

`reconbench worker --pool NAME [--queue Q]` starts a Prefect process worker for the clone it is run in.
"""

from __future__ import annotations

import json
import os
import sys
import time
import uuid
from pathlib import Path

from reconbench.config import REPO_ROOT
from reconbench.flows import flow_config, offline_env, pipeline_plan, run_dvc_stage, server_url
from reconbench.multi import (CHAIN_FLOW, POOL_FLOW, MultiError, apply_result, check_name, checkout,
                              clone_lock, default_remote, deployment_specs, empty_result, git, head_commit,
                              merge_results, prune_lock, pull_targets, run_dvc, stage_io, stage_result)

RESULT_TYPE = "reconbench-result"


def clone_root(root: str | None = None) -> Path:
    """The worker's clone: `root`, else $RECONBENCH_ROOT, else the checkout this package is imported from."""
    return Path(root or os.environ.get("RECONBENCH_ROOT") or REPO_ROOT).resolve()


def run_pool_stage(stage: str, root: Path, pipeline_id: str, commit: str | None, upstream: dict,
                   echo=print) -> dict:
    """One stage in the worker clone at `root` (module docstring); returns its result."""
    with clone_lock(root):
        if commit:
            before = stage_io(root)
            generated = {"dvc.lock"} | {p for io in before.values() for p in io.uncached}
            generated |= {f for f in git(root, "ls-files").splitlines() if f.endswith(".gitignore")}
            checkout(root, commit, generated)
        apply_result(root, upstream)
        io = stage_io(root)
        if stage not in io:
            raise MultiError(f"stage {stage!r} is not in {root / 'dvc.yaml'} at commit {commit}")
        remote = default_remote(root)
        if remote:
            targets = pull_targets(stage, io)
            if targets:  # --force: the deps must be exactly the upstream outputs, whatever this clone held
                run_dvc(root, "pull", "--force", *targets, echo=echo)
            if io[stage].cached:  # the stage's last outputs, so an up-to-date stage is not re-run; optional
                try:
                    run_dvc(root, "pull", "--allow-missing", *io[stage].cached, echo=echo)
                except MultiError as e:
                    echo(f"[{stage}] its earlier outputs could not be pulled ({e}); DVC decides whether it runs")
        else:
            echo(f"[{stage}] no default DVC remote in {root}: outputs stay in this clone "
                 f"(`reconbench remote add URL` to share them)")
        run_dvc_stage(stage, root, pipeline_id, echo=echo)
        if remote and io[stage].cached:
            run_dvc(root, "push", stage, echo=echo)
        return stage_result(root, stage, io[stage])


def check_branch(root: Path, branch: str) -> str:
    if branch.startswith("-") or git(root, "check-ref-format", "--branch", branch, check=False) != branch:
        raise MultiError(f"publish branch {branch!r} is not a valid git branch name (e.g. results/tiny)")
    return branch


def publish(root: Path, result: dict, branch: str, pipeline_id: str) -> str:
    """Commit the merged dvc.lock and uncached outputs on top of the flow's commit and push it to
    `origin` `branch`; returns the new commit."""
    with clone_lock(root):
        apply_result(root, result)
        prune_lock(root, set(stage_io(root)))
        git(root, "add", "dvc.lock", *sorted(result["files"]))
        ident = [] if git(root, "config", "user.email", check=False) else \
            ["-c", "user.name=reconbench", "-c", "user.email=reconbench@localhost"]
        if git(root, "status", "--porcelain", "--untracked-files=no", check=False):
            git(root, *ident, "commit", "--quiet", "-m", f"reconbench pipeline {pipeline_id}: dvc.lock and metrics")
        git(root, "push", "--quiet", "--force", "origin", f"HEAD:refs/heads/{branch}")
        return head_commit(root)


def _read_result(client, flow_run_id) -> dict:
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterFlowRunId, ArtifactFilterType

    arts = client.read_artifacts(artifact_filter=ArtifactFilter(
        flow_run_id=ArtifactFilterFlowRunId(any_=[flow_run_id]), type=ArtifactFilterType(any_=[RESULT_TYPE])))
    if not arts:
        raise MultiError(f"flow run {flow_run_id} completed but left no {RESULT_TYPE} artifact")
    data = arts[0].data
    return json.loads(data) if isinstance(data, str) else data


def _make_flows():
    offline_env()
    from prefect import flow, get_run_logger, task

    @task(name="dvc-stage-on-pool", task_run_name="{stage}")
    def pool_stage(stage: str, root: str, pipeline_id: str, commit: str | None, upstream: dict) -> dict:
        return run_pool_stage(stage, Path(root), pipeline_id, commit, upstream, echo=get_run_logger().info)

    def run_stages(stages: list[str], root: Path, pid: str, commit: str | None, upstream: dict) -> dict:
        """`stages` one after the other, each given the results of `upstream` and of the ones before it."""
        cfg = flow_config(root)
        stage_task = pool_stage.with_options(retries=cfg.retries, retry_delay_seconds=cfg.retry_delay_s)
        done = empty_result()
        for st in stages:
            done = merge_results(done, stage_task(st, str(root), pid, commit, merge_results(upstream, done)))
        return done

    @flow(name=CHAIN_FLOW, log_prints=True)
    def family_chain_flow(family: str, stages: list[str], commit: str | None = None, pipeline_id: str = "",
                          upstream: dict | None = None, root: str | None = None) -> dict:
        """One family's stages (dataset -> train -> evaluate) in this worker's clone."""
        from prefect.client.orchestration import get_client
        from prefect.client.schemas.actions import ArtifactCreate
        from prefect.runtime import flow_run

        where = clone_root(root)
        pid = pipeline_id or f"chain-{uuid.uuid4().hex[:12]}"
        get_run_logger().info(f"family {family}: stages {stages} in {where}")
        result = run_stages(stages, where, pid, commit, upstream or empty_result())
        with get_client(sync_client=True) as client:
            client.create_artifact(ArtifactCreate(type=RESULT_TYPE, data=result, flow_run_id=flow_run.id,
                                                  description=f"dvc.lock entries and metrics of {stages}"))
        return result

    @flow(name=POOL_FLOW, log_prints=True)
    def pool_pipeline_flow(commit: str | None = None, publish_branch: str | None = None,
                           pipeline_id: str | None = None, root: str | None = None, poll_s: float = 2.0) -> dict:
        """The pipeline over a work pool: pre stages here, family chains as deployment runs, post stages here."""
        from prefect.client.orchestration import get_client
        from prefect.deployments import run_deployment

        from reconbench.multi import chain_deployment_name

        log = get_run_logger()
        where = clone_root(root)
        commit = commit or head_commit(where)
        pid = pipeline_id or os.environ.get("RECONBENCH_PIPELINE_ID") or f"pool-{uuid.uuid4().hex[:12]}"
        if publish_branch:
            check_branch(where, publish_branch)
        plan = pipeline_plan(where)
        log.info(f"pipeline {pid} at commit {commit}: before {plan.pre}, chains {sorted(plan.chains)}, "
                 f"after {plan.post}")
        result = run_stages(plan.pre, where, pid, commit, empty_result())
        runs = {fam: run_deployment(f"{CHAIN_FLOW}/{chain_deployment_name(fam)}", timeout=0, as_subflow=True,
                                    parameters={"family": fam, "stages": stages, "commit": commit,
                                                "pipeline_id": pid, "upstream": result})
                for fam, stages in plan.chains.items()}
        workers, failed = {}, []
        with get_client(sync_client=True) as client:
            pending = dict(runs)
            while pending:
                time.sleep(poll_s)
                for fam, fr in list(pending.items()):
                    fr = client.read_flow_run(fr.id)
                    if fr.state is not None and fr.state.is_final():
                        del pending[fam]
                        workers[fam] = (fr.labels or {}).get("prefect.worker.name", "?")
                        log.info(f"family chain {fam}: {fr.state.type.value} on worker {workers[fam]}")
                        if fr.state.is_completed():
                            result = merge_results(result, _read_result(client, fr.id))
                        else:
                            failed.append(f"{fam} ({fr.state.type.value}, flow run {fr.name})")
        if failed:
            raise RuntimeError(f"family chain(s) failed: {', '.join(failed)}; see their flow runs' logs")
        result = merge_results(result, run_stages(plan.post, where, pid, commit, result))
        published = publish(where, result, publish_branch, pid) if publish_branch else None
        if published:
            log.info(f"published dvc.lock and metrics as {published} on origin/{publish_branch}")
        return {"pipeline_id": pid, "commit": commit, "workers": workers, "published": published,
                "stages": sorted(result["lock"])}

    return {"family_chain_flow": family_chain_flow, "pool_pipeline_flow": pool_pipeline_flow}


_FLOWS: dict | None = None


def get_flows() -> dict:
    global _FLOWS
    if _FLOWS is None:
        _FLOWS = _make_flows()
    return _FLOWS


def __getattr__(name: str):
    # the deployments' entrypoints (`reconbench.pool.pool_pipeline_flow`, module path): built on first access
    if name in ("family_chain_flow", "pool_pipeline_flow"):
        return get_flows()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def ensure_pool(pool: str, pool_type: str = "process") -> bool:
    """Create work pool `pool` of `pool_type` unless it exists; True if it was created."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import WorkPoolCreate
    from prefect.exceptions import ObjectNotFound

    with get_client(sync_client=True) as client:
        try:
            found = client.read_work_pool(pool)
        except ObjectNotFound:
            client.create_work_pool(WorkPoolCreate(name=pool, type=pool_type))
            return True
    if found.type != pool_type:
        raise MultiError(f"work pool {pool!r} exists with type {found.type!r}, not {pool_type!r}; pass "
                         f"--type {found.type} or another --pool")
    return False


def deploy(root: Path, pool: str, pool_type: str = "process", publish_branch: str | None = None,
           echo=print) -> list[str]:
    """Register the pool pipeline and family-chain deployments on `pool` (created when missing) with
    the clone's HEAD as the commit to run; returns the deployments' full names."""
    check_name(pool, "--pool")
    if publish_branch:
        check_branch(root, publish_branch)
    server_url()
    cfg = flow_config(root)
    commit = head_commit(root)
    if git(root, "status", "--porcelain", "--untracked-files=no", check=False):
        echo(f"[reconbench] warning: {root} has uncommitted changes; the workers run commit {commit[:12]} "
             f"without them")
    if not default_remote(root):
        echo(f"[reconbench] warning: no default DVC remote in {root / '.dvc' / 'config'}: workers in other clones "
             f"cannot get each other's outputs (`reconbench remote add URL`, commit .dvc/config)")
    if not git(root, "branch", "-r", "--contains", commit, check=False):
        echo(f"[reconbench] warning: commit {commit[:12]} is on no remote branch; workers in other clones can "
             f"fetch it only after `git push`")
    specs = deployment_specs(pipeline_plan(root), cfg.queues, cfg.pipeline_queue, cfg.pool_deployment,
                             {"commit": commit, "publish_branch": publish_branch})
    if ensure_pool(pool, pool_type):
        echo(f"[reconbench] created work pool {pool!r} (type {pool_type})")
    from prefect.types.entrypoint import EntrypointType

    flows = get_flows()
    by_flow = {POOL_FLOW: flows["pool_pipeline_flow"], CHAIN_FLOW: flows["family_chain_flow"]}
    for spec in specs:
        dep = by_flow[spec.flow].to_deployment(name=spec.name, parameters=spec.parameters,
                                               work_pool_name=pool, work_queue_name=spec.queue,
                                               entrypoint_type=EntrypointType.MODULE_PATH)
        dep.apply(work_pool_name=pool)
        echo(f"[reconbench] deployment {spec.full_name} -> pool {pool}, work queue {spec.queue}")
    return [s.full_name for s in specs]


def worker_command(pool: str, queues: list[str], name: str | None, limit: int | None) -> list[str]:
    """The `prefect worker start` command line of a process worker for this clone."""
    check_name(pool, "--pool")
    cmd = [str(Path(sys.executable).with_name("prefect")), "worker", "start", "--pool", pool, "--type", "process"]
    for q in queues:
        cmd += ["--work-queue", check_name(q, "--queue")]
    if name:
        cmd += ["--name", check_name(name, "--name")]
    if limit:
        cmd += ["--limit", str(int(limit))]
    return cmd


def worker_env(root: Path) -> dict[str, str]:
    """The worker's environment: this clone's code and root, the venv's tools first, telemetry off."""
    env = offline_env(dict(os.environ))
    env["RECONBENCH_ROOT"] = str(root)
    env["PYTHONPATH"] = os.pathsep.join([str(root / "lib")] + [p for p in [env.get("PYTHONPATH")] if p])
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    return env
