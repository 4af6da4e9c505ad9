"""Child processes that never outlive their parent, and liveness of recorded writers.

`run_group(cmd, ...)` runs a command (e.g. `dvc repro`) in its own process group. While it runs, SIGTERM,
SIGINT and SIGHUP (a closed terminal) sent to this process are forwarded to the whole group (dvc and the
stage it runs), and this process
returns only once every process of the group has stopped (after `grace_s` it kills what is left with
SIGKILL). If a signal was forwarded it then raises `Interrupted` (a SystemExit with code 128 + signal), so a
caller does not go on to the next stage or retry: the run was stopped on purpose.

If this process dies without forwarding anything (kill -9, OOM), the group still ends: the child gets
SIGTERM from the kernel when its parent dies (`die_with_parent`, PR_SET_PDEATHSIG set before it execs), and
a DVC stage (reconbench.pipeline) does the same for itself, so `dvc repro` and its stage stop with it.
`timeout_s` bounds a command (e.g. `dvc pull`): past it the group is stopped and `TimedOut` raised.

`run_lock(root)` is the one-run-at-a-time lock of a checkout: `reconbench run` and `ingest` take it before
they write anything (params.yaml's profile line included), so a second one is refused in one line.

The handlers are installed for the duration of the call when it runs in the main thread. A caller that runs
children from worker threads (a Prefect task runner) calls `install_forwarding()` once from the main thread.

`process_tag()` / `is_alive(pid, start)` identify a process by PID and start time, so a PID reused by an
unrelated process after a crash is not mistaken for the original writer.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

log = logging.getLogger("reconbench.procs")

FORWARDED = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
_active: dict[int, float] = {}     # process groups of the children now running -> their grace period (s)
_timers: dict[int, threading.Timer] = {}  # SIGKILL escalation per group, armed by the first forwarded signal
_received: list[int] = []          # signals forwarded since the current runs began
_lock = threading.RLock()  # re-entrant: the signal handler runs on the main thread, maybe inside a `with _lock`
_installed = False


class Interrupted(SystemExit):
    """The run was stopped by SIGTERM/SIGINT; its children have stopped. Exit code 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(128 + signum)
        self.signum = signum


class TimedOut(RuntimeError):
    """A command run by `run_group(timeout_s=...)` ran past its limit; its process group was stopped."""

    def __init__(self, cmd: Sequence[str], timeout_s: float) -> None:
        super().__init__(f"`{' '.join(map(str, cmd))}` did not finish in {timeout_s:g} s and was stopped")
        self.timeout_s = timeout_s


class Busy(ValueError):
    """Another reconbench run holds the checkout's run lock (a user error: one line, exit code 2)."""


PR_SET_PDEATHSIG = 1
_prctl: list = []   # libc's prctl, looked up in the parent: a preexec_fn must not dlopen (threads may hold locks)


def _get_prctl():
    if not _prctl and sys.platform.startswith("linux"):
        try:
            _prctl.append(ctypes.CDLL(None, use_errno=True).prctl)
        except (OSError, AttributeError):
            _prctl.append(None)
    return _prctl[0] if _prctl else None


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Ask the kernel to send `sig` to this process when its parent dies (Linux PR_SET_PDEATHSIG; no-op
    elsewhere). Safe in a `preexec_fn` once `_get_prctl()` ran in the parent; if the parent died while this
    was being set, `sig` is sent now. The setting is per process and not inherited by children, so each
    level sets its own (run_group for its child, reconbench.pipeline for a DVC stage)."""
    prctl = _prctl[0] if _prctl else _get_prctl()
    if prctl is None:
        return
    parent = os.getppid()
    prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    if os.getppid() != parent:
        os.kill(os.getpid(), sig)


_held_locks: dict[str, int] = {}   # checkout root -> fd of the run lock this process holds
_held_depth: dict[str, int] = {}


def lock_info_file(root: Path) -> Path | None:
    """Where the run lock's holder is described (.dvc/tmp/, which DVC and git ignore), or None without .dvc/."""
    root = Path(root)
    return root / ".dvc" / "tmp" / "reconbench-run.lock" if (root / ".dvc").is_dir() else None


def dvc_lock_held(root: Path) -> bool:
    """True when a DVC command holds the repo lock of `root` (.dvc/tmp/lock; a `dvc repro` is running)."""
    import fcntl

    path = Path(root) / ".dvc" / "tmp" / "lock"
    try:
        fh = open(path, "r")
    except OSError:
        return False
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            return e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK)
        fcntl.flock(fh, fcntl.LOCK_UN)
    return False


