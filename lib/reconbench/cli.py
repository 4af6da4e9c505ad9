"""`reconbench` console script: the pipeline's operations in one place.

    reconbench run [--profile tiny|default|large] [--flow]   run the pipeline (dvc repro, or the Prefect flow)
    reconbench serve [--cron "0 3 * * *"]                    serve the Prefect flow on a cron schedule
    reconbench ingest PATH [--name N] [--kind K]             add a folder as a source, then pose + score it
    reconbench stages                                        list the DVC stages in graph order
    reconbench ui                                            how to open the MLflow and Prefect UIs
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
import uuid
from pathlib import Path

from reconbench.config import REPO_ROOT, ConfigError, load_raw


def _env(root: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("RECONBENCH_PIPELINE_ID", f"run-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:6]}")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    return env


def set_profile(params_path: Path, profile: str) -> None:
    """Rewrite the top-level `profile:` line of params.yaml (comments kept)."""
    text = params_path.read_text()
    profiles = load_raw(params_path).get("profiles", {}) or {}
    if profile not in profiles:
        raise ConfigError(f"profile {profile!r} is not defined in {params_path}; valid: {sorted(profiles)}")
    new, n = re.subn(r"(?m)^profile:\s*\S+", f"profile: {profile}", text, count=1)
    if n == 0:
        new = f"profile: {profile}\n" + text
    if new != text:
        params_path.write_text(new)
        print(f"[reconbench] params.yaml: profile set to {profile!r}")


def cmd_run(args: argparse.Namespace) -> int:
    root = Path(args.root)
    if args.profile:
        set_profile(root / "params.yaml", args.profile)
    env = _env(root)
    t0 = time.perf_counter()
    if args.flow:
        os.environ.update(env)
        from reconbench.flows import get_flow

        get_flow()(root=str(root))
        rc = 0
    else:
        cmd = [str(Path(sys.executable).with_name("dvc")), "repro"] + (["--force"] if args.force else [])
        from reconbench.procs import run_group

        rc = run_group(cmd, cwd=root, env=env)  # own process group; SIGTERM/SIGINT reach dvc and its stage
    dt = time.perf_counter() - t0
    print(f"[reconbench] pipeline {'finished' if rc == 0 else 'FAILED'} in {dt / 60:.1f} min "
          f"(pipeline_id {env['RECONBENCH_PIPELINE_ID']})")
    if rc == 0:
        print(f"[reconbench] report: {root / 'reports' / 'index.html'}  (Markdown: {root / 'reports' / 'report.md'})")
        print("[reconbench] MLflow UI: mlflow ui --backend-store-uri sqlite:///mlflow.db")
    return rc


def cmd_serve(args: argparse.Namespace) -> int:
    from reconbench.flows import serve

    serve(Path(args.root), cron=args.cron)
    return 0


def cmd_stages(args: argparse.Namespace) -> int:
    from reconbench.flows import stage_order

    print("\n".join(stage_order(Path(args.root))))
    return 0


def add_source(params_path: Path, name: str, kind: str, path: str) -> None:
    """Append a source to `ingest.sources` in params.yaml, keeping comments (ruamel round trip)."""
    from ruamel.yaml import YAML

    yaml = YAML()
    yaml.preserve_quotes = True
    data = yaml.load(params_path.read_text())
    sources = data["ingest"]["sources"]
    if any(s["name"] == name for s in sources):
        raise ConfigError(f"a source named {name!r} is already in {params_path}; pass --name to choose another")
    sources.append({"name": name, "kind": kind, "path": path})
    with open(params_path, "w") as f:
        yaml.dump(data, f)


def cmd_ingest(args: argparse.Namespace) -> int:
    from reconbench.ingest import detect_format

    root = Path(args.root)
    folder = Path(args.path).resolve()
    if not folder.exists():
        print(f"error: {folder} does not exist", file=sys.stderr)
        return 2
    kind = args.kind or detect_format(folder)
    name = args.name or re.sub(r"[^A-Za-z0-9_.-]+", "_", folder.name)
    try:
        rel = os.path.relpath(folder, root)
    except ValueError:
        rel = str(folder)
    add_source(root / "params.yaml", name, kind, rel)
    print(f"[reconbench] added source {name!r} (kind {kind}) -> params.yaml ingest.sources")
    if args.no_run:
        return 0
    from reconbench.procs import run_group

    rc = run_group([str(Path(sys.executable).with_name("dvc")), "repro", "poses"], cwd=root, env=_env(root))
    if rc != 0:
        return rc
    metrics = json.loads((root / "reports" / "metrics" / "poses.json").read_text())["scenes"]
    for scene, m in metrics.items():
        if scene == name or scene.startswith(name):
            print(f"[reconbench] {scene}: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                         for k, v in m.items()))
    return 0


def cmd_ui(args: argparse.Namespace) -> int:
    print("MLflow:  .venv/bin/mlflow ui --backend-store-uri sqlite:///mlflow.db   (http://127.0.0.1:5000)")
    print("Prefect: .venv/bin/prefect server start   (http://127.0.0.1:4200), then `reconbench serve` in another shell")
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="reconbench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", default=str(REPO_ROOT), help="repository root (default: this checkout)")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the pipeline")
    r.add_argument("--profile", choices=None, help="switch params.yaml to this profile first")
    r.add_argument("--flow", action="store_true", help="run through the Prefect flow instead of plain dvc repro")
    r.add_argument("--force", action="store_true", help="dvc repro --force")
    r.set_defaults(fn=cmd_run)
    s = sub.add_parser("serve", help="serve the Prefect flow on a cron schedule")
    s.add_argument("--cron", default=None)
    s.set_defaults(fn=cmd_serve)
    st = sub.add_parser("stages", help="list DVC stages in graph order")
    st.set_defaults(fn=cmd_stages)
    i = sub.add_parser("ingest", help="add a folder as a source and score its poses")
    i.add_argument("path")
    i.add_argument("--name")
    i.add_argument("--kind", help="source kind (default: detected)")
    i.add_argument("--no-run", action="store_true", help="only add the source to params.yaml")
    i.set_defaults(fn=cmd_ingest)
    u = sub.add_parser("ui", help="how to open the MLflow and Prefect UIs")
    u.set_defaults(fn=cmd_ui)
    args = p.parse_args(argv)
    try:
        return args.fn(args)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
