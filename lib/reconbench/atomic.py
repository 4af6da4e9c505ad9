"""Crash-safe output writing: write to a temporary sibling, then rename into place.

A crash mid-write leaves the previous output untouched (or nothing), never a half file.

Temp paths carry their writer: `.<name>.tmp.<pid>-<start>.<random>` (files keep their suffix) and, while a
directory is being swapped, `.<name>.old.<pid>-<start>`, where `<pid>-<start>` is the writing process's id and
start time (`procs.process_tag`). `sweep_stale(paths)` removes those whose writer is gone (a `kill -9`, OOM,
power loss); the stage wiring calls it on a stage's outputs before the stage runs. A `.old.` left where its
target is missing is the last good output (the crash fell between the two renames) and is moved back.

`private_tmp(kind)` is a command's or stage's own temp folder (`$TMPDIR/.reconbench-<kind>.tmp.<pid>-<start>.<random>`):
TMPDIR and TORCHINDUCTOR_CACHE_DIR point into it while it lives (children inherit them, so pycolmap's logs,
torch's `torchinductor_*` and readers' scratch folders land there), and it is removed when the block ends;
`sweep_tmp()` removes those whose process is gone (every `reconbench` command and stage calls it first).

A full disk (ENOSPC) while writing raises `DiskFull`, one line naming the path being written.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Iterable, Iterator

from reconbench.procs import is_alive, process_tag

log = logging.getLogger("reconbench.atomic")
# .<base>.(tmp|old).<pid>-<start>[.<random><suffix>]; <random> (from tempfile) has no dots
TEMP_NAME = re.compile(r"^\.(?P<base>.+)\.(?P<kind>tmp|old)\.(?P<pid>\d+)-(?P<start>\d+)(?:\.[^.]*(?:\..*)?)?$")


NO_SPACE = (errno.ENOSPC, errno.EDQUOT)


class DiskFull(ValueError):
    """No space left on the device (or quota) while writing a path; a user error: one line naming it."""

    def __init__(self, path: str | os.PathLike, err: OSError) -> None:
        where = Path(path)
        try:
            free = shutil.disk_usage(next(p for p in [where, *where.parents] if p.exists())).free
            left = f", {free / 2**20:.0f} MiB free there"
        except (OSError, StopIteration):
            left = ""
        super().__init__(f"{path}: no space left on the device ({os.strerror(err.errno)}{left}); free space "
                         f"(or point the output elsewhere) and rerun; the previous outputs are unchanged")
        self.path = str(path)


def disk_full(e: BaseException, path: str | os.PathLike | None = None) -> DiskFull | None:
    """`DiskFull` for an OSError that is ENOSPC/EDQUOT (naming its file, else `path`), else None."""
    if isinstance(e, DiskFull):
        return e
    if isinstance(e, OSError) and e.errno in NO_SPACE:
        return DiskFull(e.filename or path or "(unknown file)", e)
    return None


@contextlib.contextmanager
def _naming_full_disk(path: str | os.PathLike) -> Iterator[None]:
    try:
        yield
    except OSError as e:
        full = disk_full(e, path)
        if full is None:
            raise
        raise full from e


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary file path next to `target`; on success rename it onto `target`.

    The temp file keeps `suffix` (or the target's suffix) so writers that infer the format
    from the extension (PIL, open3d, pyarrow) still work.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.tmp.{process_tag()}.", suffix=suffix or target.suffix,
                               dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        with _naming_full_disk(target):
            yield tmp_path
        os.replace(tmp_path, target)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


@contextlib.contextmanager
def atomic_dir(target: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty temporary directory next to `target`; on success it replaces `target`.

    The old directory is moved aside first and deleted only after the new one is in place,
    so a failure at any point keeps the last good output.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp.{process_tag()}.", dir=target.parent))
    try:
        with _naming_full_disk(target):
            yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if target.exists():
        old = target.parent / f".{target.name}.old.{process_tag()}"
        if old.exists():
            shutil.rmtree(old)
        os.replace(target, old)
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def scratch_dir(near: str | os.PathLike) -> Iterator[Path]:
    """Yield an empty working directory beside `near` (same temp naming, so a crash leaves nothing that
    `sweep_stale([near])` will not remove); it is deleted when the block ends."""
    near = Path(near)
    near.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{near.name}.tmp.{process_tag()}.", dir=near.parent))
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


TMP_KIND = re.compile(r"^reconbench-[A-Za-z0-9_.@-]+$")
TMP_ENV = ("TMPDIR", "TEMP", "TMP")


@contextlib.contextmanager
def private_tmp(kind: str, env: dict[str, str] | None = None) -> Iterator[Path]:
    """A temp folder of this process, removed when the block ends (see the module docstring).

    env: the environment to point at it (TMPDIR, TEMP, TMP; TORCHINDUCTOR_CACHE_DIR unless already set);
    None: this process's own os.environ and `tempfile.tempdir`, restored afterwards."""
    base = Path(tempfile.gettempdir())
    name = "reconbench-" + re.sub(r"[^A-Za-z0-9_.@-]+", "_", kind)
    sweep_tmp(base)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp.{process_tag()}.", dir=base))
    target = os.environ if env is None else env
    keys = TMP_ENV + ("TORCHINDUCTOR_CACHE_DIR",)
    saved = {k: target.get(k) for k in keys}
    saved_tempdir = tempfile.tempdir
    for k in TMP_ENV:
        target[k] = str(tmp)
    inductor = saved["TORCHINDUCTOR_CACHE_DIR"] or ""
    # torch writes its own default (<tmp>/torchinductor_<user>) into os.environ once inductor has run: that
    # is not a user's choice, so it is replaced like an unset value
    if not inductor or f"{os.sep}.reconbench-" in inductor or \
            os.path.basename(inductor.rstrip(os.sep)).startswith("torchinductor_"):
        target["TORCHINDUCTOR_CACHE_DIR"] = str(tmp / "torchinductor")
    if env is None:
        tempfile.tempdir = str(tmp)
    try:
        yield tmp
    finally:
        if env is None:
            tempfile.tempdir = saved_tempdir
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        shutil.rmtree(tmp, ignore_errors=True)


