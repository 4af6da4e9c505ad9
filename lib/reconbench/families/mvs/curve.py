"""Test overall error against training steps, and the budget at which each learned model crosses
the plane sweep: the measurement behind the report's "training budget" figure.

The default profile trains each learned model for a few hundred steps (the CPU share of the MVS
stages is about 15 minutes). This module measures, once and longer, how the fused-cloud error on
the synthetic test scenes falls with training: one run per model through the shared training loop
(`train.train_run`), whose validation hook here fuses and scores the test scenes every `every`
steps (DTU-style overall error, as evaluate@mvs computes it). The plane sweep is scored on the same
scenes with the same fusion. `benchmarks/bench_mvs_steps.py` is the command; its JSON files go to
`benchmarks/results/mvs_steps/` and the report reads them.

The long run uses one learning-rate schedule over all its steps, so a point at step k is what the
long run had reached at k, not what a k-step run with its own (cosine) schedule reaches; a crossing
read off this curve is the budget of the long run's recipe, compared with the default run's
own result in the report.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from reconbench.families.mvs.config import MVSConfig
from reconbench.families.mvs.data import load_samples, scene_views
from reconbench.families.mvs.evaluate import curve_config_hash, fuse_scene, score_cloud, visible_mesh_points
from reconbench.families.mvs.train import depth_errors
from reconbench.metrics.curves import crossing_step, settled_step

POINT_KEYS = ("acc", "comp", "overall", "fscore")
__all__ = ["POINT_KEYS", "crossing_step", "curve_config_hash", "measure", "settled_step", "test_scorer"]


def test_scorer(cfg: MVSConfig, dataset_dir: Path, scenes_dir: Path, seed: int = 0
                ) -> Callable[[Any], dict[str, float]]:
    """A function model -> test metrics: depth maps of every test sample, fused per scene and scored
    against the visible mesh points (mean over scenes of acc, comp, overall, fscore, in metres), plus
    the pooled depth MAE / AbsRel."""
    from reconbench.families.mvs.predict import predict

    test = load_samples(dataset_dir, "test")
    views = {sc: scene_views(test, sc) for sc in test.scenes()}
    gt = {sc: visible_mesh_points(Path(scenes_dir) / sc / "geometry" / "mesh.ply", v, cfg.eval.gt_points,
                                  cfg.eval.gt_visibility_tol, seed=seed) for sc, v in views.items()}
    ec = cfg.eval

    def score(model) -> dict[str, float]:
        depth, conf = predict(model, test, batch_size=ec.batch_size, on_bad="skip")
        per_scene = []
        for sc, v in views.items():
            cloud = fuse_scene(v, depth[v["index"]], conf[v["index"]], cfg.fusion)
            per_scene.append(score_cloud(cloud.points, gt[sc], ec.spacing, ec.outlier_cut, ec.fscore_tau,
                                        ec.thinning))
        out = {k: float(np.nanmean([s[k] for s in per_scene])) for k in POINT_KEYS}
        return {**out, **depth_errors(depth, test.depth_gt, test.depth_min, test.depth_max)}

    return score


def measure(cfg: MVSConfig, run_name: str, dataset_dir: Path, scenes_dir: Path, work_dir: Path, steps: int,
            every: int, lr_schedule: str = "constant", threads: int = 1, seed: int = 0,
            progress: bool = True, lr: float | None = None, batch_size: int | None = None,
            options: dict[str, Any] | None = None) -> dict[str, Any]:
    """Train run `run_name` of cfg.models for `steps` steps, scoring the test scenes every `every` steps
    (`lr`, `batch_size`: None keeps the run's own; `options`: fields of the run's options replaced, an
    ablation).

    Checkpoints go to `work_dir/<run>/` (a rerun resumes there). Returns the JSON record: the run's
    points [{step, train_seconds, acc, comp, overall, fscore, mae, abs_rel}], the plane-sweep baseline
    on the same scenes, the crossing step, and what was measured (config hash, steps, schedule, threads).
    """
    from reconbench.families.base import build_model
    from reconbench.families.mvs.train import train_run

    if run_name not in cfg.models or not cfg.models[run_name].learned:
        learned = [n for n, r in cfg.models.items() if r.learned]
        raise ValueError(f"run {run_name!r} is not a learned run of this profile; learned runs: {learned}")
    baselines = [n for n, r in cfg.models.items() if r.model == "plane_sweep"]
    if not baselines:
        raise ValueError("the profile has no plane_sweep run to compare against")
    base_run = cfg.models[run_name]
    if options:
        valid = {f.name for f in dataclasses.fields(base_run.options)}
        if set(options) - valid:
            raise ValueError(f"options {sorted(set(options) - valid)} are not options of {base_run.model}; "
                             f"valid: {sorted(valid)}")
        base_run = dataclasses.replace(base_run, options=dataclasses.replace(base_run.options, **options))
    torch.set_num_threads(threads)
    score = test_scorer(cfg, dataset_dir, scenes_dir, seed)
    baseline = score(build_model(cfg.models[baselines[0]], None))
    run = dataclasses.replace(base_run, train=dataclasses.replace(
        base_run.train, steps=steps, val_every=every, checkpoint_every=every, lr_schedule=lr_schedule,
        threads=threads, lr=base_run.train.lr if lr is None else lr,
        batch_size=base_run.train.batch_size if batch_size is None else batch_size))
    clock = {"train": 0.0, "mark": time.perf_counter()}

    def validate(model) -> dict[str, float]:
        clock["train"] += time.perf_counter() - clock["mark"]   # training time only, scoring excluded
        m = score(model)
        clock["mark"] = time.perf_counter()
        return {**m, "train_seconds": clock["train"]}

    summary = train_run(run_name, run, load_samples(dataset_dir, "train"), None, Path(work_dir) / run_name,
                        progress=progress, validate=validate)
    points = summary["val_history"]
    return {
        "run": run_name, "model": run.model, "baseline_run": baselines[0], "baseline": baseline,
        "points": points, "crossing_step": crossing_step(points, baseline["overall"]),
        "settled_step": settled_step(points, baseline["overall"]),
        "default_steps": base_run.train.steps, "steps": steps, "every": every, "lr": run.train.lr,
        "lr_schedule": lr_schedule, "batch_size": run.train.batch_size, "threads": threads,
        "sec_per_step": points[-1]["train_seconds"] / steps if points and summary["resumed_from"] == 0 else None,
        "config_hash": curve_config_hash(cfg, run_name), "options_changed": dict(options or {}),
    }
