"""evaluate@volumetric: the seed's three studies, trivial baselines, difficulty figures and sim-to-real.

For every run in `cfg.models` the test split is scored; voxel outputs at the seed's thresholds
(0.3, 0.4, 0.5, 0.55), on a fine sweep (curves) and at a threshold calibrated on the validation
split (the seed's adaptive-threshold future work), over all voxels and over the voxels unknown in
the partial input alone (true completion). Point and mesh outputs get Chamfer, density-aware Chamfer,
F-score@tau and EMD against the leafless tree's surface points, and voxel scores of their voxelised points.

Writes under ctx.eval: per_sample.parquet, curves.json, real_trees.parquet and figures/*.png, and
returns the content of reports/metrics/volumetric.json, keyed by run name::

    {"runs": {"<run name>": {"model": .., "loss": .., "image": .., "output": .., "steps": .., "batch_size": ..,
                             "seconds": .., "f1@0.3": .., "iou@0.3": .., ..., "f1@calibrated": ..,
                             "threshold_calibrated": .., "f1_unknown@0.3": .., ...}},
     "baselines": {"copy": {...}, "copy_dilated": {...}}, "baselines_scan": {same, on the scan-like test inputs},
     "difficulty": {"skeleton_seen_share": .., "foliage_share_of_input": .., ...},
     "real_trees": {"runs": {"<run>": {same keys}}, "best_run": .., "best_f1@calibrated": .., "n_samples": ..,
                    "baselines": {...}}}
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from reconbench.atomic import atomic_path, write_json
from reconbench.families.volumetric import dataset as D
from reconbench.families.volumetric.data import VoxelSplit, load_split, read_meta
from reconbench.metrics import voxels as V
from reconbench.scene import read_ply_points
from reconbench.synthetic import trees as T

log = logging.getLogger("reconbench.volumetric.evaluate")


def _tkey(t: float) -> str:
    return f"{t:g}"


def sweep_grid(cfg) -> np.ndarray:
    start, stop, step = cfg.eval.sweep
    ts = np.arange(start, stop + 1e-9, step)
    return np.unique(np.round(np.concatenate([ts, cfg.eval.thresholds]), 6))


# ----------------------------------------------------------------------------- voxel scoring

def score_voxels(prob_test: np.ndarray, split: VoxelSplit, thresholds: list[float], sweep: np.ndarray,
                 calibrated: float) -> tuple[dict, dict, np.ndarray]:
    """Scores of probabilities (N, G, G, G) on `split`.

    Returns (metrics: {"f1@t", "iou@t", "f1_unknown@t", "iou_unknown@t", "precision@t", "recall@t" for the
    fixed thresholds and t = "calibrated", "threshold_calibrated", "best_f1_test", "best_threshold_test"},
    curves: {"thresholds", "f1", "iou", "f1_unknown", "iou_unknown"} lists over `sweep`,
    per_sample_f1: (N, len(thresholds) + 1) F1 at the fixed thresholds and the calibrated one).
    """
    ts = np.unique(np.concatenate([sweep, thresholds, [calibrated]]))
    gt = split.target > 0
    c_all = V.sweep_counts(prob_test, gt, ts)
    c_unk = V.sweep_counts(prob_test, gt, ts, mask=split.unknown_mask)
    s_all, s_unk = V.scores_from_counts(c_all), V.scores_from_counts(c_unk)
    idx = {float(t): i for i, t in enumerate(ts)}
    out: dict[str, float] = {}
    for name, t in [(_tkey(t), t) for t in thresholds] + [("calibrated", calibrated)]:
        i = idx[float(t)]
        out[f"f1@{name}"] = float(s_all["f1"][i])
        out[f"iou@{name}"] = float(s_all["iou"][i])
        out[f"precision@{name}"] = float(s_all["precision"][i])
        out[f"recall@{name}"] = float(s_all["recall"][i])
        out[f"f1_unknown@{name}"] = float(s_unk["f1"][i])
        out[f"iou_unknown@{name}"] = float(s_unk["iou"][i])
    out["threshold_calibrated"] = float(calibrated)
    sw = np.array([idx[float(t)] for t in sweep])
    best = int(np.argmax(s_all["f1"][sw]))
    out["best_f1_test"] = float(s_all["f1"][sw][best])              # oracle: threshold picked on test
    out["best_threshold_test"] = float(sweep[best])
    curves = {"thresholds": [float(t) for t in sweep], **{k: s_all[k][sw].tolist() for k in ("f1", "iou")},
              "f1_unknown": s_unk["f1"][sw].tolist(), "iou_unknown": s_unk["iou"][sw].tolist()}
    cols = [idx[float(t)] for t in thresholds] + [idx[float(calibrated)]]
    tp, fp, fn = c_all[:, cols, 0], c_all[:, cols, 1], c_all[:, cols, 2]
    per_sample = np.where(2 * tp + fp + fn > 0, 2 * tp / np.maximum(2 * tp + fp + fn, 1), 1.0)
    return out, curves, per_sample


def score_binary(pred: np.ndarray, split: VoxelSplit, thresholds: list[float], sweep: np.ndarray):
    """A binary prediction (N, G, G, G) scored with the same keys (every threshold gives the same grid,
    so "@calibrated" equals every other threshold and threshold_calibrated is None)."""
    m, curves, per_sample = score_voxels(pred.astype(np.float32), split, thresholds, sweep, 0.5)
    m["threshold_calibrated"] = None
    return m, curves, per_sample


def baselines(split: VoxelSplit) -> dict[str, np.ndarray]:
    """The trivial predictions: the input's occupied voxels, and the same dilated by one voxel."""
    occ = split.partial >= 0.75
    return {"copy": occ, "copy_dilated": V.dilate(occ, 1)}


