"""`reconbench` console script: the pipeline's operations in one place.

    reconbench run [--profile tiny|default|cpu_long|large] [--flow] [--jobs N] [STAGE ...]
                                                             run the pipeline (dvc repro, N family chains at once,
                                                             or the Prefect flow)
    reconbench serve [--cron "0 3 * * *" | --interval S]     serve the Prefect flow on a schedule (needs a server)
    reconbench ingest PATH [--name N] [--kind K] [--no-run]  add a folder as a source, then pose + score it
    reconbench stages                                        list the DVC stages in graph order
    reconbench ui                                            how to open the MLflow and Prefect UIs
  more than one machine (README "On more than one machine"):
    reconbench remote add URL [--name N] [--local]           the default DVC remote (directory, ssh://, s3://)
    reconbench pull                                          fetch the outputs of the committed dvc.lock
    reconbench deploy --pool NAME [--publish BRANCH] [--run] register the pool pipeline + family chains
    reconbench worker --pool NAME [--queue Q ...]            a Prefect process worker for this clone
    reconbench tracking-server --db URI --artifacts DIR      an MLflow server (database + artifact store)

Every user error (bad argument, params, input folder) is one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import sys
import time
import uuid
from pathlib import Path

from reconbench.config import (REPO_ROOT, ConfigError, add_reconstruct_source, check_sections, load_raw,
                               plan_source, resolve, set_profile, write_params_text)


def _env(root: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RECONBENCH_PIPELINE_ID", f"run-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def cmd_run(args: argparse.Namespace) -> int:
    from reconbench.procs import run_lock

    root = Path(args.root)
    if args.jobs is not None:
        from reconbench.parallel import JobsError, check_jobs

        check_jobs(args.jobs)
        if args.flow and args.jobs > 1:
            raise JobsError(f"--jobs {args.jobs} with --flow: the Prefect flow runs one stage at a time; drop "
                            f"--flow, or pass --jobs 1")
    # one run per checkout, taken before anything is written (the profile line included); every params file
    # is checked with the profile this run will use before it is switched and before the first stage runs
    with run_lock(root, "reconbench run"):
        params_path = root / "params.yaml"
        if args.profile:
            profiles = load_raw(params_path).get("profiles", {}) or {}
            if args.profile not in profiles:
                raise ConfigError(f"--profile {args.profile!r} is not defined in {params_path}; valid: "
                                  f"{sorted(profiles)}")
        from reconbench.config import validate_params

        validate_params(params_path, args.profile)
        if args.profile:
            _refuse_if_dvc_runs(root, f"switching params.yaml to profile {args.profile!r}")
            if set_profile(params_path, args.profile):
                print(f"[reconbench] params.yaml: profile set to {args.profile!r}")
        return _run_pipeline(root, args)


def _refuse_if_dvc_runs(root: Path, what: str) -> None:
    from reconbench.procs import Busy, dvc_lock_held

    if dvc_lock_held(root):
        raise Busy(f"{root.resolve()}: a DVC command (dvc repro?) holds the repo lock {root / '.dvc' / 'tmp' / 'lock'}; "
                   f"refusing {what} under it: wait for it to finish, then retry")


def _run_pipeline(root: Path, args: argparse.Namespace) -> int:
    env = _env(root)
    t0 = time.perf_counter()
    if args.flow:
        os.environ.update(env)
        from reconbench.flows import get_flow

        get_flow()(root=str(root))
        rc = 0
    else:
        from reconbench.parallel import default_jobs, run_parallel

        jobs = args.jobs if args.jobs is not None else default_jobs()
        # --jobs 1: one `dvc repro`; more: the family chains side by side in worktrees (reconbench.parallel),
        # every `dvc repro` in its own process group (SIGTERM/SIGINT reach dvc and its stage)
        rc = run_parallel(root, jobs, list(args.targets or []), args.force, env)
    dt = time.perf_counter() - t0
    print(f"[reconbench] pipeline {'finished' if rc == 0 else 'FAILED'} in {dt / 60:.1f} min "
          f"(pipeline_id {env['RECONBENCH_PIPELINE_ID']})")
    if rc == 0:
        print(f"[reconbench] report: {root / 'reports' / 'index.html'}  (Markdown: {root / 'reports' / 'report.md'})")
        print("[reconbench] MLflow UI: mlflow ui --backend-store-uri sqlite:///mlflow.db")
    return rc


def cmd_serve(args: argparse.Namespace) -> int:
    from reconbench.flows import serve

    serve(Path(args.root), cron=args.cron, interval_s=args.interval)
    return 0


def cmd_stages(args: argparse.Namespace) -> int:
    from dvc.exceptions import DvcException

    from reconbench.flows import stage_order

    try:
        order = stage_order(Path(args.root))
    except DvcException as e:  # e.g. a malformed dvc.yaml: DVC's own message names the file and line
        raise ConfigError(f"{Path(args.root) / 'dvc.yaml'}: {e}") from e
    print("\n".join(order))
    return 0


def check_source(entry: dict[str, str], root: Path) -> list[str]:
    """Validate a new source before it goes into params.yaml: its kind and name (SourceConfig), then that its
    reader really reads the folder (into a throw-away folder). Returns the scene names it would produce.

    Raises ConfigError/IngestError (one line) on failure, or when a scene name is taken by an existing scene.
    """
    import tempfile

    from reconbench.config import from_dict
    from reconbench.ingest import IngestConfig, IngestContext, SourceConfig, get_reader

    src = from_dict(SourceConfig, dict(entry), f"reconbench ingest: new source {entry['name']!r}")
    raw = load_raw(root / "params.yaml")
    params = resolve(raw)
    ing = params.get("ingest") or {}
    cfg = from_dict(IngestConfig, {k: v for k, v in ing.items() if k != "sources"}, "ingest")
    ctx = IngestContext(seed=int(params.get("seed", 0)), max_image_size=cfg.max_image_size, repo_root=root,
                        png_compress_level=1)
    print(f"[reconbench] checking that the {src.kind} reader can read {entry['path']} ...", flush=True)
    # the readers' progress bars would garble the one-line error; the stage shows them (and any warnings) later
    with tempfile.TemporaryDirectory(prefix="reconbench-ingest-check-") as tmp, \
            contextlib.redirect_stderr(io.StringIO()):
        names = get_reader(src.kind)(src, Path(tmp), ctx)
    existing = root / "data" / "scenes"
    taken = sorted(n for n in names if (existing / n).exists())
    if taken:
        raise ConfigError(f"scene name(s) {taken} already exist in {existing}; pass --name to choose another")
    return names


def default_source_name(path: Path) -> str:
    """A valid source name from a folder or file name: "My Photos (2)" -> "My_Photos_2"."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem if path.is_file() else path.name).strip("_.-") or "source"


