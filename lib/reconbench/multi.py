"""More than one machine: what a worker clone does around one DVC stage, and how the pipeline splits.

Each engine keeps its own job (docs/design.md, "More than one machine"):

- DVC carries data: a default remote (`reconbench remote add URL`) holds every stage's cached outputs; a
  worker `dvc pull`s the outputs its stage depends on, runs `dvc repro -s --single-item <stage>` and
  `dvc push`es the stage's outputs. DVC alone decides whether the stage is stale.
- Prefect schedules: the pool pipeline flow (flows.py) runs the stages before the family chains, then one
  deployment run per family chain (dataset -> train -> evaluate), which may land on different workers, then
  the stages after them.
- MLflow carries runs: every worker's stages log to the server `MLFLOW_TRACKING_URI` names.

What DVC does not carry between clones is `dvc.lock` and the uncached outputs (the metrics files,
`cache: false`, which live in git). A stage run on a worker therefore returns a *result*: its `dvc.lock`
entry and the text of its uncached outputs. The flows pass the results of the upstream stages to the next
stage, whose worker writes them into its clone before pulling, so `dvc pull` fetches exactly the upstream
outputs that were just pushed. The pipeline flow merges them all and, when asked, commits `dvc.lock` and the
metrics files to a git branch, so a fresh clone of that branch `reconbench pull`s everything and `dvc status`
is clean.

A worker clone belongs to its worker: before each stage it is checked out at the flow's commit, and the
stages of one clone run one at a time (`clone_lock`; DVC holds a repo lock, and two flow runs on one worker
must not interleave their checkouts).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import yaml

from reconbench.config import ConfigError, load_yaml_text
from reconbench.procs import dvc_bin

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,62}$")   # remote, pool, queue and deployment names


class MultiError(ConfigError):
    """A multi-machine operation cannot go on (bad name, no remote, a dirty worker clone); names the fix."""


def check_name(value: str, what: str) -> str:
    """`value` if it is a plain name (letters, digits, `_`, `-`; starts alphanumeric; <= 63 chars)."""
    if not isinstance(value, str) or not NAME.match(value):
        raise MultiError(f"{what} {value!r} is not a valid name; use letters, digits, '_' and '-' "
                         f"(starting with a letter or digit, at most 63 characters)")
    return value


# ---------------------------------------------------------------------------------------------------------
# The pipeline's split into stages before, family chains, stages after (pure)

@dataclass
class Plan:
    """pre: stages the family chains depend on (ingest, poses); chains: family -> its stages in graph order
    (dataset@f, train@f, evaluate@f); post: every other stage (report), run after the chains."""

    pre: list[str] = field(default_factory=list)
    chains: dict[str, list[str]] = field(default_factory=dict)
    post: list[str] = field(default_factory=list)


def split_plan(order: list[str], ancestors: dict[str, set[str]]) -> Plan:
    """Split stages in graph order into a Plan.

    order: stage names, each after its dependencies (flows.stage_order). ancestors: stage -> every stage it
    depends on, directly or not. A stage named `<step>@<item>` (a dvc.yaml `foreach` item) belongs to the
    chain of `<item>`, unless it depends on a stage of another chain (`reconstruct@<scene>` reads the
    trained MVS models): such a stage is `post`, run after the chains. A stage without `@` is `pre` when
    some chain stage depends on it, else `post`. A `post` stage that a chain depends on cannot exist (it
    would be `pre`); a `pre` stage that depends on a chain stage would need the chains first, and raises
    MultiError.
    """
    plan = Plan()

    def item(s: str) -> str:
        return s.rsplit("@", 1)[1]

    def crosses(s: str) -> bool:
        return any("@" in a and item(a) != item(s) for a in ancestors.get(s, set()))

    chain_stages = [s for s in order if "@" in s and not crosses(s)]
    needed = set().union(*(ancestors.get(s, set()) for s in chain_stages)) if chain_stages else set()
    for s in order:
        if "@" in s and crosses(s):
            plan.post.append(s)
        elif "@" in s:
            plan.chains.setdefault(item(s), []).append(s)
        elif s in needed:
            bad = sorted(a for a in ancestors.get(s, set()) if "@" in a)
            if bad:
                raise MultiError(f"stage {s!r} is needed by the family chains but depends on {bad}; dvc.yaml "
                                 f"cannot be split into stages before, family chains and stages after")
            plan.pre.append(s)
        else:
            plan.post.append(s)
    return plan


# ---------------------------------------------------------------------------------------------------------
# Deployments (pure)

CHAIN_FLOW = "reconbench-family-chain"
POOL_FLOW = "reconbench-pool-pipeline"


@dataclass
class DeploymentSpec:
    flow: str               # the flow's name (POOL_FLOW or CHAIN_FLOW)
    name: str               # the deployment's name
    queue: str              # the work queue of the pool that runs it
    parameters: dict

    @property
    def full_name(self) -> str:
        return f"{self.flow}/{self.name}"


def chain_deployment_name(family: str) -> str:
    return f"chain-{family}"


def deployment_specs(plan: Plan, queues: dict[str, str], pipeline_queue: str, deployment: str,
                     parameters: dict) -> list[DeploymentSpec]:
    """The pool pipeline deployment and one deployment per family chain.

    queues: family -> work queue (flow.queues in params.yaml; e.g. {"mvs": "gpu"} puts the mvs chain on the
    workers started with `--work-queue gpu`); a family not listed goes to `pipeline_queue`. parameters: the
    pipeline deployment's default parameters (commit, publish). Raises MultiError for a queue of a family
    the pipeline has no chain for, or an invalid name.
    """
    unknown = sorted(set(queues) - set(plan.chains))
    if unknown:
        raise MultiError(f"params.yaml flow.queues: no family chain {unknown} in dvc.yaml; chains: "
                         f"{sorted(plan.chains)}")
    check_name(pipeline_queue, "params.yaml flow.pipeline_queue")
    check_name(deployment, "deployment name")
    specs = [DeploymentSpec(POOL_FLOW, deployment, pipeline_queue, dict(parameters))]
    for fam, stages in plan.chains.items():
        queue = check_name(queues.get(fam, pipeline_queue), f"params.yaml flow.queues.{fam}")
        specs.append(DeploymentSpec(CHAIN_FLOW, chain_deployment_name(check_name(fam, "family")), queue,
                                    {"family": fam, "stages": list(stages)}))
    return specs


# ---------------------------------------------------------------------------------------------------------
# What to pull before a stage (pure)

@dataclass
class StageIO:
    """A stage's dependency paths and output paths (repo-relative, POSIX); `cached` the outs in the DVC cache
    (pushed to the remote), the rest (`cache: false`, e.g. metrics files) live in git."""

    deps: list[str]
    cached: list[str]
    uncached: list[str] = field(default_factory=list)


def _overlaps(a: str, b: str) -> bool:
    """True when path `a` equals `b` or one is inside the other (POSIX, repo-relative)."""
    a, b = a.rstrip("/"), b.rstrip("/")
    return a == b or a.startswith(b + "/") or b.startswith(a + "/")


def pull_targets(stage: str, io: dict[str, StageIO]) -> list[str]:
    """The cached outputs of other stages that `stage` depends on (what `dvc pull` must fetch before it
    runs): an output counts when a dep of `stage` is that output, inside it, or contains it. Sorted.

    >>> io = {"a": StageIO([], ["data/x"]), "b": StageIO(["data/x", "lib/m.py"], ["data/y"]),
    ...       "c": StageIO(["data/y/part"], ["out"])}
    >>> pull_targets("b", io), pull_targets("c", io)
    (['data/x'], ['data/y'])
    """
    if stage not in io:
        raise MultiError(f"unknown stage {stage!r}; dvc.yaml stages: {sorted(io)}")
    deps = io[stage].deps
    return sorted({out for name, other in io.items() if name != stage for out in other.cached
                   if any(_overlaps(d, out) for d in deps)})


def stage_io(root: Path) -> dict[str, StageIO]:
    """StageIO of every stage of the DVC pipeline at `root`, from DVC's own index."""
    from dvc.repo import Repo

    def rel(p) -> str:
        return Path(os.path.relpath(p.fs_path, root)).as_posix()

    out = {}
    with Repo(str(root)) as repo:
        for st in repo.index.stages:
            if st.is_data_source or not getattr(st, "name", None):
                continue
            out[st.name] = StageIO([rel(d) for d in st.deps], [rel(o) for o in st.outs if o.use_cache],
                                   [rel(o) for o in st.outs if not o.use_cache])
    return out