# ----------------------------------------------------------------------------- point scoring

def score_points(pred: np.ndarray, split: VoxelSplit, tau: float, emd_n: int, dcd_alpha: float, seed: int
                 ) -> tuple[dict, np.ndarray]:
    """Point outputs (N, P', 3) in [0, 1]^3 against split.points: Chamfer (Euclidean, sum of both
    directions), density-aware Chamfer at `dcd_alpha`, F-score@tau, exact EMD on `emd_n` points per
    cloud; per-sample (N, 4) [chamfer, fscore, emd, dcd] (metrics.points has the formulas)."""
    from reconbench.metrics.points import chamfer, density_aware_chamfer, emd, fscore

    rng = np.random.default_rng(seed)
    rows = []
    for p, g in zip(pred, split.points):
        p = p[np.all(np.isfinite(p), 1)]
        if len(p) == 0:
            rows.append((np.nan, 0.0, np.nan, np.nan))
            continue
        n = min(emd_n, len(p), len(g))
        e = emd(p[rng.choice(len(p), n, replace=False)], g[rng.choice(len(g), n, replace=False)])
        rows.append((chamfer(p, g), fscore(p, g, tau)[2], e, density_aware_chamfer(p, g, dcd_alpha)))
    a = np.array(rows, np.float64)
    return {"chamfer": float(np.nanmean(a[:, 0])), f"fscore@{tau:g}": float(a[:, 1].mean()),
            "emd": float(np.nanmean(a[:, 2])), f"dcd@{dcd_alpha:g}": float(np.nanmean(a[:, 3]))}, a


def points_to_grid(points: np.ndarray, G: int) -> np.ndarray:
    """(N, P, 3) points in [0, 1]^3 -> (N, G, G, G) bool occupancy [z, y, x]."""
    return np.stack([D.voxelize_points(p[np.all(np.isfinite(p), 1)], np.zeros(3), 1.0 / G, G) > 0 for p in points])


# ----------------------------------------------------------------------------- real trees

def scan_scenes(scenes_root: Path, source: str) -> list[Path]:
    """The canonical scenes the ingest source `source` (kind `pointcloud`) made of the real scans:
    `<source>` (one file) or `<source>_<scan>` (a folder of scans), each with geometry/points.ply."""
    root = Path(scenes_root)
    found = [p for p in sorted(root.glob(f"{source}*")) if (p.name == source or p.name.startswith(f"{source}_"))
             and (p / "geometry" / "points.ply").is_file()]
    if not found:
        raise FileNotFoundError(f"{root}: no point-cloud scenes of the ingest source {source!r}; add it to "
                                f"ingest.sources (kind pointcloud) or set volumetric.eval.real_trees.enabled: false")
    return found