def cmd_ingest(args: argparse.Namespace) -> int:
    from reconbench.ingest import READERS, detect_format

    root = Path(args.root)
    params_path = root / "params.yaml"
    try:
        folder = Path(args.path).expanduser().resolve()
        folder.stat()
    except (RuntimeError, OSError) as e:  # a symlink loop (RuntimeError before Python 3.13, ELOOP after)
        if isinstance(e, FileNotFoundError):
            folder = Path(args.path).expanduser().absolute()
        else:
            why = "a symlink loop" if isinstance(e, RuntimeError) or getattr(e, "errno", None) == 40 else \
                (getattr(e, "strerror", None) or str(e))
            raise ConfigError(f"{args.path}: cannot be followed ({why}); pass the real folder") from None
    if not folder.exists():
        raise ConfigError(f"{folder}: does not exist; pass a folder of images, a dataset folder or a point cloud file")
    if args.kind and args.kind not in READERS:
        raise ConfigError(f"--kind {args.kind!r} is not a source kind; valid kinds: {sorted(READERS)}")
    kind = args.kind or detect_format(folder)
    name = args.name or default_source_name(folder)
    try:
        rel = os.path.relpath(folder, root)
    except ValueError:
        rel = str(folder)
    entry = {"name": name, "kind": kind, "path": rel}
    if kind != "rgbd":   # a capture no family reads: adding it re-runs no family stage (RGB-D frames are
        entry["benchmark"] = False   # also a depth test set: mono_depth evaluates on every ingested one)
    from reconbench.procs import run_lock

    with run_lock(root, "reconbench ingest"):
        return _ingest_locked(args, root, params_path, entry, name, kind)