# ---------------------------------------------------------------------------------------------------------
# Results: dvc.lock entries and uncached outputs passed between clones

def empty_result() -> dict:
    return {"lock": {}, "files": {}}


def merge_results(*results: dict) -> dict:
    """Later results win per stage and per file: {"lock": {stage: entry}, "files": {path: text}}."""
    out = empty_result()
    for r in results:
        out["lock"].update((r or {}).get("lock", {}))
        out["files"].update((r or {}).get("files", {}))
    return out


def _safe_rel(root: Path, rel: str) -> Path:
    p = (root / rel).resolve()
    if not p.is_relative_to(root.resolve()) or Path(rel).is_absolute():
        raise MultiError(f"result file {rel!r} is outside the clone {root}; refusing to write it")
    return p


def apply_result(root: Path, result: dict) -> None:
    """Write a result's dvc.lock entries into `root`/dvc.lock and its files into the clone (atomically)."""
    from reconbench.atomic import atomic_path

    if not result or not (result.get("lock") or result.get("files")):
        return
    lock_path = root / "dvc.lock"
    lock = (load_yaml_text(lock_path.read_text()) if lock_path.is_file() else None) or {"schema": "2.0"}
    lock.setdefault("stages", {}).update(result.get("lock", {}))
    with atomic_path(lock_path) as tmp:
        tmp.write_text(yaml.safe_dump(lock, sort_keys=False))
    for rel, text in result.get("files", {}).items():
        with atomic_path(_safe_rel(root, rel)) as tmp:
            tmp.write_text(text)