def read_scan(scene_dir: Path) -> np.ndarray:
    """(N, 3) float64 points of a point-cloud scene; raises ValueError naming the file if unusable."""
    path = scene_dir / "geometry" / "points.ply"
    pts = read_ply_points(path)
    pts = pts[np.all(np.isfinite(pts), 1)]
    if len(pts) < 100:
        raise ValueError(f"{path}: only {len(pts)} finite points; a tree scan needs more")
    return pts


def real_tree_samples(cfg, scenes: list[Path], views: tuple[int, ...] = (0, 6, 12, 18)
                      ) -> tuple[VoxelSplit, list[dict]]:
    """Partial grids of the laser scans seen from ring views `views`, built like the synthetic D3D inputs.

    Each scan is normalised into the unit cube, rotated into the view-aligned frame, reduced to the
    points visible from the camera (open3d hidden-point removal), splatted into a depth image of the
    same camera crop as the synthetic samples, and carved with the same `partial_grid`. The target is
    the voxelised *full* scan, which is itself incomplete (a scanner misses self-occluded parts).
    """
    files = list(scenes)
    d, r = cfg.data, cfg.render
    G, extent = d.grid, d.grid_extent
    pitch, origin = extent / G, D.grid_origin(extent)
    cams = T.ring_cameras(r.n_views, r.view_step_deg, r.distance, r.fov_deg, r.image_size)
    ref = T.window_camera(cams[0], extent, d.depth_size)
    codes, targets, rows = [], [], []
    for f in files:
        pts = D.normalize_scan(read_scan(f), cfg.trees.scale)
        for view in views:
            angle = T.view_angle(cams[view % len(cams)])
            pv = pts @ T.rot_z(-angle).T                              # view-aligned frame
            code, target, n_seen = D.scan_view(pv, ref, origin, pitch, G, d.scan.hpr_factor * r.distance)
            codes.append(code)
            targets.append(target)
            occ = code == D.OCCUPIED
            rows.append({"scan": f.name.removeprefix(f"{cfg.eval.real_trees.source}_"), "view": view, "n_points": len(pts), "n_visible": n_seen,
                         "n_target": int(target.sum()), "n_seen": int((occ & (target > 0)).sum())})
    code = np.stack(codes)
    n = len(code)
    c, s = d.image_channels, d.image_size
    split = VoxelSplit(partial=code.astype(np.float32) / 2, unknown_mask=code == D.UNKNOWN, target=np.stack(targets),
                       image_leafy=np.zeros((n, c, s, s), np.float32), image_leafless=np.zeros((n, c, s, s), np.float32),
                       points=np.zeros((n, d.n_points, 3), np.float32), tree_id=np.arange(n),
                       species=np.array(["real"] * n, object), view=np.array([r_["view"] for r_ in rows]),
                       sample=np.array([f"{r_['scan']}_v{r_['view']:02d}" for r_ in rows], object))
    # a real scan is the scan-like input: runs of either input kind read the same grids
    split = dataclasses.replace(split, partial_scan=split.partial, unknown_mask_scan=split.unknown_mask,
                                target_scan=split.target)
    return split, rows


# ----------------------------------------------------------------------------- main

