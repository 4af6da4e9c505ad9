"""`reconbench run --jobs N`: the independent family chains side by side on one machine, through DVC.

1. `dvc repro` of the stages before the chains (ingest, poses) in the main checkout.
2. `dvc status` of the chain stages there: only the family chains with a stale stage go on (none or one:
   a plain `dvc repro` does the rest, as `--jobs 1` would).
3. Each chain (dataset@f -> train@f -> evaluate@f) is `dvc repro -s <stage>` per stage in its own git worktree
   (`.dvc/tmp/jobs/<family>`, which DVC and git ignore), at most N at a time, the longest first
   (`CHAIN_MINUTES`: mvs, volumetric, mono_depth, splat in the default profile). A worktree holds the main
   checkout's working tree as it is now (HEAD plus its uncommitted and untracked files, so DVC hashes the same
   code a serial run would), hard links to the main checkout's outputs it reads and the chain's own last
   outputs (persisted outputs and checkpoints resume as in a serial run), and shares the main checkout's DVC
   cache (`.dvc/config.local` `cache.dir`). Its stages log to the main checkout's MLflow store, under this
   run's pipeline id, each run pinned to its share of the cores (OMP_NUM_THREADS / MKL_NUM_THREADS: a
   family's `train.threads: 0` leaves torch at that count; an explicit count wins).
4. A chain that finished is merged into the main checkout right away (one at a time): its stages' outputs are
   moved in (a folder swap with the `.old.` convention of `reconbench.atomic`, which a stage's start-up sweep
   undoes after a crash between the two renames), then its metrics files (temp + rename), then, last, its
   `dvc.lock` entries (the whole dvc.lock written to a temp file and renamed: `multi.apply_result`). The lock
   is the commit point: a kill at any moment leaves the previous dvc.lock or the new one, never a mix, and DVC
   sees any output that changed without its entry as stale.
5. Then a plain `dvc repro` (or of the targets) in the main checkout runs the stages after the chains (report)
   and re-checks every stage, so whatever was not merged runs there; afterwards a plain `dvc repro` is a no-op.

A worktree left behind by a killed run is removed and made afresh by the next run (once its `dvc repro` has
stopped); the worktrees of chains that finished are removed, those of failed chains kept for their logs until
the next run. The run lock of `reconbench run` covers all of it.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from reconbench.budget import SHARE_MINUTES
from reconbench.config import ConfigError, load_yaml_text
from reconbench.procs import dvc_bin

# Each chain's planned minutes with `--jobs 2` in the default profile (one thread each), else its share of the
# budget: the longest chains start first, so that the workers finish close together; families not listed come
# last. Measured at commit 1cec0a4 (docs/results/pipeline.md): mvs 24.7, volumetric 27.7, mono_depth 10.7,
# splat 9.4; the order mvs, volumetric, mono_depth, splat put both workers within 2 minutes of each other.
MEASURED_MINUTES = {"mvs": 24.0, "volumetric": 22.0, "mono_depth": 12.0, "splat": 10.0}
CHAIN_MINUTES = {f: MEASURED_MINUTES.get(f, SHARE_MINUTES[f]) for f in ("mvs", "volumetric", "splat", "mono_depth")}
CHAIN_MEM_BYTES = 3 * 2**30      # what one chain may take at once (default profile); caps the default --jobs
JOBS_DIR = Path(".dvc") / "tmp" / "jobs"
LOCK_WAIT_S = 60.0               # how long a left-behind worktree's dvc repro may take to stop


class JobsError(ConfigError):
    """`--jobs` cannot run as asked (bad count, a worktree still in use); one line naming the fix."""


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def default_jobs() -> int:
    """The machine's cores, capped by the memory available (CHAIN_MEM_BYTES per chain); at least 1."""
    n = cores()
    try:
        import psutil

        n = min(n, max(1, int(psutil.virtual_memory().available // CHAIN_MEM_BYTES)))
    except Exception:  # noqa: BLE001 (psutil missing or unreadable /proc: the cores alone)
        pass
    return max(1, n)


def check_jobs(jobs: int) -> int:
    if not isinstance(jobs, int) or jobs < 1:
        raise JobsError(f"--jobs {jobs}: the number of family chains run at once must be 1 or more "
                        f"(--jobs 1 runs one stage at a time; default: the cores, {default_jobs()} here)")
    return jobs


def chain_order(families) -> list[str]:
    """Longest chain first (CHAIN_MINUTES), then by name."""
    return sorted(families, key=lambda f: (-CHAIN_MINUTES.get(f, 0), f))


# ---------------------------------------------------------------------------------------------------------
# The plan: stages before, chains, after; restricted to what the targets need

@dataclass
class JobPlan:
    pre: list[str] = field(default_factory=list)
    chains: dict[str, list[str]] = field(default_factory=dict)
    post: list[str] = field(default_factory=list)


def restrict(plan, ancestors: dict[str, set[str]], targets: list[str]) -> JobPlan:
    """`plan` (multi.Plan) cut to the stages `targets` need (themselves and their ancestors); all of it when
    `targets` is empty. JobsError for an unknown target."""
    every = set(plan.pre) | {s for ss in plan.chains.values() for s in ss} | set(plan.post)
    if not targets:
        need = every
    else:
        unknown = [t for t in targets if t not in every]
        if unknown:
            raise JobsError(f"unknown stage(s) {unknown}; with --jobs, targets are stage names: "
                            f"{sorted(every)}")
        need = set(targets).union(*(ancestors.get(t, set()) for t in targets))
    chains = {f: [s for s in ss if s in need] for f, ss in plan.chains.items()}
    return JobPlan([s for s in plan.pre if s in need], {f: ss for f, ss in chains.items() if ss},
                   [s for s in plan.post if s in need])


def pipeline_graph(root: Path):
    """(multi.Plan, stage -> its ancestors, stage -> multi.StageIO, the DVC cache folder) of the DVC pipeline at
    `root`, from DVC's own graph (one parse of dvc.yaml)."""
    from dvc.repo import Repo

    from reconbench.flows import stage_graph
    from reconbench.multi import StageIO, split_plan

    def rel(p) -> str:
        return Path(os.path.relpath(p.fs_path, root)).as_posix()

    with Repo(str(root)) as repo:
        stages, names, order, ancestors = stage_graph(repo, root)
        io = {names[s]: StageIO([rel(d) for d in s.deps], [rel(o) for o in s.outs if o.use_cache],
                                [rel(o) for o in s.outs if not o.use_cache]) for s in stages}
        cache = str(Path(repo.cache.local_cache_dir).resolve())
    return split_plan(order, ancestors), ancestors, io, cache


# ---------------------------------------------------------------------------------------------------------
# Worktrees

def git(root: Path, *args: str) -> str:
    proc = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0:
        raise JobsError(f"`git {' '.join(args)}` failed in {root}: {(proc.stderr or proc.stdout).strip()}")
    return proc.stdout


def working_files(root: Path) -> list[str]:
    """The files of the working tree as git sees them: tracked (even if deleted now) and untracked, not
    ignored."""
    out = git(root, "ls-files", "-z", "--cached", "--others", "--exclude-standard")
    return sorted({p for p in out.split("\0") if p})


def _same(a: Path, b: Path) -> bool:
    try:
        if a.is_symlink() or b.is_symlink():
            return a.is_symlink() and b.is_symlink() and os.readlink(a) == os.readlink(b)
        return a.stat().st_size == b.stat().st_size and a.read_bytes() == b.read_bytes()
    except OSError:
        return False


def sync_tree(root: Path, wt: Path, files: list[str]) -> int:
    """Make the worktree's files those of `root`'s working tree (`files`: working_files(root)); returns how
    many it changed."""
    changed = 0
    keep = set(files)
    for rel in git(wt, "ls-files", "-z").split("\0"):
        if rel and rel not in keep and (wt / rel).exists():
            (wt / rel).unlink()
            changed += 1
    for rel in files:
        src, dst = root / rel, wt / rel
        if not src.exists() and not src.is_symlink():
            if dst.exists() or dst.is_symlink():
                dst.unlink()
                changed += 1
            continue
        if src.is_dir() and not src.is_symlink():   # a nested repo listed as one entry: not ours to copy
            continue
        if dst.exists() or dst.is_symlink():
            if _same(src, dst):
                continue
            dst.unlink()
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        else:
            shutil.copy2(src, dst)
        changed += 1
    return changed


def _link_or_copy(src: str, dst: str) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def link_tree(src: Path, dst: Path) -> None:
    """`dst` as hard links to `src` (a file or a folder; copies where links cannot be made)."""
    if dst.exists() or dst.is_symlink():
        shutil.rmtree(dst) if dst.is_dir() and not dst.is_symlink() else dst.unlink()
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir() and not src.is_symlink():
        shutil.copytree(src, dst, symlinks=True, copy_function=_link_or_copy)
    else:
        _link_or_copy(str(src), str(dst))


def remove_worktree(root: Path, wt: Path, echo=print) -> None:
    """Remove a worktree (left by a killed run, or done), once no `dvc repro` runs in it."""
    from reconbench.procs import dvc_lock_held

    if not wt.exists():
        return
    deadline = time.monotonic() + LOCK_WAIT_S
    while dvc_lock_held(wt):
        if time.monotonic() > deadline:
            raise JobsError(f"{wt}: a `dvc repro` of an earlier run still holds its lock after {LOCK_WAIT_S:.0f} s; "
                            f"stop it (its pid is in `fuser {wt / '.dvc' / 'tmp' / 'lock'}`) and retry")
        time.sleep(1.0)
    shutil.rmtree(wt, ignore_errors=True)
    subprocess.run(["git", "worktree", "prune"], cwd=root, capture_output=True, timeout=60)


def clean_jobs_dir(root: Path, echo=print) -> list[str]:
    """Remove every worktree a killed or failed run left in .dvc/tmp/jobs; returns their names."""
    base = root / JOBS_DIR
    left = sorted(p for p in base.iterdir() if p.is_dir() and not p.is_symlink()) if base.is_dir() else []
    for wt in left:
        echo(f"[reconbench] removing the worktree {wt} left by an earlier run")
        remove_worktree(root, wt, echo)
    return [p.name for p in left]


# ---------------------------------------------------------------------------------------------------------
# The run

@dataclass
class Chain:
    family: str
    stages: list[str]
    wt: Path
    threads: int
    ok: bool = False
    error: str = ""
    seconds: float = 0.0
    merged: list[str] = field(default_factory=list)


def stale_stages(root: Path, stages: list[str], env: dict[str, str]) -> set[str]:
    """The stages among `stages` that `dvc status` in `root` lists as changed."""
    proc = subprocess.run([dvc_bin(), "status", "--json", *stages], cwd=root, env=env, capture_output=True,
                          text=True)
    if proc.returncode != 0:
        raise JobsError(f"`dvc status` failed in {root}: {(proc.stderr or proc.stdout).strip()[-500:]}")
    text = proc.stdout.strip()
    data = json.loads(text[text.index("{"):]) if "{" in text else {}
    return {s for s in data if s in stages}


def ensure_experiment(root: Path, env: dict[str, str]) -> None:
    """Create the MLflow experiment the way the main checkout's stages would (artifacts in its mlartifacts),
    so that a worktree's stage never creates it with artifacts inside the worktree."""
    if env.get("RECONBENCH_TRACKING", "1") == "0":
        return
    code = ("import sys; from pathlib import Path; import mlflow\n"
            "from reconbench.tracking import EXPERIMENT, tracking_uri\n"
            "import os\nroot = Path(sys.argv[1])\nmlflow.set_tracking_uri(tracking_uri(root))\n"
            "if mlflow.get_experiment_by_name(EXPERIMENT) is None:\n"
            "    art = (root / 'mlartifacts').as_uri() if 'MLFLOW_TRACKING_URI' not in os.environ else None\n"
            "    mlflow.create_experiment(EXPERIMENT, artifact_location=art)\n")
    subprocess.run([sys.executable, "-c", code, str(root)], cwd=root, env=env, capture_output=True, timeout=300)


def chain_env(root: Path, wt: Path, env: dict[str, str], threads: int) -> dict[str, str]:
    from reconbench.tracking import tracking_uri

    out = dict(env)
    out["RECONBENCH_ROOT"] = str(wt)
    out["RECONBENCH_PYTHON"] = sys.executable
    out["PYTHONPATH"] = os.pathsep.join([str(wt / "lib")] + [p for p in [env.get("PYTHONPATH")] if p])
    out["MLFLOW_TRACKING_URI"] = env.get("MLFLOW_TRACKING_URI") or tracking_uri(root)
    out.setdefault("RECONBENCH_PRETRAINED_DIR", str(root / ".cache" / "pretrained"))
    for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        out[k] = str(threads)
    return out


def prepare(root: Path, chain: Chain, files: list[str], io, cache: str, git_lock: threading.Lock,
            echo=print) -> None:
    from dvc.config import Config

    from reconbench.multi import pull_targets

    wt = chain.wt
    with git_lock:
        remove_worktree(root, wt, echo)
        git(root, "worktree", "add", "--quiet", "--detach", "--force", str(wt), "HEAD")
    sync_tree(root, wt, files)
    local = root / ".dvc" / "config.local"
    if local.is_file():
        shutil.copy2(local, wt / ".dvc" / "config.local")
    with Config(dvc_dir=str(wt / ".dvc")).edit("local") as conf:
        conf["cache"]["dir"] = cache
    # the outputs the chain reads (ingest, poses) and its own last outputs, as the main checkout holds them
    reads = {p for s in chain.stages for p in pull_targets(s, io)}
    own = {p for s in chain.stages for p in io[s].cached}
    for rel in sorted(reads | own):
        if (root / rel).exists():
            link_tree(root / rel, wt / rel)


def run_chain(root: Path, chain: Chain, env: dict[str, str], force: bool, echo=print) -> None:
    from reconbench.procs import run_group

    t0 = time.perf_counter()
    cenv = chain_env(root, chain.wt, env, chain.threads)
    log_path = chain.wt.parent / f"{chain.family}.log"
    with open(log_path, "a") as log:
        def emit(line: str) -> None:
            log.write(line + "\n")
            log.flush()
            if line.strip():
                echo(f"[{chain.family}] {line.rstrip()}")

        # one `dvc repro -s` of the chain's stages: DVC runs single items in the order given (graph order) and
        # stops at the first that fails; -s: the stages before the chain are the main checkout's, not re-checked
        cmd = [dvc_bin(), "repro", "-s", *(["--force"] if force else []), *chain.stages]
        emit(f"$ {' '.join(cmd[1:])}   (in {chain.wt}, {chain.threads} thread(s))")
        rc = run_group(cmd, cwd=chain.wt, env=cenv, on_line=emit)
        if rc != 0:
            chain.error = f"dvc repro failed (exit {rc}); log: {log_path}, worktree kept: {chain.wt}"
            chain.seconds = time.perf_counter() - t0
            return
    chain.seconds = time.perf_counter() - t0
    chain.ok = True


def _swap_in(src: Path, dst: Path) -> None:
    """Move `src` onto `dst` (a file or a folder): dst is moved aside as `.<name>.old.<writer>` first and
    deleted only once src is in place (reconbench.atomic's convention: a stage's sweep restores it)."""
    from reconbench.procs import process_tag

    dst.parent.mkdir(parents=True, exist_ok=True)
    old = None
    if dst.exists() or dst.is_symlink():
        old = dst.parent / f".{dst.name}.old.{process_tag()}"
        if old.exists():
            shutil.rmtree(old) if old.is_dir() else old.unlink()
        os.replace(dst, old)
    os.replace(src, dst)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True) if old.is_dir() and not old.is_symlink() else old.unlink()


def merge_chain(root: Path, chain: Chain, io) -> list[str]:
    """Merge a finished chain into the main checkout: outputs, then metrics files, then dvc.lock (last, one
    rename). Stages whose dvc.lock entry did not change (nothing ran) are left alone. Returns the merged
    stage names."""
    from reconbench.atomic import atomic_path
    from reconbench.multi import apply_result, stage_result

    lock_path = root / "dvc.lock"
    main_lock = ((load_yaml_text(lock_path.read_text()) if lock_path.is_file() else None) or {}).get("stages") or {}
    entries, files = {}, {}
    for st in chain.stages:
        res = stage_result(chain.wt, st, io[st])
        if res["lock"][st] == main_lock.get(st) and all(
                (root / rel).is_file() and (root / rel).read_text() == text for rel, text in res["files"].items()):
            continue
        entries.update(res["lock"])
        files.update(res["files"])
        for rel in io[st].cached:
            if (chain.wt / rel).exists() or (chain.wt / rel).is_symlink():
                _swap_in(chain.wt / rel, root / rel)
    for rel, text in files.items():
        with atomic_path(root / rel) as tmp:
            tmp.write_text(text)
    if entries:
        apply_result(root, {"lock": entries, "files": {}})
    return sorted(entries)


def _shared_link(root: Path) -> None:
    """`../shared` seen from a worktree (.dvc/tmp/jobs/<f>) is the main checkout's `../shared`."""
    shared = (root / ".." / "shared").resolve()
    link = root / JOBS_DIR / "shared"
    if shared.exists() and not link.exists():
        link.parent.mkdir(parents=True, exist_ok=True)
        with __import__("contextlib").suppress(OSError):
            link.symlink_to(shared)


def run_parallel(root: Path, jobs: int, targets: list[str], force: bool, env: dict[str, str], echo=print) -> int:
    """The whole `reconbench run --jobs N` (module docstring); returns the exit code. The caller holds the run
    lock."""
    from reconbench.procs import FORWARDED, Interrupted, install_forwarding, run_group
    import reconbench.procs as procs

    root = Path(root).resolve()
    check_jobs(jobs)
    repro = [dvc_bin(), "repro", *(["--force"] if force else [])]
    final = repro + list(targets)
    if jobs == 1:   # today's run: one `dvc repro`, one stage at a time
        return run_group(final, cwd=root, env=env)
    plan, ancestors, io, cache = pipeline_graph(root)
    plan = restrict(plan, ancestors, targets)
    if len(plan.chains) < 2:
        return run_group(final, cwd=root, env=env)
    clean_jobs_dir(root, echo)
    if plan.pre:
        echo(f"[reconbench] --jobs {jobs}: the stages before the family chains: {' '.join(plan.pre)}")
        rc = run_group(repro + plan.pre, cwd=root, env=env)
        if rc != 0:
            return rc
    chain_stages = [s for ss in plan.chains.values() for s in ss]
    stale = set(chain_stages) if force else stale_stages(root, chain_stages, env)
    todo = chain_order(f for f, ss in plan.chains.items() if stale & set(ss))
    if len(todo) < 2:
        echo(f"[reconbench] {len(todo)} family chain(s) to run ({', '.join(todo) or 'none'}): one `dvc repro`")
        return run_group(final if not force else [dvc_bin(), "repro", *targets], cwd=root, env=env)
    if jobs > len(todo):
        echo(f"[reconbench] --jobs {jobs}: only {len(todo)} family chains to run ({', '.join(todo)}); "
             f"running {len(todo)} at a time")
        jobs = len(todo)
    threads = max(1, cores() // jobs)
    echo(f"[reconbench] family chains {', '.join(todo)}: {jobs} at a time, {threads} thread(s) each, longest "
         f"first, in worktrees under {root / JOBS_DIR}")
    ensure_experiment(root, env)
    _shared_link(root)
    files = working_files(root)
    chains = [Chain(f, plan.chains[f], root / JOBS_DIR / f, threads) for f in todo]
    git_lock, merge_lock = threading.Lock(), threading.Lock()
    print_lock = threading.Lock()

    def say(line: str) -> None:
        with print_lock:
            print(line, flush=True)

    n_signals = len(procs._received)

    def stopped() -> None:   # a chain not yet started does not start once SIGTERM/SIGINT came
        with procs._lock:
            got = procs._received[n_signals:]
        if got:
            raise Interrupted(got[0])

    def job(c: Chain) -> Chain:
        stopped()
        prepare(root, c, files, io, cache, git_lock, echo=say)
        stopped()
        run_chain(root, c, env, force, echo=say)
        if c.ok:
            with merge_lock:
                c.merged = merge_chain(root, c, io)
            say(f"[reconbench] chain {c.family} done in {c.seconds / 60:.1f} min; merged "
                f"{', '.join(c.merged) or 'nothing (up to date)'} into {root}")
            with git_lock:
                remove_worktree(root, c.wt)
        return c

    main_thread = threading.current_thread() is threading.main_thread()
    saved = {sig: signal.getsignal(sig) for sig in FORWARDED} if main_thread else {}
    was_installed = procs._installed
    if main_thread:
        install_forwarding()   # run_group from the pool's threads: signals reach every chain's process group
    errors: list[str] = []
    interrupted: Interrupted | None = None
    try:
        with cf.ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="chain") as pool:
            futures = {pool.submit(job, c): c for c in chains}
            pending = set(futures)
            while pending:
                done, pending = cf.wait(pending, timeout=1.0)
                for fut in done:
                    c = futures[fut]
                    try:
                        fut.result()
                    except Interrupted as e:
                        interrupted = interrupted or e
                        for other in pending:
                            other.cancel()
                    except Exception as e:  # noqa: BLE001 (reported per chain; the others go on)
                        c.error = f"{type(e).__name__}: {' '.join(str(e).split())}"
                    if c.error:
                        errors.append(f"chain {c.family}: {c.error}")
    finally:
        if main_thread:
            for sig, h in saved.items():
                signal.signal(sig, h)
            procs._installed = was_installed
    if interrupted is not None:
        raise interrupted
    if errors:
        for e in errors:
            print(f"[reconbench] FAILED {e}", file=sys.stderr)
        return 1
    echo(f"[reconbench] chains merged; `dvc repro{' ' + ' '.join(targets) if targets else ''}` in {root} "
         f"(the stages after the chains: {' '.join(plan.post) or 'none'})")
    if force and plan.post:
        for st in plan.post:
            rc = run_group([dvc_bin(), "repro", "-s", "--force", st], cwd=root, env=env)
            if rc != 0:
                return rc
        return 0
    return run_group([dvc_bin(), "repro", *targets], cwd=root, env=env)