def _ingest_locked(args: argparse.Namespace, root: Path, params_path: Path, entry: dict, name: str, kind: str) -> int:
    raw = check_sections(load_raw(params_path), str(params_path))
    file, new, where = plan_source(params_path, raw, entry)   # refuses before the reader check where it cannot go in
    names = check_source(entry, root)
    _refuse_if_dvc_runs(root, f"adding source {name!r} to {where}")
    write_params_text(file, new)
    print(f"[reconbench] added source {name!r} (kind {kind}, {len(names)} scene(s)) -> {where}")
    from reconbench.ingest.registry import PROCEDURAL_KINDS

    if kind not in PROCEDURAL_KINDS and add_reconstruct_source(root / "dvc.yaml", name):
        print(f"[reconbench] {name!r} gets its own reconstruct@{name} stage (dvc.yaml vars reconstruct_sources)")
    if args.no_run:
        return 0
    from reconbench.procs import run_group

    rc = run_group([str(Path(sys.executable).with_name("dvc")), "repro", "poses"], cwd=root, env=_env(root))
    metrics_file = root / "reports" / "metrics" / "poses.json"
    if not metrics_file.is_file():  # the poses stage did not get as far as scoring
        return rc or 1
    metrics = json.loads(metrics_file.read_text())["scenes"]
    failed = []
    for scene, m in metrics.items():
        if scene in names:
            print(f"[reconbench] {scene}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                         for k, v in m.items()))
            if m.get("status") == "failed":
                failed.append(f"{scene} registered {m.get('num_registered', 0)}/{m.get('num_images', '?')}"
                              + (f" ({m['reason']})" if m.get("reason") else ""))
    if failed:  # the new scene is judged on its own, with or without ground truth
        print(f"[reconbench] FAILED: {'; '.join(failed)}", file=sys.stderr)
        return 1
    return rc


def cmd_export(args: argparse.Namespace) -> int:
    from reconbench.reconstruct.export import export_scene

    print(json.dumps(export_scene(Path(args.root), args.scene, args.format, Path(args.dir))))
    return 0


def cmd_ui(args: argparse.Namespace) -> int:
    print("MLflow:  .venv/bin/mlflow ui --backend-store-uri sqlite:///mlflow.db   (http://127.0.0.1:5000)")
    print("Prefect: PREFECT_SERVER_ANALYTICS_ENABLED=false .venv/bin/prefect server start --host 127.0.0.1   "
          "(http://127.0.0.1:4200), then `PREFECT_API_URL=http://127.0.0.1:4200/api reconbench serve` in another shell")
    return 0


def cmd_remote(args: argparse.Namespace) -> int:
    from reconbench.multi import add_remote

    add_remote(Path(args.root), args.url, args.name, args.local)
    where = ".dvc/config.local" if args.local else ".dvc/config (commit it so every clone shares the remote)"
    print(f"[reconbench] default DVC remote {args.name!r} = {args.url} in {where}")
    return 0


def cmd_pull(args: argparse.Namespace) -> int:
    from reconbench.multi import MultiError, default_remote, run_dvc

    root = Path(args.root)
    if not default_remote(root):
        raise MultiError(f"{root / '.dvc' / 'config'}: no default DVC remote; `reconbench remote add URL` "
                         f"(or `dvc remote add -d NAME URL`) first")
    from reconbench.multi import pull

    pull(root, args.targets, timeout_s=args.timeout)
    return 0


def cmd_deploy(args: argparse.Namespace) -> int:
    from reconbench.pool import deploy

    names = deploy(Path(args.root), args.pool, args.type, args.publish)
    print(f"[reconbench] start a worker in each worker's clone: reconbench worker --pool {args.pool} "
          f"[--queue QUEUE ...]")
    if not args.run:
        print(f"[reconbench] run it: prefect deployment run '{names[0]}'  (or reconbench deploy ... --run)")
        return 0
    from prefect.deployments import run_deployment

    pid = _env(Path(args.root))["RECONBENCH_PIPELINE_ID"]
    print(f"[reconbench] running {names[0]} as pipeline_id {pid} (waiting for it to finish)", flush=True)
    fr = run_deployment(names[0], timeout=args.timeout, parameters={"pipeline_id": pid})
    state = fr.state.type.value if fr.state else "UNKNOWN"
    print(f"[reconbench] flow run {fr.name} ({fr.id}): {state}")
    return 0 if fr.state is not None and fr.state.is_completed() else 1


def cmd_worker(args: argparse.Namespace) -> int:
    from reconbench.flows import server_url
    from reconbench.pool import worker_command, worker_env

    root = Path(args.root).resolve()
    server_url()
    cmd = worker_command(args.pool, args.queue or [], args.name, args.limit)
    print(f"[reconbench] worker for clone {root}: {' '.join(cmd)}", flush=True)
    os.execve(cmd[0], cmd, worker_env(root))  # the worker takes this process's PID (stop it by PID)


def tracking_server_command(db: str, artifacts: str, host: str, port: int) -> list[str]:
    """`mlflow server` with a database backend store and a proxied artifact store (`--artifacts-destination`:
    a directory or s3://...), one worker process."""
    if "://" not in db:
        raise ConfigError(f"--db {db!r}: pass a database URI, e.g. sqlite:////srv/mlflow/mlflow.db or "
                          f"postgresql://user@host/mlflow")
    if db.startswith("file:") or not re.match(r"^[a-z][a-z0-9+]*://", db):
        raise ConfigError(f"--db {db!r}: a database URI (sqlite:///, postgresql://, mysql://) is needed; "
                          f"a file store cannot be shared by several workers")
    if "://" not in artifacts:
        artifacts = Path(artifacts).expanduser().resolve().as_uri()
    if not 0 < port < 65536:
        raise ConfigError(f"--port {port}: not a TCP port")
    return [str(Path(sys.executable).with_name("mlflow")), "server", "--backend-store-uri", db,
            "--artifacts-destination", artifacts, "--serve-artifacts", "--host", host, "--port", str(port),
            "--workers", "1"]


def cmd_tracking_server(args: argparse.Namespace) -> int:
    cmd = tracking_server_command(args.db, args.artifacts, args.host, args.port)
    if args.host != "127.0.0.1":
        print(f"[reconbench] warning: --host {args.host} is reachable from other machines; MLflow has no "
              f"authentication here: keep it behind a firewall or a VPN", file=sys.stderr)
    env = dict(os.environ, MLFLOW_DISABLE_TELEMETRY="true", DO_NOT_TRACK="true")
    print(f"[reconbench] MLflow tracking server: {' '.join(cmd)}\n[reconbench] on every worker: "
          f"export MLFLOW_TRACKING_URI=http://{args.host}:{args.port}", flush=True)
    os.execve(cmd[0], cmd, env)  # the server takes this process's PID (stop it by PID)


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (its default prints the usage block first)."""

    def error(self, message: str):
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def _check_root(root: Path) -> None:
    if not (root / "params.yaml").is_file() or not (root / "dvc.yaml").is_file():
        raise ConfigError(f"--root {root}: not a reconbench checkout (needs params.yaml and dvc.yaml)")


def main(argv: list[str] | None = None) -> int:
    p = _Parser(prog="reconbench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", default=str(REPO_ROOT), help="repository root (default: this checkout)")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the pipeline")
    r.add_argument("--profile", choices=None, help="switch params.yaml to this profile first")
    r.add_argument("--flow", action="store_true", help="run through the Prefect flow instead of plain dvc repro")
    r.add_argument("--force", action="store_true", help="dvc repro --force")
    r.add_argument("--jobs", "-j", type=int, default=None,
                   help="family chains run at once, each in its own worktree (default: the cores, capped by "
                        "memory; 1: one dvc repro, one stage at a time)")
    r.add_argument("targets", nargs="*", help="only these stages and what they need (default: all)")
    r.set_defaults(fn=cmd_run)
    s = sub.add_parser("serve", help="serve the Prefect flow on a schedule (needs a running Prefect server)")
    when = s.add_mutually_exclusive_group()
    when.add_argument("--cron", default=None, help="cron schedule (default: flow.cron in params.yaml)")
    when.add_argument("--interval", type=float, default=None, help="run every INTERVAL seconds instead of cron")
    s.set_defaults(fn=cmd_serve)
    st = sub.add_parser("stages", help="list DVC stages in graph order")
    st.set_defaults(fn=cmd_stages)
    i = sub.add_parser("ingest", help="add a folder as a source and score its poses")
    i.add_argument("path")
    i.add_argument("--name", help="source name (default: from the folder name)")
    i.add_argument("--kind", help="source kind (default: detected)")
    i.add_argument("--no-run", action="store_true", help="only add the source to params.yaml")
    i.set_defaults(fn=cmd_ingest)
    u = sub.add_parser("ui", help="how to open the MLflow and Prefect UIs")
    u.set_defaults(fn=cmd_ui)
    rm = sub.add_parser("remote", help="the DVC remote that carries the stages' outputs")
    rm_sub = rm.add_subparsers(dest="remote_cmd", required=True)
    ra = rm_sub.add_parser("add", help="set the default DVC remote (dvc remote add -d)")
    ra.add_argument("url", help="a directory, ssh://host/path or s3://bucket/prefix (needs dvc-s3)")
    ra.add_argument("--name", default="storage", help="remote name (default: storage)")
    ra.add_argument("--local", action="store_true", help="write .dvc/config.local (this machine only)")
    ra.set_defaults(fn=cmd_remote)
    pl = sub.add_parser("pull", help="fetch the outputs of the committed dvc.lock from the DVC remote")
    pl.add_argument("targets", nargs="*", help="only these stages or outputs (default: all)")
    pl.add_argument("--timeout", type=float, default=1800.0,
                    help="stop and fail after S seconds (default: 1800)")
    pl.set_defaults(fn=cmd_pull)
    dp = sub.add_parser("deploy", help="register the pipeline on a Prefect work pool (needs a Prefect server)")
    dp.add_argument("--pool", required=True, help="work pool name (created when missing)")
    dp.add_argument("--type", default="process", help="work pool type when created (default: process)")
    dp.add_argument("--publish", default=None, metavar="BRANCH",
                    help="the pipeline commits dvc.lock and metrics to this branch of origin when done")
    dp.add_argument("--run", action="store_true", help="then run the pipeline deployment and wait for it")
    dp.add_argument("--timeout", type=float, default=None, help="with --run: stop waiting after S seconds")
    dp.set_defaults(fn=cmd_deploy)
    wk = sub.add_parser("worker", help="start a Prefect process worker for this clone (needs a Prefect server)")
    wk.add_argument("--pool", required=True)
    wk.add_argument("--queue", action="append", help="work queue(s) to take runs from (default: all)")
    wk.add_argument("--name", default=None, help="worker name (shown on its flow runs)")
    wk.add_argument("--limit", type=int, default=None, help="at most this many flow runs at once")
    wk.set_defaults(fn=cmd_worker)
    ts = sub.add_parser("tracking-server", help="start an MLflow tracking server")
    ts.add_argument("--db", required=True, help="backend store URI, e.g. sqlite:////srv/mlflow/mlflow.db")
    ts.add_argument("--artifacts", required=True, help="artifact store: a directory or s3://bucket/prefix")
    ts.add_argument("--host", default="127.0.0.1")
    ts.add_argument("--port", type=int, default=5000)
    ts.set_defaults(fn=cmd_tracking_server)
    ex = sub.add_parser("export", help="write a scene as a COLMAP model, nerfstudio transforms.json, PLY files "
                        "or its 3D Gaussians (splat: gaussians.ply, 3DGS layout)")
    ex.add_argument("scene")
    ex.add_argument("--format", required=True, choices=["colmap", "nerfstudio", "ply", "splat"])
    ex.add_argument("dir")
    ex.set_defaults(fn=cmd_export)
    args = p.parse_args(argv)
    from reconbench.atomic import disk_full, private_tmp

    try:
        if args.cmd not in ("ui", "tracking-server"):
            _check_root(Path(args.root))
        if args.cmd in ("ui", "tracking-server", "worker"):  # these exec a server in this process
            return args.fn(args)
        # this command's own temp folder (readers' checks, pycolmap logs, torch caches of the stages it runs);
        # removed at the end, and those of earlier commands that were killed are removed first
        with private_tmp(f"cmd-{args.cmd}"):
            return args.fn(args)
    except Exception as e:
        full = disk_full(e)
        if full is not None and not os.environ.get("RECONBENCH_DEBUG"):
            print(f"error: {full}", file=sys.stderr)
            return 2
        from reconbench.pipeline import is_user_error

        if not is_user_error(e) or os.environ.get("RECONBENCH_DEBUG"):
            raise
        msg = " ".join(str(e).split())  # one line, whatever the message held
        print(f"error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