def prune_lock(root: Path, keep: set[str]) -> list[str]:
    """Drop the dvc.lock entries of stages that dvc.yaml no longer has; returns the dropped names."""
    from reconbench.atomic import atomic_path

    path = root / "dvc.lock"
    lock = load_yaml_text(path.read_text()) or {}
    gone = sorted(set(lock.get("stages") or {}) - keep)
    if gone:
        lock["stages"] = {k: v for k, v in lock["stages"].items() if k in keep}
        with atomic_path(path) as tmp:
            tmp.write_text(yaml.safe_dump(lock, sort_keys=False))
    return gone


def stage_result(root: Path, stage: str, io: StageIO) -> dict:
    """The result of `stage` as the clone at `root` holds it after `dvc repro`: its dvc.lock entry and the
    text of its uncached outputs."""
    lock = load_yaml_text((root / "dvc.lock").read_text()) or {}
    entry = (lock.get("stages") or {}).get(stage)
    if entry is None:
        raise MultiError(f"{root / 'dvc.lock'} has no entry for stage {stage!r} after it ran")
    files = {rel: (root / rel).read_text() for rel in io.uncached if (root / rel).is_file()}
    return {"lock": {stage: entry}, "files": files}


# ---------------------------------------------------------------------------------------------------------
# The worker clone: lock, git checkout, DVC remote

@contextlib.contextmanager
def clone_lock(root: Path) -> Iterator[None]:
    """Hold an exclusive lock on the clone at `root` (one stage at a time per clone, across processes)."""
    path = root / ".dvc" / "tmp" / "reconbench-clone.lock"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def git(root: Path, *args: str, check: bool = True) -> str:
    proc = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=300)
    if check and proc.returncode != 0:
        raise MultiError(f"`git {' '.join(args)}` failed in {root}: {proc.stderr.strip() or proc.stdout.strip()}")
    return proc.stdout.rstrip()


def head_commit(root: Path) -> str:
    return git(root, "rev-parse", "HEAD")


def dirty_files(status_porcelain: str) -> list[str]:
    """Paths of the tracked files that `git status --porcelain --untracked-files=no` lists as changed."""
    return [line[3:].split(" -> ")[-1] for line in status_porcelain.splitlines() if len(line) > 3]


def checkout(root: Path, commit: str, generated: set[str]) -> None:
    """Check the clone at `root` out at `commit` (fetching from `origin` first when it lacks it).

    The files the pipeline itself rewrites (`generated`: dvc.lock and the uncached outputs) are reset; any
    other local edit raises MultiError, because a worker's clone is its own, not someone's working copy.
    """
    if not re.fullmatch(r"[0-9a-fA-F]{7,64}", commit or ""):
        raise MultiError(f"commit {commit!r} is not a git commit id; pass the full hash (git rev-parse HEAD)")
    edited = [f for f in dirty_files(git(root, "status", "--porcelain", "--untracked-files=no"))
              if f not in generated]
    if edited:
        raise MultiError(f"worker clone {root} has local edits to {edited[:5]}; a worker needs a clone of its "
                         f"own (commit or discard them)")
    have = subprocess.run(["git", "cat-file", "-e", f"{commit}^{{commit}}"], cwd=root, capture_output=True)
    if have.returncode != 0:
        if "origin" not in git(root, "remote").split():
            raise MultiError(f"commit {commit} is not in {root} and it has no `origin` remote to fetch it from")
        git(root, "fetch", "--quiet", "origin")
    git(root, "-c", "advice.detachedHead=false", "checkout", "--quiet", "--force", "--detach", commit)


