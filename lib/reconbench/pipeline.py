"""Shared wiring for the thin DVC stage entry points in `stages/`.

A stage script does: `with stage("poses") as s: cfg = s.section(PosesConfig, "poses"); ...`.
`stage` loads params.yaml once (profile applied), configures logging, opens the MLflow run, and turns the
project's own input errors (ConfigError, SceneError, ...) into a one-line message and exit code 2 instead
of a traceback, after marking the MLflow run FAILED.

Before the body runs, a crashed earlier run is cleaned up: temp files/folders that a dead process left
beside or inside this stage's outputs (dvc.yaml `outs` and `metrics`) are removed (`atomic.sweep_stale`), and
its MLflow runs left RUNNING are ended as KILLED (`tracking.end_orphaned_runs`).

A stage ends with `dvc repro` (it asks for SIGTERM when its parent dies, `procs.die_with_parent`), unwinds
on SIGTERM and SIGHUP (a closed terminal), works in its own temp folder (`atomic.private_tmp`: pycolmap's
logs, torch's inductor cache and any scratch go there and are removed at the end), and reports a full disk
as one line naming the path.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, TypeVar

from reconbench import config
from reconbench.atomic import disk_full, private_tmp, sweep_stale
from reconbench.tracking import Tracker, stage_run

T = TypeVar("T")


class InputError(ValueError):
    """Base for errors caused by bad input or params; the message names the file/key and the fix."""


@dataclass
class StageEnv:
    name: str
    root: Path
    params: dict[str, Any]
    tracker: Tracker = field(default_factory=lambda: Tracker(None))

    @property
    def profile(self) -> str:
        return self.params["profile"]

    @property
    def seed(self) -> int:
        return int(self.params.get("seed", 0))

    def section(self, cls: type[T], name: str) -> T:
        return config.from_dict(cls, self.params.get(name, {}), name)


def is_user_error(e: BaseException) -> bool:
    """Errors the project raises for bad input or params (ValueError subclasses such as ConfigError,
    SceneError, IngestError, DatasetError; TrainingError) and missing files or folders: reported as one
    line, without a traceback (by a stage and by the `reconbench` command alike). Anything else is a bug
    and keeps its traceback."""
    from reconbench.training.config import TrainingError

    return (isinstance(e, (ValueError, TrainingError)) and type(e).__module__.startswith("reconbench")) or \
        isinstance(e, (FileNotFoundError, NotADirectoryError))


def stage_outs(root: Path, name: str) -> list[Path]:
    """The outputs (dvc.yaml `outs`, `metrics`, `plots`) of stage `name` ("train@mvs" is the `foreach`
    stage `train` for item "mvs"); [] if dvc.yaml does not define it."""
    from reconbench.depcheck import stage_outputs

    path = root / "dvc.yaml"
    if not path.is_file():
        return []
    return [root / p for p in stage_outputs(config.load_yaml_text(path.read_text()) or {}, name)]


@contextlib.contextmanager
def stage(name: str, root: Path | None = None) -> Iterator[StageEnv]:
    root = Path(root or os.environ.get("RECONBENCH_ROOT") or Path.cwd()).resolve()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S", stream=sys.stderr)
    try:
        params = config.resolve(config.check_sections(config.load_raw(root / "params.yaml"), str(root / "params.yaml")))
    except config.ConfigError as e:
        print(f"[{name}] error: {e}", file=sys.stderr)
        sys.exit(2)
    env = StageEnv(name, root, params)
    from reconbench.depcheck import register_at_exit

    register_at_exit(name)   # records this stage's imports when RECONBENCH_IMPORT_LOG is set (tests)
    sweep_stale(stage_outs(root, name))
    # A stage killed by SIGTERM (Prefect cancel, `kill`, CI timeout) or SIGHUP (its terminal closed) unwinds
    # like an exception, so its MLflow run is marked FAILED and temporary outputs are cleaned up instead of
    # left half-written; it gets SIGTERM when `dvc repro` dies (kill -9 of the run).
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda signum, frame: sys.exit(128 + signum))
    from reconbench.procs import die_with_parent

    die_with_parent(signal.SIGTERM)
    # The MLflow run carries the params the stage actually reads; the stage adds more via env.tracker.
    try:
        section = name.split("@")[-1]  # "train@mvs" reads section `mvs`; "poses" reads `poses`
        hashed = {"profile": env.profile, "seed": env.seed, section: params.get(section)}
        with private_tmp(f"stage-{name}"), \
                stage_run(name, {"profile": env.profile, "seed": env.seed}, env.profile, root, hashed) as tracker:
            env.tracker = tracker
            yield env
    except Exception as e:
        full = disk_full(e)
        if full is not None and not os.environ.get("RECONBENCH_DEBUG"):
            print(f"[{name}] error: {full}", file=sys.stderr)
            sys.exit(2)
        if not is_user_error(e) or os.environ.get("RECONBENCH_DEBUG"):
            raise
        print(f"[{name}] error: {' '.join(str(e).split())}", file=sys.stderr)
        sys.exit(2)
    finally:
        # the work is done (or unwound): a late signal (e.g. the parent-death SIGTERM while the interpreter
        # shuts down) just ends the process instead of raising inside its finalisation
        for sig in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)
