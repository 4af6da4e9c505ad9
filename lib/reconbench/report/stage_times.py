"""The report's "Where the time goes" section: every stage's wall and CPU time from its MLflow run, against the
profile's share of the pipeline (`reconbench.budget`).

Each stage run logs `stage_seconds` (wall) and `stage_cpu_seconds` (user + system CPU of the stage process and
the processes it waited for) and carries the `pipeline_id` tag of the `reconbench run` that started it
(tracking.stage_run). The section shows, per stage, its run in the current pipeline (RECONBENCH_PIPELINE_ID) or,
for a stage DVC found up to date, its latest finished run, marked as such. This is run metadata, read when the
report is built: a later run that leaves the report up to date does not rewrite it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from reconbench.budget import SHARE_MINUTES, stage_group
from reconbench.tables import esc_code, fmt, md_table


@dataclass(frozen=True)
class StageTime:
    """One finished stage run: its stage name, `pipeline_id`, start (unix seconds), wall and CPU seconds."""

    stage: str
    pipeline: str
    start: float
    wall_s: float
    cpu_s: float | None


def fetch_stage_times(tracking_uri: str, experiment: str) -> list[StageTime]:
    """The finished top-level stage runs of `experiment` in the MLflow store at `tracking_uri`, newest first
    (child runs of a stage, one per model, are left out). [] when the store or the experiment is missing."""
    import mlflow

    client = mlflow.tracking.MlflowClient(tracking_uri=tracking_uri)
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        return []
    out, token = [], None
    while True:
        page = client.search_runs([exp.experiment_id], filter_string="attributes.status = 'FINISHED'",
                                  order_by=["attributes.start_time DESC"], max_results=1000, page_token=token)
        for r in page:
            tags, metrics = r.data.tags, r.data.metrics
            if "mlflow.parentRunId" in tags or "stage" not in tags or "stage_seconds" not in metrics:
                continue
            out.append(StageTime(tags["stage"], tags.get("pipeline_id", ""), r.info.start_time / 1000.0,
                                 float(metrics["stage_seconds"]), metrics.get("stage_cpu_seconds")))
        token = page.token
        if not token:
            return out


def pick_runs(runs: Iterable[StageTime], stages: list[str], pipeline: str | None) -> dict[str, tuple[StageTime, bool]]:
    """stage -> (its run, ran in `pipeline`): the run of `pipeline` where there is one, else the stage's latest
    finished run. Stages with no run at all are left out. `runs` newest first (fetch_stage_times)."""
    picked: dict[str, tuple[StageTime, bool]] = {}
    for r in runs:
        if r.stage not in stages:
            continue
        current = bool(pipeline) and r.pipeline == pipeline
        if r.stage not in picked or (current and not picked[r.stage][1]):
            picked[r.stage] = (r, current)
    return picked


def group_rows(picked: dict[str, tuple[StageTime, bool]], stages: list[str]) -> list[list[Any]]:
    """One row per stage group in pipeline order: [group, stages that ran / all, wall min, CPU min, share min]."""
    groups: dict[str, list[str]] = {}
    for s in stages:
        groups.setdefault(stage_group(s), []).append(s)
    rows = []
    for g, members in groups.items():
        runs = [picked[s] for s in members if s in picked]
        wall = sum(r.wall_s for r, _ in runs) / 60.0
        cpus = [r.cpu_s for r, _ in runs]
        cpu = sum(cpus) / 60.0 if runs and None not in cpus else None
        ran = sum(1 for _, current in runs if current)
        rows.append([g, f"{ran}/{len(members)}", wall, cpu, SHARE_MINUTES.get(g)])
    return rows


def pipeline_span(runs: Iterable[StageTime], pipeline: str) -> float:
    """Minutes from the first stage start of `pipeline` to its last finished stage's end."""
    mine = [r for r in runs if r.pipeline == pipeline]
    return (max(r.start + r.wall_s for r in mine) - min(r.start for r in mine)) / 60.0