def default_remote(root: Path) -> str | None:
    """The name of the clone's default DVC remote (`core.remote` in .dvc/config or config.local), or None."""
    from dvc.config import Config

    return Config(dvc_dir=str(root / ".dvc"))["core"].get("remote")


def run_dvc(root: Path, *args: str, echo=print, timeout_s: float | None = None) -> list[str]:
    """`dvc <args>` in `root`, its output passed to `echo` line by line (echo=None: kept quiet); MultiError
    on a non-zero exit or past `timeout_s` (the command is stopped). Returns the output's non-empty lines."""
    from reconbench.procs import TimedOut, run_group

    lines: list[str] = []

    def emit(line: str) -> None:
        if line.strip():
            lines.append(line)
            if echo is not None:
                echo(f"[dvc {args[0]}] {line.rstrip()}")

    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    try:
        rc = run_group([dvc_bin(), *args], cwd=root, env=env, on_line=emit, grace_s=10.0, timeout_s=timeout_s)
    except TimedOut as e:
        raise MultiError(f"`dvc {' '.join(args)}` in {root} did not finish in {e.timeout_s:g} s and was stopped "
                         f"({len(lines)} line(s) of output); check that the remote answers, or pass a longer "
                         f"--timeout") from None
    if rc != 0:
        tail = " | ".join(x.strip() for x in lines[-3:])
        err = MultiError(f"`dvc {' '.join(args)}` failed in {root} (exit {rc}): {tail}")
        err.lines, err.rc = lines, rc
        raise err
    return lines


# remote URL scheme -> the DVC plugin (pip package) it needs
PLUGINS = {"s3": "dvc-s3", "gs": "dvc-gs", "gcs": "dvc-gs", "azure": "dvc-azure", "ssh": "dvc-ssh",
           "gdrive": "dvc-gdrive", "oss": "dvc-oss", "hdfs": "dvc-hdfs", "webhdfs": "dvc-webhdfs",
           "http": "dvc-http", "https": "dvc-http", "webdav": "dvc-webdav", "webdavs": "dvc-webdav"}
CHECK_TIMEOUT_S = 5.0   # how long `remote add` / `pull` wait for a network remote to answer


def _looks_like_dvc_store(folder: Path) -> bool:
    """True for an empty folder or one laid out as a DVC cache/remote (files/md5/.. or 2-hex-digit folders)."""
    entries = [p for p in folder.iterdir() if not p.name.startswith(".")]
    return not entries or (folder / "files" / "md5").is_dir() or \
        all(p.is_dir() and re.fullmatch(r"[0-9a-f]{2}|files|runs|tmp", p.name) for p in entries)