@contextlib.contextmanager
def run_lock(root: Path, what: str = "reconbench run") -> Iterator[None]:
    """Hold the run lock of the checkout at `root`: an exclusive flock on the checkout's folder itself (so
    taking it writes nothing; the kernel releases it when this process ends, even by kill -9); re-entrant
    within one process. Raises `Busy` (one line: who holds it) when another process does. Take it before
    writing anything. The holder is described in .dvc/tmp/reconbench-run.lock for that message."""
    import fcntl

    key = str(Path(root).resolve())
    if key in _held_locks:
        _held_depth[key] += 1
        try:
            yield
        finally:
            _held_depth[key] -= 1
        return
    fd = os.open(key, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        os.close(fd)
        if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise
        info = lock_info_file(root)
        try:
            holder = info.read_text().strip() if info is not None else ""
        except OSError:
            holder = ""
        raise Busy(f"{key}: {holder or 'another reconbench run'} is running in this checkout; wait for it to "
                   f"finish or stop it, then retry") from None
    info = lock_info_file(root)
    if info is not None:
        with contextlib.suppress(OSError):
            info.parent.mkdir(exist_ok=True)
            info.write_text(f"`{what}` (pid {os.getpid()}, since {time.strftime('%H:%M:%S')})\n")
    _held_locks[key], _held_depth[key] = fd, 1
    try:
        yield
    finally:
        _held_depth[key] -= 1
        if _held_depth[key] == 0:
            del _held_locks[key], _held_depth[key]
            if info is not None:
                with contextlib.suppress(OSError):
                    info.unlink()
            os.close(fd)


def dvc_bin() -> str:
    """The `dvc` next to this interpreter (the venv's), else whatever `dvc` is on PATH."""
    cand = Path(sys.executable).with_name("dvc")
    return str(cand) if cand.exists() else "dvc"


def rss_peak_mb() -> float:
    """This process's resident-set high-water mark in MiB.

    Linux: VmHWM from /proc/self/status, which starts afresh at exec. Not ru_maxrss: Linux carries that
    across fork + exec, so a benchmark subprocess of a big parent (the evaluate stage) would report the
    parent's peak. Elsewhere ru_maxrss (KiB on Linux, bytes on macOS; only Linux is measured here)."""
    import resource

    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# glibc's mmap threshold fixed at 64 KiB: every large tensor goes back to the OS when freed, so the RSS
# high-water mark follows the live tensors instead of heap fragmentation (slower, so never timed)
LOW_MMAP_THRESHOLD = {"MALLOC_MMAP_THRESHOLD_": "65536"}


def timed_and_memory(child: Callable[[int, dict[str, str]], dict[str, Any]], runs: int,
                     memory_keys: tuple[str, ...]) -> dict[str, Any]:
    """A benchmark measured in two fresh processes, `child(runs, extra_env)` each: one pass with
    LOW_MMAP_THRESHOLD for the memory figures (`memory_keys`), then `runs` passes with the normal allocator
    for the times. The timed result with the memory figures in place, and the timed process's own peak as
    peak_mem_mb_default_malloc."""
    memory = child(1, LOW_MMAP_THRESHOLD)
    timed = child(runs, {})
    return {**timed, **{k: memory[k] for k in memory_keys}, "peak_mem_mb_default_malloc": timed["peak_mem_mb"]}


def run_json_child(cmd: list[str], what: str, threads: int, timeout: float,
                   extra_env: dict[str, str] | None = None) -> dict[str, Any]:
    """Run a measuring child process (a benchmark in a fresh interpreter, so its peak memory is its own) and
    return the JSON object on the last `{...}` line of its stdout; `what` names it in the errors."""
    import json

    env = {**os.environ, **(extra_env or {})}
    if threads > 0:
        env["OMP_NUM_THREADS"] = str(threads)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"benchmark of {what} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    lines = [line for line in proc.stdout.splitlines() if line.startswith("{")]
    if not lines:
        raise RuntimeError(f"benchmark of {what} printed no result:\n{proc.stdout[-2000:]}")
    return json.loads(lines[-1])


def start_time(pid: int) -> int | None:
    """Start time of process `pid` (whole seconds since the epoch), or None if there is no such process."""
    import psutil

    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return None
        return int(proc.create_time())
    except (psutil.NoSuchProcess, psutil.AccessDenied, ProcessLookupError):
        return None


def process_tag(pid: int | None = None) -> str:
    """`<pid>-<start time>` of this (or the given) process: the writer id carried by temp paths and runs."""
    pid = os.getpid() if pid is None else pid
    return f"{pid}-{start_time(pid) or 0}"


def is_alive(pid: int, start: int | None = None) -> bool:
    """True if process `pid` exists and, when `start` is given, started then (PID not reused).

    Start times are compared within 1 s: psutil derives them from clock ticks since boot."""
    now = start_time(pid)
    if now is None:
        return False
    return start is None or abs(now - int(start)) <= 1


def _send(pgid: int, grace: float, signum: int) -> None:
    """Forward `signum` to group `pgid`; the first one arms a SIGKILL of the group `grace` seconds later."""
    with _lock:
        if pgid not in _timers:
            _timers[pgid] = threading.Timer(grace, _killpg, (pgid, signal.SIGKILL))
            _timers[pgid].daemon = True
            _timers[pgid].start()
    _killpg(pgid, signum)
    try:  # after SIGHUP the terminal may be gone: writing to it must not stop the forwarding
        print(f"[reconbench] {signal.Signals(signum).name}: forwarded to process group {pgid}; waiting for it "
              f"to stop (SIGKILL after {grace:.0f} s)", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass


def _forward(signum: int, frame) -> None:  # noqa: ARG001 (signal handler signature)
    with _lock:
        _received.append(signum)
        groups = dict(_active)
    for pgid, grace in groups.items():
        _send(pgid, grace, signum)


def install_forwarding() -> None:
    """Forward SIGTERM/SIGINT of this process to the running children (call from the main thread)."""
    global _installed
    for sig in FORWARDED:
        signal.signal(sig, _forward)
    _installed = True


def _killpg(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def group_members(pgid: int) -> list[int]:
    """PIDs of the live (non-zombie) processes in process group `pgid`."""
    import psutil

    out = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if p.info["status"] != psutil.STATUS_ZOMBIE and os.getpgid(p.info["pid"]) == pgid:
                out.append(p.info["pid"])
        except (ProcessLookupError, PermissionError, psutil.Error):
            continue
    return out


def _wait_group(pgid: int, deadline: float) -> bool:
    """Wait until group `pgid` is empty or `deadline` (monotonic) passes; True if it emptied."""
    while group_members(pgid):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.1)
    return True


def run_group(cmd: Sequence[str], cwd: str | os.PathLike | None = None, env: dict[str, str] | None = None,
              on_line: Callable[[str], None] | None = None, grace_s: float = 60.0,
              timeout_s: float | None = None) -> int:
    """Run `cmd` in a new process group; return its exit code once the whole group has stopped.

    on_line: if given, stdout+stderr are merged and passed to it line by line (without the newline);
    otherwise the child inherits this process's stdout/stderr. Raises `Interrupted` after the group has
    stopped if SIGTERM/SIGINT/SIGHUP was forwarded to it; what is left of the group `grace_s` after that
    signal (or after the direct child exited) gets SIGKILL. The child gets SIGTERM if this process dies
    (`die_with_parent`). timeout_s: past it the group gets SIGTERM (SIGKILL `grace_s` later) and, once it
    has stopped, `TimedOut` is raised.
    """
    main = threading.current_thread() is threading.main_thread()
    previous = {}
    if main and not _installed:
        previous = {sig: signal.getsignal(sig) for sig in FORWARDED}
        for sig in FORWARDED:
            signal.signal(sig, _forward)
    pipe = subprocess.PIPE if on_line else None
    _get_prctl()
    with _lock:
        n_before = len(_received)
    proc = subprocess.Popen(list(cmd), cwd=cwd, env=env, process_group=0, stdout=pipe,
                            stderr=subprocess.STDOUT if on_line else None, text=True, bufsize=1,
                            preexec_fn=die_with_parent)
    pgid = proc.pid
    with _lock:
        _active[pgid] = grace_s
        early = _received[n_before:]
    if early:  # a signal came while the child was being started
        _send(pgid, grace_s, early[0])
    expired: list[bool] = []
    deadline = None
    if timeout_s is not None:
        def _expire() -> None:
            expired.append(True)
            with _lock:
                if pgid not in _timers:
                    _timers[pgid] = threading.Timer(grace_s, _killpg, (pgid, signal.SIGKILL))
                    _timers[pgid].daemon = True
                    _timers[pgid].start()
            _killpg(pgid, signal.SIGTERM)

        deadline = threading.Timer(timeout_s, _expire)
        deadline.daemon = True
        deadline.start()
    try:
        if on_line:
            assert proc.stdout is not None
            for line in proc.stdout:
                on_line(line.rstrip("\n"))
        rc = proc.wait()
        # the direct child may exit first (dvc on SIGTERM) while the stage it started still runs
        if not _wait_group(pgid, time.monotonic() + grace_s):
            left = group_members(pgid)
            log.warning("process group %d still has %s after %.0f s; sending SIGKILL", pgid, left, grace_s)
            _killpg(pgid, signal.SIGKILL)
            _wait_group(pgid, time.monotonic() + 10.0)
        with _lock:
            got = _received[n_before:]
    except BaseException:
        # this process is going away (an exception in on_line, a second KeyboardInterrupt): take the group along
        _killpg(pgid, signal.SIGTERM)
        try:
            proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            pass
        _killpg(pgid, signal.SIGKILL)
        raise
    finally:
        if deadline is not None:
            deadline.cancel()
        with _lock:
            _active.pop(pgid, None)
            timer = _timers.pop(pgid, None)
        if timer is not None:
            timer.cancel()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if got:
        raise Interrupted(got[0])
    if expired:
        raise TimedOut(cmd, timeout_s)
    return rc
