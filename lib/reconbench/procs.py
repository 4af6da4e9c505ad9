"""Child processes that never outlive their parent, and liveness of recorded writers.

`run_group(cmd, ...)` runs a command (e.g. `dvc repro`) in its own process group. While it runs, SIGTERM and
SIGINT sent to this process are forwarded to the whole group (dvc and the stage it runs), and this process
returns only once every process of the group has stopped (after `grace_s` it kills what is left with
SIGKILL). If a signal was forwarded it then raises `Interrupted` (a SystemExit with code 128 + signal), so a
caller does not go on to the next stage or retry: the run was stopped on purpose.

The handlers are installed for the duration of the call when it runs in the main thread. A caller that runs
children from worker threads (a Prefect task runner) calls `install_forwarding()` once from the main thread.

`process_tag()` / `is_alive(pid, start)` identify a process by PID and start time, so a PID reused by an
unrelated process after a crash is not mistaken for the original writer.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Sequence

log = logging.getLogger("reconbench.procs")

FORWARDED = (signal.SIGTERM, signal.SIGINT)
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
    print(f"[reconbench] {signal.Signals(signum).name}: forwarded to process group {pgid}; waiting for it to "
          f"stop (SIGKILL after {grace:.0f} s)", file=sys.stderr, flush=True)
    _killpg(pgid, signum)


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
              on_line: Callable[[str], None] | None = None, grace_s: float = 60.0) -> int:
    """Run `cmd` in a new process group; return its exit code once the whole group has stopped.

    on_line: if given, stdout+stderr are merged and passed to it line by line (without the newline);
    otherwise the child inherits this process's stdout/stderr. Raises `Interrupted` after the group has
    stopped if SIGTERM/SIGINT was forwarded to it; what is left of the group `grace_s` after that signal (or
    after the direct child exited) gets SIGKILL.
    """
    main = threading.current_thread() is threading.main_thread()
    previous = {}
    if main and not _installed:
        previous = {sig: signal.getsignal(sig) for sig in FORWARDED}
        for sig in FORWARDED:
            signal.signal(sig, _forward)
    pipe = subprocess.PIPE if on_line else None
    with _lock:
        n_before = len(_received)
    proc = subprocess.Popen(list(cmd), cwd=cwd, env=env, process_group=0, stdout=pipe,
                            stderr=subprocess.STDOUT if on_line else None, text=True, bufsize=1)
    pgid = proc.pid
    with _lock:
        _active[pgid] = grace_s
        early = _received[n_before:]
    if early:  # a signal came while the child was being started
        _send(pgid, grace_s, early[0])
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
        with _lock:
            _active.pop(pgid, None)
            timer = _timers.pop(pgid, None)
        if timer is not None:
            timer.cancel()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if got:
        raise Interrupted(got[0])
    return rc