def check_remote_url(url: str, for_pull: bool = False) -> str:
    """`url` as DVC should store it (a directory made absolute) once it is usable: a local folder (or file://)
    that exists, is a folder, is writable and is empty or a DVC store; http(s) or ssh that answers within
    CHECK_TIMEOUT_S; another scheme whose DVC plugin is installed. MultiError (one line, the fix) otherwise."""
    import importlib.util
    from urllib.parse import urlparse

    if not url or url.strip() != url or "\n" in url:
        raise MultiError(f"remote URL {url!r} is empty or has spaces around it; pass e.g. /srv/dvc-store, "
                         f"ssh://host/path or s3://bucket/prefix")
    scheme = url.split("://", 1)[0].lower() if "://" in url else None
    if scheme is None or scheme == "file":
        folder = Path(urlparse(url).path if scheme == "file" else url).expanduser()
        try:
            folder = folder.resolve()
            is_dir, exists = folder.is_dir(), folder.exists()
        except (RuntimeError, OSError) as e:
            raise MultiError(f"remote {url}: cannot be followed ({e}); pass a real folder") from None
        if not exists:
            raise MultiError(f"remote folder {folder} does not exist; create it first (mkdir -p {folder}) or pass "
                             f"an existing folder")
        if not is_dir:
            raise MultiError(f"remote {folder} is not a folder; pass a folder for DVC to store the outputs in")
        if not for_pull and not os.access(folder, os.W_OK | os.X_OK):
            raise MultiError(f"remote folder {folder} is not writable; pass a folder you can write to")
        if not _looks_like_dvc_store(folder):
            raise MultiError(f"remote folder {folder} holds other files and is not a DVC store; pass an empty "
                             f"folder or an existing DVC remote")
        return str(folder)
    if scheme not in PLUGINS:
        raise MultiError(f"remote URL {url!r}: unknown scheme {scheme}://; DVC remotes are a folder or "
                         f"{', '.join(sorted({f'{k}://' for k in PLUGINS}))}")
    plugin = PLUGINS[scheme]
    if importlib.util.find_spec(plugin.replace("-", "_")) is None:
        extra = f"'reconbench[{scheme}]' (or pip install {plugin})" if scheme in ("s3", "ssh") else plugin
        raise MultiError(f"a {scheme}:// remote needs the DVC plugin {plugin}, which is not installed: "
                         f"pip install {extra}")
    parsed = urlparse(url)
    if scheme in ("http", "https", "webdav", "webdavs"):
        import httpx

        probe = parsed._replace(scheme="https" if scheme.endswith("s") else "http").geturl()
        try:
            httpx.head(probe, timeout=CHECK_TIMEOUT_S, follow_redirects=True)
        except httpx.HTTPError as e:
            raise MultiError(f"remote {url} does not answer within {CHECK_TIMEOUT_S:g} s ({type(e).__name__}: "
                             f"{' '.join(str(e).split())[:120]}); check the URL and the network") from None
    elif scheme == "ssh":
        import socket

        try:
            socket.create_connection((parsed.hostname or "", parsed.port or 22), timeout=CHECK_TIMEOUT_S).close()
        except OSError as e:
            raise MultiError(f"remote {url}: no SSH server answers at {parsed.hostname}:{parsed.port or 22} "
                             f"within {CHECK_TIMEOUT_S:g} s ({e}); check the host name and the network") from None
    return url


def add_remote(root: Path, url: str, name: str = "storage", local: bool = False) -> None:
    """`dvc remote add -d -f [--local] NAME URL`: the default remote every stage pushes to and pulls from.

    The URL is checked first (`check_remote_url`: the folder exists and is writable, a network remote answers,
    the scheme's plugin is installed). A directory URL is made absolute (DVC would read a relative one from
    .dvc/). `local` writes .dvc/config.local (not committed: per-machine URLs or credentials) instead of
    .dvc/config."""
    check_name(name, "remote name")
    url = check_remote_url(url)
    run_dvc(root, "remote", "add", "-d", "-f", *(["--local"] if local else []), name, url)


def remote_url(root: Path, name: str) -> str | None:
    """The URL of DVC remote `name` of the clone at `root` (config.local wins), or None."""
    from dvc.config import Config

    return (Config(dvc_dir=str(root / ".dvc"))["remote"].get(name) or {}).get("url")


def pull(root: Path, targets: list[str] | tuple[str, ...] = (), timeout_s: float | None = 1800.0, echo=print) -> None:
    """`dvc pull [targets]` from the default remote, checked first (`check_remote_url`) and stopped past
    `timeout_s`; prints one summary line. MultiError (one line: how many files failed, the remote) otherwise."""
    name = default_remote(root)
    url = remote_url(root, name) if name else None
    if url is not None:  # a relative folder in .dvc/config is relative to .dvc/
        local = "://" not in url and not Path(url).expanduser().is_absolute()
        check_remote_url(str((root / ".dvc" / url).resolve()) if local else url, for_pull=True)
    echo(f"[reconbench] dvc pull from remote {name!r} ({url}) ...")
    try:
        lines = run_dvc(root, "pull", *targets, echo=None, timeout_s=timeout_s)
    except MultiError as e:
        lines = getattr(e, "lines", None)
        if lines is None:   # stopped by the timeout
            raise MultiError(f"pull from remote {name!r} ({url}) failed: {e}") from None
        missing = sum(1 for ln in lines if re.match(r"\s*(md5|name): ", ln))
        error = next((ln.strip() for ln in lines if ln.lstrip().startswith("ERROR")), lines[-1].strip() if lines
                     else "no output")
        raise MultiError(f"pull from remote {name!r} ({url}) failed (dvc exit {e.rc})"
                         + (f": {missing} file(s) are missing on the remote (push them from the clone that has "
                            f"them: dvc push)" if missing else "")
                         + f"; dvc says: {error[:300]}") from None
    done = [ln.strip() for ln in lines if re.search(r"\d+ files? (fetched|added|modified|deleted)|up to date", ln)]
    echo(f"[reconbench] pulled from {name!r}: {'; '.join(done) if done else (lines[-1].strip() if lines else 'done')}")