def evaluate_all(cfg, ctx, progress: bool = True) -> dict:
    """Score every run of cfg.models on the test split (see the module docstring) -> volumetric.json content."""
    from reconbench.families.base import load_model
    from reconbench.families.volumetric.predict import predict

    val, test = load_split(ctx.dataset, "val"), load_split(ctx.dataset, "test")
    meta = read_meta(ctx.dataset)
    thresholds, sweep = list(cfg.eval.thresholds), sweep_grid(cfg)
    G = test.grid
    metrics: dict = {"baselines": {}, "runs": {}}
    curves: dict = {"runs": {}, "baselines": {}}
    per_sample = pd.DataFrame({"sample": test.sample, "tree_id": test.tree_id, "species": test.species,
                               "view": test.view, "n_target": test.target.reshape(len(test), -1).sum(1)})
    preds_for_figure: dict[str, np.ndarray] = {}
    scan_test = test.for_input("scan") if test.partial_scan is not None else None
    # the scan-like input has its own target (the voxelised full scan), so its baselines are kept apart
    for key, suffix, split in (("baselines", "", test), ("baselines_scan", "_scan", scan_test)):
        if split is None:
            continue
        for name, pred in baselines(split).items():
            m, cv, ps = score_binary(pred, split, thresholds, sweep)
            metrics.setdefault(key, {})[name] = m
            curves.setdefault(key, {})[name] = cv
            per_sample[f"{name}{suffix}_f1"] = ps[:, -1]
    for run_name, run in cfg.models.items():
        model = load_model(Path(ctx.models) / run_name, run)
        kind = run.spec.output_kind
        info = {"model": run.model, "loss": run.loss, "image": run.image, "input": run.input, "output": kind,
                "steps": run.train.steps, "batch_size": run.train.batch_size}
        if run.spec.input_kind == "image":   # what the report lists as the encoder's departures from the seed
            info["encoder"] = {"pretrained": False, "base_width": run.options.base_width,
                               "hidden": list(run.options.hidden), "image_size": int(test.image_leafy.shape[-1])}
        test_r, val_r = test.for_input(run.input), val.for_input(run.input)
        train_json = Path(ctx.models) / run_name / "train.json"
        if train_json.is_file():
            tj = json.loads(train_json.read_text())
            info.update({k: tj[k] for k in ("seconds", "samples_per_sec", "final_loss") if k in tj})
            curve = [{"step": h["step"], "val_f1_best": h["f1_best"], "train_f1_best": h["train_f1_best"]}
                     for h in tj.get("val_history") or [] if "train_f1_best" in h and "f1_best" in h]
            if curve:
                info["train_vs_val"] = curve
        pred = predict(model, test_r, batch_size=cfg.eval.batch_size, run=run, progress=progress)
        if kind == "voxel":
            pv = predict(model, val_r, batch_size=cfg.eval.batch_size, run=run, progress=progress)
            t_cal, f1_val = V.calibrate_threshold(pv, val_r.target > 0, sweep)
            m, cv, ps = score_voxels(pred, test_r, thresholds, sweep, t_cal)
            m["f1_val@calibrated"] = f1_val
            for j, t in enumerate(thresholds):
                per_sample[f"{run_name}_f1@{_tkey(t)}"] = ps[:, j]
            per_sample[f"{run_name}_f1@calibrated"] = ps[:, -1]
            if run.input == "render":
                preds_for_figure[run_name] = pred
        else:
            m_pts, a = score_points(pred, test, cfg.eval.fscore_tau, cfg.eval.emd_points, cfg.eval.dcd_alpha, ctx.seed)
            m, cv, ps = score_binary(points_to_grid(pred, G), test, thresholds, sweep)
            m.update(m_pts)
            per_sample[f"{run_name}_chamfer"] = a[:, 0]
            per_sample[f"{run_name}_fscore"] = a[:, 1]
            per_sample[f"{run_name}_emd"] = a[:, 2]
            per_sample[f"{run_name}_dcd"] = a[:, 3]
        metrics["runs"][run_name] = {**info, **m}
        curves["runs"][run_name] = {**cv, **info}
    metrics["occlusion"] = f1_by_occlusion(per_sample, test, cfg)
    diff = dict(meta.get("difficulty", {}))
    occ = test.partial >= 0.75
    gt = test.target > 0
    diff["test_skeleton_seen_share"] = float((occ & gt).sum() / max(1, gt.sum()))
    diff.update({"target": meta.get("target"), "d3d_input": meta.get("d3d_input"), "grid": G,
                 "n_train": int(meta["splits"]["train"]), "n_val": len(val), "n_test": len(test)})
    metrics["difficulty"] = diff
    ctx.eval.mkdir(parents=True, exist_ok=True)
    rt = cfg.eval.real_trees
    if rt.enabled:
        try:
            scans = scan_scenes(ctx.scenes, rt.source)
        except FileNotFoundError as e:   # the source is optional (../shared may be absent): skip the row, say so
            log.warning("sim-to-real row skipped: %s", e)
        else:
            metrics["real_trees"] = evaluate_real_trees(cfg, ctx, metrics, scans, progress)
    with atomic_path(ctx.eval / "per_sample.parquet") as tmp:
        per_sample.to_parquet(tmp, index=False)
    write_json(ctx.eval / "curves.json", curves)
    from reconbench.families.volumetric import figures

    figures.make_figures(metrics, curves, test, preds_for_figure, cfg, ctx.eval / "figures")
    return metrics