def section(runs: list[StageTime], stages: list[str], pipeline: str | None) -> str:
    """The Markdown section (see the module docstring); '' when no stage has a run. The report stage itself
    (still running while this is built) is left out."""
    stages = [s for s in stages if s != "report"]
    runs = [r for r in runs if r.stage in stages]
    picked = pick_runs(runs, stages, pipeline)
    if not picked:
        return ""
    lines = ["## Where the time goes", "",
             "Wall and CPU time of every stage from its MLflow run (`stage_seconds`, `stage_cpu_seconds`), per "
             "group, against the default profile's share: minutes of a 2-core machine, so 2 x share core-minutes "
             "of CPU. With `--jobs 2` the family chains run side by side on one core each: a chain's wall time "
             "is then about its CPU time, and the pipeline's wall time is less than the sum of its stages. "
             "Stages that DVC found up to date show their last run (marked cached).", ""]
    rows = [[esc_code(g), ran, fmt(wall, nd=1), fmt(cpu, nd=1), fmt(share),
             fmt(None if share is None else 2 * share)] for g, ran, wall, cpu, share in group_rows(picked, stages)]
    lines += md_table(["group", "ran in this pipeline", "wall (min)", "CPU (min)", "share (min)",
                       "CPU share (core-min)"], rows)
    if any(current for _, current in picked.values()):
        lines += ["", f"This pipeline (`{esc_code(pipeline)}`): {pipeline_span(runs, pipeline):.1f} min of wall "
                      f"time from its first stage start to the end of its last stage before the report (budget: "
                      f"{sum(SHARE_MINUTES.values())} min)."]
    else:
        ids = [r.pipeline for r, _ in picked.values()]
        most = max(sorted(set(ids)), key=ids.count)
        lines += ["", f"No stage ran in this pipeline; most runs shown ({ids.count(most)} of {len(ids)}) are from "
                      f"`{esc_code(most)}`, {pipeline_span(runs, most):.1f} min from its first stage start to its "
                      f"last stage end."]
    lines += ["", "Per stage (slowest first):", ""]
    per = sorted(picked.items(), key=lambda kv: -kv[1][0].wall_s)
    lines += md_table(["stage", "wall (min)", "CPU (min)", "CPU / wall", "run"],
                      [[esc_code(s), fmt(r.wall_s / 60.0, nd=1),
                        fmt(None if r.cpu_s is None else r.cpu_s / 60.0, nd=1),
                        "n/a" if r.cpu_s is None or r.wall_s <= 0 else fmt(r.cpu_s / r.wall_s, nd=2),
                        "this pipeline" if current else f"cached: {esc_code(r.pipeline)}"]
                       for s, (r, current) in per])
    return "\n".join(lines) + "\n"


def pipeline_stages(root: Path) -> list[str]:
    """The stage names dvc.lock holds, in pipeline order: ingest, poses, then dataset / train / evaluate per
    family, the reconstructions, the report. [] without a dvc.lock."""
    from reconbench.config import load_yaml_text

    lock = root / "dvc.lock"
    names = list(((load_yaml_text(lock.read_text()) if lock.is_file() else None) or {}).get("stages") or {})
    steps = ["ingest", "poses", "dataset", "train", "evaluate", "reconstruct", "report"]

    def key(name: str) -> tuple[int, str]:
        step = name.partition("@")[0]
        return (steps.index(step) if step in steps else len(steps), name)

    return sorted(names, key=key)


def stage_times_section(root: Path) -> str:
    """`section` for the stages of dvc.lock, from the MLflow store the stages log to (tracking.tracking_uri),
    for the current pipeline id; '' when tracking is off or the store does not exist (nothing is created)."""
    from reconbench.tracking import EXPERIMENT, tracking_uri

    uri = tracking_uri(root)
    if os.environ.get("RECONBENCH_TRACKING", "1") == "0" or (
            uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///"):]).is_file()):
        return ""
    runs = fetch_stage_times(uri, EXPERIMENT)
    return section(runs, pipeline_stages(root), os.environ.get("RECONBENCH_PIPELINE_ID"))