def sweep_tmp(base: str | os.PathLike | None = None) -> list[Path]:
    """Remove the `private_tmp` folders in `base` (default: the temp dir) whose process is gone."""
    base = Path(base or tempfile.gettempdir())
    removed = []
    try:
        entries = list(base.iterdir())
    except OSError:
        return removed
    for p in entries:
        if not p.name.startswith(".reconbench-"):
            continue
        stale = stale_writer(p.name)
        if stale is not None and TMP_KIND.match(stale[0]) and stale[1] == "tmp":
            _remove(p)
            removed.append(p)
            log.info("removed %s (a temp folder left by a process that is gone)", p)
    return removed


def stale_writer(name: str) -> tuple[str, str] | None:
    """(base name, "tmp"|"old") if `name` is a temp name whose writing process is gone, else None."""
    m = TEMP_NAME.match(name)
    if not m or is_alive(int(m["pid"]), int(m["start"]) or None):
        return None
    return m["base"], m["kind"]


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    else:
        p.unlink(missing_ok=True)


def _sweep_folder(folder: Path, only_base: str | None, removed: list[Path]) -> None:
    try:
        entries = sorted(folder.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return
    for p in entries:
        stale = stale_writer(p.name)
        if stale is None or (only_base is not None and stale[0] != only_base):
            continue
        target = folder / stale[0]
        if stale[1] == "old" and not target.exists():
            os.replace(p, target)
            log.warning("restored %s from %s (a crash fell between swapping it)", target, p.name)
            continue
        _remove(p)
        removed.append(p)


def sweep_stale(paths: Iterable[str | os.PathLike]) -> list[Path]:
    """Remove temp siblings of each output in `paths`, and temp entries anywhere inside an output folder,
    whose writer is gone. Temps of live writers (a concurrent run) are kept. Returns what was removed."""
    removed: list[Path] = []
    for out in map(Path, paths):
        _sweep_folder(out.parent, out.name, removed)
        if out.is_dir() and not out.is_symlink():
            for folder, dirs, _files in os.walk(out):
                _sweep_folder(Path(folder), None, removed)
                dirs[:] = [d for d in dirs if (Path(folder) / d).exists() and not TEMP_NAME.match(d)]
    for p in removed:
        log.info("removed %s (left by a process that is gone)", p)
    return removed


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write `obj` as indented JSON atomically. NaN/inf are written as null."""

    def clean(o: Any) -> Any:
        if isinstance(o, float) and (o != o or o in (float("inf"), float("-inf"))):
            return None
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if hasattr(o, "item") and callable(o.item):  # numpy / torch scalars
            return clean(o.item())
        return o

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(clean(obj), indent=2, sort_keys=True) + "\n")