def occlusion_of(split: VoxelSplit) -> np.ndarray:
    """(N,) share of each sample's ground-truth voxels that the input does not show as occupied."""
    gt = split.target > 0
    seen = (split.partial >= 0.75) & gt
    return 1.0 - seen.reshape(len(split), -1).sum(1) / np.maximum(1, gt.reshape(len(split), -1).sum(1))


def f1_by_occlusion(per_sample: pd.DataFrame, test: VoxelSplit, cfg, n_bins: int = 3) -> dict:
    """Mean per-sample F1 at the calibrated threshold of each rendered-input voxel run (and the copy
    baseline) in `n_bins` occlusion bins of equal sample count (quantiles of `occlusion_of`).

    -> {"edges": bin edges (n_bins + 1), "n": samples per bin, "runs": {name: [F1 per bin]}}
    """
    occ = occlusion_of(test)
    edges = np.quantile(occ, np.linspace(0, 1, n_bins + 1))
    b = np.clip(np.searchsorted(edges, occ, side="right") - 1, 0, n_bins - 1)
    cols = {name: f"{name}_f1@calibrated" for name, run in cfg.models.items()
            if run.input == "render" and f"{name}_f1@calibrated" in per_sample}
    cols["baseline: copy"] = "copy_f1"
    return {"edges": edges.tolist(), "n": np.bincount(b, minlength=n_bins).tolist(),
            "runs": {name: [float(per_sample[c].to_numpy()[b == k].mean()) if (b == k).any() else None
                            for k in range(n_bins)] for name, c in cols.items()}}


def evaluate_real_trees(cfg, ctx, metrics: dict, scans: list[Path], progress: bool = True) -> dict:
    """The sim-to-real rows: each run of `eval.real_trees.runs` (trained on synthetic trees only) completing the
    laser scans at its threshold calibrated on the synthetic validation split; the trivial baselines; and
    `best_run`, the run with the highest F1 at its calibrated threshold."""
    from reconbench.families.base import load_model
    from reconbench.families.volumetric.predict import predict

    rt = cfg.eval.real_trees
    split, rows = real_tree_samples(cfg, scans)
    thresholds, sweep = list(cfg.eval.thresholds), sweep_grid(cfg)
    df = pd.DataFrame(rows)
    runs = {}
    for name in rt.runs:
        run = cfg.models[name]
        model = load_model(Path(ctx.models) / name, run)
        t_cal = metrics["runs"][name]["threshold_calibrated"]
        pred = predict(model, split, batch_size=cfg.eval.batch_size, run=run, progress=progress)
        m, _, ps = score_voxels(pred, split, thresholds, sweep, t_cal)
        runs[name] = {"model": run.model, "loss": run.loss, "input": run.input, "steps": run.train.steps, **m}
        df[f"{name}_f1@calibrated"] = ps[:, -1]
    base = {name: score_binary(p, split, thresholds, sweep)[0] for name, p in baselines(split).items()}
    with atomic_path(ctx.eval / "real_trees.parquet") as tmp:
        df.to_parquet(tmp, index=False)
    gt = split.target > 0
    best = max(runs, key=lambda n: runs[n]["f1@calibrated"])
    best_base = max(base, key=lambda n: base[n]["f1@calibrated"])
    return {"runs": runs, "best_run": best, "best_f1@calibrated": runs[best]["f1@calibrated"],
            "best_baseline": best_base, "best_baseline_f1": base[best_base]["f1@calibrated"],
            "n_samples": len(split), "n_scans": int(df.scan.nunique()),
            "skeleton_seen_share": float(((split.partial >= 0.75) & gt).sum() / max(1, gt.sum())),
            "threshold_from": "synthetic validation split", "baselines": base,
            "note": "target = the voxelised full scan, itself incomplete (self-occluded parts are missing)"}
