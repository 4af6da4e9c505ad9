"""evaluate@mvs: score every model run on the test split, the real scenes and the stereo pair.

Per run (cfg.models):
- depth maps of every sample (predict.predict), scored per view against GT depth
  (reconbench.metrics.depth: AbsRel, MAE, share within absolute thresholds);
- per scene, the depth maps fused into a point cloud (fusion.fuse), written to
  data/eval/mvs/fused/<run>/<scene>.ply and scored DTU-style against ground-truth surface points:
  points sampled from the scene mesh, kept where some view's GT depth sees them (the tabletop's
  underside and hidden faces are no more ground truth than DTU's unscanned parts); by DTU's procedure
  the fused cloud is thinned greedily by radius `eval.spacing` and the GT left as is (`eval.thinning:
  grid` thins both to a grid instead), distances >= `eval.outlier_cut` excluded; F-score at `eval.fscore_tau`
  (d < tau);
- real scenes (no GT geometry): the same distances against the points triangulated from the GT
  cameras (dataset points/<scene>.ply); `acc` = fused -> triangulated, `comp` = triangulated -> fused,
  with spacing and outlier cut in pixel footprints of the scene (median depth / focal length);
- the stereo pair: predicted depth -> disparity, end-point error and bad-pixel rates in original pixels;
- seconds per depth map and peak process memory from bench.measure_run (a fresh subprocess per run).

Returns the metrics dict for reports/metrics/mvs.json; per-view rows go to data/eval/mvs/per_view.parquet,
figures to data/eval/mvs/figures/.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from reconbench.atomic import atomic_path, write_json
from reconbench.config import params_hash
from reconbench.families.mvs import fusion
from reconbench.families.mvs.config import FusionConfig, MVSConfig
from reconbench.families.mvs.data import MVSBatchArrays, list_splits, load_samples, scene_views
from reconbench.families.mvs.dataset import visibility
from reconbench.geometry import sample_mesh_surface, scale_intrinsics
from reconbench.metrics import depth as dm
from reconbench.metrics import points as pm
from reconbench.scene import read_ply_points, write_ply

log = logging.getLogger("reconbench.mvs.evaluate")


# ----------------------------------------------------------------------------- what the report reads

def curve_config_hash(cfg: MVSConfig, run_name: str) -> str:
    """Hash of what a curve depends on: the tabletop data, dataset, fusion and eval settings, the run's
    model and options and the baseline's options (not the run's step budget). evaluate@mvs writes it per
    learned run (`curve_hash`) and the report warns when it differs from the measured curve's."""
    def options(run) -> dict:   # parsed, defaults filled in: an option spelt out at its default is no change
        return dataclasses.asdict(run.options)

    base = [r for r in cfg.models.values() if r.model == "plane_sweep"]
    run = cfg.models[run_name]
    return params_hash({"tabletop": dataclasses.asdict(cfg.tabletop), "data": dataclasses.asdict(cfg.data),
                        "fusion": dataclasses.asdict(cfg.fusion),
                        "eval": {k: getattr(cfg.eval, k) for k in ("spacing", "thinning", "outlier_cut", "fscore_tau",
                                                                  "gt_points", "gt_visibility_tol")},
                        "model": run.model, "options": options(run),
                        "baseline": options(base[0]) if base else None})


def run_record(cfg: MVSConfig, run_name: str) -> dict:
    """What the report needs of a learned run's settings and cannot recompute from metrics: its learning
    rate and its training-budget curve's settings hash ({} for a run that does not learn)."""
    run = cfg.models[run_name]
    return {"lr": run.train.lr, "curve_hash": curve_config_hash(cfg, run_name)} if run.learned else {}


# ----------------------------------------------------------------------------- ground truth

def visible_mesh_points(mesh_path: Path, views: dict[str, np.ndarray], n: int, tol: float, seed: int = 0) -> np.ndarray:
    """`n` points sampled on the mesh, kept if at least one view's GT depth sees them -> (P, 3)."""
    import open3d as o3d

    mesh = o3d.io.read_triangle_mesh(str(mesh_path))
    if len(mesh.triangles) == 0:
        raise FileNotFoundError(f"{mesh_path}: missing or empty mesh; re-run ingest for this scene")
    pts = sample_mesh_surface(np.asarray(mesh.vertices), np.asarray(mesh.triangles), n, seed)
    H, W = views["depth_gt"].shape[-2:]
    vis = visibility(pts, views["intrinsics"].astype(np.float64), views["extrinsics"].astype(np.float64), (H, W),
                     views["depth_gt"], tol=tol)
    return pts[vis.any(axis=0)]


def neighbor_positions(views: dict[str, np.ndarray]) -> np.ndarray:
    """The manifest's neighbour view ids -> positions in `views` (-1 where that view has no sample)."""
    pos = {int(v): i for i, v in enumerate(views["view"])}
    return np.vectorize(lambda v: pos.get(int(v), -1), otypes=[np.int64])(views["neighbors"]) if views[
        "neighbors"].size else views["neighbors"]


def pixel_footprint(views: dict[str, np.ndarray], depth: np.ndarray) -> float:
    """Median over views of (median predicted depth / focal length): metres per pixel in this scene."""
    f = views["intrinsics"][:, 0, 0]
    med = np.array([np.nanmedian(d) if np.isfinite(d).any() else np.nan for d in depth])
    return float(np.nanmedian(med / f))


# ----------------------------------------------------------------------------- scoring

def score_cloud(points: np.ndarray, gt: np.ndarray, spacing: float, cut: float, tau: float,
                thinning: str = "radius", extra_cuts: tuple[float, ...] = ()) -> dict:
    """DTU acc / comp / overall and F-score of a fused cloud, on the clouds `metrics.points.prepare_clouds`
    gives (default: the fused cloud radius-thinned, GT as is); NaN (and a warning) if it is empty. With
    `extra_cuts`, also `by_cut` = {cut_key(c): {acc, comp, overall}} on the same thinned clouds."""
    nan = float("nan")
    if len(points) == 0:
        log.warning("empty fused cloud: point metrics are missing (reported as null)")
        out = {"acc": nan, "comp": nan, "overall": nan, "fscore": 0.0, "precision": 0.0, "recall": 0.0, "points": 0}
        if extra_cuts:
            out["by_cut"] = {cut_key(c): {"acc": nan, "comp": nan, "overall": nan} for c in extra_cuts}
        return out
    pred, gt = pm.prepare_clouds(points, gt, spacing, thinning)
    d_acc, d_comp = pm.nearest_distances(pred, gt), pm.nearest_distances(gt, pred)   # once for every cut and tau
    acc, comp, overall = pm.cut_means(d_acc, d_comp, cut)
    p, r, f = pm.fscore_of(d_acc, d_comp, tau)
    out = {"acc": acc, "comp": comp, "overall": overall, "fscore": f, "precision": p, "recall": r,
           "points": int(len(points))}
    if extra_cuts:
        out["by_cut"] = {cut_key(c): dict(zip(("acc", "comp", "overall"), pm.cut_means(d_acc, d_comp, c)))
                         for c in extra_cuts}
    return out


def depth_rows(run: str, split: str, arrays: MVSBatchArrays, depth: np.ndarray, conf: np.ndarray,
               thresholds: list[float]) -> list[dict]:
    rows = []
    for i in range(len(arrays)):
        if not np.isfinite(arrays.depth_gt[i]).any():
            continue
        m = dm.depth_metrics(depth[i], arrays.depth_gt[i], thresholds, min_depth=float(arrays.depth_min[i]),
                             max_depth=float(arrays.depth_max[i]))
        rows.append({"run": run, "split": split, "scene": arrays.scene[i], "view": int(arrays.ref_view[i]),
                     "mean_confidence": float(np.mean(conf[i])), **m})
    return rows


def fuse_scene(views: dict, depth: np.ndarray, conf: np.ndarray, fc: FusionConfig) -> fusion.FusedCloud:
    return fusion.fuse(depth, conf, views["images"], views["intrinsics"].astype(np.float64),
                       views["extrinsics"].astype(np.float64), neighbor_positions(views), fc.min_consistent,
                       fc.reproj_px, fc.rel_depth, fc.min_confidence, fc.neighbors)


# ----------------------------------------------------------------------------- rendering

def render_points(points: np.ndarray, colors: np.ndarray, K: np.ndarray, E: np.ndarray, H: int, W: int,
                  radius: int = 1, background: float = 1.0) -> np.ndarray:
    """Splat coloured points (P, 3), colors (P, 3) in [0,1] into a pinhole view -> (H, W, 3) uint8.

    Each point covers a (2 radius + 1)^2 pixel square; the nearest point wins (z-buffer by sorting).
    """
    img = np.full((H, W, 3), background, np.float32)
    if len(points) == 0:
        return (img * 255).astype(np.uint8)
    uv, z = fusion.project(points, K, E)
    ok = (z > 0) & np.isfinite(uv).all(axis=1)
    uv, z, col = uv[ok], z[ok], colors[ok]
    order = np.argsort(-z)  # far first, so nearer points overwrite them
    uv, col = uv[order], col[order]
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            u = np.round(uv[:, 0]).astype(np.int64) + dx
            v = np.round(uv[:, 1]).astype(np.int64) + dy
            inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
            img[v[inside], u[inside]] = col[inside]  # numpy assigns in order: the last (nearest) wins
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def render_camera(views: dict, scale: float) -> tuple[np.ndarray, np.ndarray, int, int]:
    """A middle view of the scene, its intrinsics scaled by `scale` -> (K, E, H, W)."""
    i = len(views["view"]) // 2
    H, W = views["images"].shape[-2:]
    K = scale_intrinsics(views["intrinsics"][i], scale, scale)
    return K, views["extrinsics"][i].astype(np.float64), int(H * scale), int(W * scale)


def orbit(E: np.ndarray, pivot: np.ndarray, angle_deg: float) -> np.ndarray:
    """The camera E (4, 4) world-to-camera, swung by `angle_deg` about the line through `pivot` (3,)
    parallel to its own y (image-down) axis: a side view of what it sees."""
    R, t = E[:3, :3], E[:3, 3]
    a = R[1] / np.linalg.norm(R[1])
    th = np.radians(angle_deg)
    A = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    Q = np.eye(3) + np.sin(th) * A + (1 - np.cos(th)) * A @ A   # Rodrigues
    c = -R.T @ t
    c2 = pivot + Q @ (c - pivot)
    out = np.eye(4)
    out[:3, :3] = R @ Q.T
    out[:3, 3] = -out[:3, :3] @ c2
    return out


def render_cloud(cloud: fusion.FusedCloud, views: dict, scale: float, angle_deg: float = 25.0) -> np.ndarray:
    """The fused cloud seen from a middle view and from that view swung by `angle_deg`, side by side."""
    K, E, H, W = render_camera(views, scale)
    front = render_points(cloud.points, cloud.colors, K, E, H, W, radius=1)
    if len(cloud.points) == 0:
        return np.concatenate([front, front], axis=1)
    side = render_points(cloud.points, cloud.colors, K, orbit(E, np.median(cloud.points, axis=0), angle_deg), H, W,
                         radius=1)
    return np.concatenate([front, np.full((H, 4, 3), 128, np.uint8), side], axis=1)


def save_png(path: Path, rgb: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(rgb).save(tmp, format="PNG")


def depth_figure(path: Path, title: str, image: np.ndarray, gt: np.ndarray, preds: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """Rows = runs; columns: reference image, GT depth, predicted depth, |error|, confidence."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    finite = gt[np.isfinite(gt)]
    vmin, vmax = (np.percentile(finite, [2, 98]) if finite.size else (0, 1))
    n = len(preds)
    fig, axes = plt.subplots(n, 5, figsize=(13, 2.3 * n + 0.4), squeeze=False)
    for r, (run, (d, c)) in enumerate(preds.items()):
        err = np.abs(d - gt)
        panels = [(image.transpose(1, 2, 0), None, None, "reference"), (gt, vmin, vmax, "GT depth"),
                  (d, vmin, vmax, f"{run} depth"), (err, 0, 0.02, "|error| (0-2 cm)"), (c, 0, 1, "confidence")]
        for k, (a, lo, hi, name) in enumerate(panels):
            ax = axes[r, k]
            ax.imshow(a, vmin=lo, vmax=hi, cmap=None if a.ndim == 3 else ("magma" if k == 3 else "viridis"))
            ax.set_title(name, fontsize=8)
            ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)


# ----------------------------------------------------------------------------- the stage

def evaluate_all(cfg: MVSConfig, ctx, progress: bool = True, bench: bool = True) -> dict:
    """Evaluate every run of cfg.models; returns the reports/metrics/mvs.json dict (see module doc)."""
    from reconbench.families.base import model_for_eval
    from reconbench.families.mvs.predict import predict

    ec, fc = cfg.eval, cfg.fusion
    splits = list_splits(ctx.dataset)
    if "test" not in splits:
        raise FileNotFoundError(f"{ctx.dataset}: no test split; run dataset@mvs")
    out_dir = Path(ctx.eval)
    fig_dir = out_dir / "figures"
    loaded = {s: load_samples(ctx.dataset, s) for s in splits if s not in ("train", "val")}
    gt_points: dict[str, np.ndarray] = {}
    for s, info in splits.items():
        if info["kind"] == "synthetic" and s == "test":
            for scene in loaded[s].scenes():
                mesh = Path(ctx.scenes) / scene / "geometry" / "mesh.ply"
                gt_points[scene] = visible_mesh_points(mesh, scene_views(loaded[s], scene), ec.gt_points,
                                                       ec.gt_visibility_tol, seed=int(ctx.seed))
        elif info["kind"] == "real":
            p = Path(ctx.dataset) / "points" / f"{s}.ply"
            gt_points[s] = read_ply_points(p) if p.is_file() else np.zeros((0, 3))
    metrics: dict[str, dict] = {}
    per_view: list[dict] = []
    predictions: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}
    for run_name, run in tqdm(list(cfg.models.items()), desc="evaluate mvs runs", disable=not progress):
        model = model_for_eval(run, Path(ctx.models) / run_name)
        res: dict = {"model": run.model, "options": dataclasses.asdict(run.options), **run_record(cfg, run_name),
                     "scenes": {}}
        predictions[run_name] = {}
        for split, arrays in loaded.items():
            kind = splits[split]["kind"]
            depth, conf = predict(model, arrays, batch_size=ec.batch_size, on_bad="skip", progress=progress)
            predictions[run_name][split] = (depth, conf)
            with atomic_path(out_dir / "predictions" / run_name / f"{split}.npz") as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, depth=depth.astype(np.float32), confidence=conf.astype(np.float32))
            if kind == "stereo":
                res["scenes"][split] = stereo_metrics(arrays, depth, splits[split].get("orig_scale", 1.0))
                continue
            rows = depth_rows(run_name, split, arrays, depth, conf, ec.depth_thresholds)
            per_view += rows
            for scene in arrays.scenes():
                views = scene_views(arrays, scene)
                idx = views["index"]
                cloud = fuse_scene(views, depth[idx], conf[idx], fc)
                write_ply(out_dir / "fused" / run_name / f"{scene}.ply", cloud.points, cloud.colors)
                save_png(fig_dir / f"fused_{run_name}_{scene}.png", render_cloud(cloud, views, ec.render_scale))
                if kind == "synthetic":
                    s = score_cloud(cloud.points, gt_points[scene], ec.spacing, ec.outlier_cut, ec.fscore_tau,
                                    ec.thinning, tuple(ec.cut_sensitivity))
                else:
                    fp = pixel_footprint(views, depth[idx])
                    s = score_cloud(cloud.points, gt_points.get(scene, np.zeros((0, 3))), ec.real_spacing_px * fp,
                                    ec.real_outlier_px * fp, ec.real_tau_px * fp, ec.thinning) if len(gt_points.get(scene, [])) else {}
                    s["pixel_footprint_m"] = fp
                scene_rows = [r for r in rows if r["scene"] == scene]
                if scene_rows:
                    s.update(dm.mean_over_images([_numeric(r) for r in scene_rows]))
                s["kept_share"] = float(cloud.per_view_kept.mean())
                res["scenes"][scene] = s
        test_scenes = loaded["test"].scenes()
        for k in ("acc", "comp", "overall", "fscore", "precision", "recall"):
            res[k] = _finite_mean([res["scenes"][sc].get(k, np.nan) for sc in test_scenes])
        per = [res["scenes"][sc]["by_cut"] for sc in test_scenes if "by_cut" in res["scenes"][sc]]
        res["by_cut"] = {cut_key(c): {k: _finite_mean([p[cut_key(c)][k] for p in per]) for k in ("acc", "comp", "overall")}
                         for c in ec.cut_sensitivity}
        test_rows = [r for r in per_view if r["run"] == run_name and r["split"] == "test"]
        agg = dm.mean_over_images([_numeric(r) for r in test_rows])
        for k in ("abs_rel", "mae", "coverage", *[f"within_{t * 1000:g}mm" for t in ec.depth_thresholds]):
            res[k] = agg.get(k, float("nan"))
        if bench:
            from reconbench.families.mvs.bench import measure_run

            b = measure_run(run, ec.bench_height, ec.bench_width, cfg.data.n_src + 1, runs=ec.bench_runs,
                            threads=ec.bench_threads)
            res.update(sec_per_view=b["sec_per_view"], peak_mem_mb=b["peak_mem_mb"],
                       forward_mem_mb=b["forward_mem_mb"], bench={k: b[k] for k in ("height", "width", "views",
                                                                                     "threads", "parameters")})
            if run.model == "mvsnet" and run.options.feature_scale != 1:
                # "equal final resolution" (the seed's CasMVSNet claim): the same MVSNet with its cost
                # volume at full resolution, as CasMVSNet's last stage; weights do not change time or memory
                full = dataclasses.replace(run, options=dataclasses.replace(run.options, feature_scale=1))
                f = measure_run(full, ec.bench_height, ec.bench_width, cfg.data.n_src + 1, runs=ec.bench_runs,
                                threads=ec.bench_threads)
                res["full_res_bench"] = {k: f[k] for k in ("sec_per_view", "peak_mem_mb", "forward_mem_mb")}
        if not run.learned and "val" in splits:
            res["val"] = baseline_val_errors(model, ctx.dataset, ec.batch_size)
        train_json = Path(ctx.models) / run_name / "train.json"
        if train_json.is_file():
            t = json.loads(train_json.read_text())
            res["train"] = {"steps": t.get("steps"), "seconds": t.get("seconds"), "val_history": t.get("val_history", [])}
        metrics[run_name] = res
    _figures(cfg, loaded, predictions, fig_dir)
    with atomic_path(out_dir / "per_view.parquet") as tmp:
        pd.DataFrame(per_view).to_parquet(tmp)
    write_json(out_dir / "metrics.json", metrics)
    return metrics


def cut_key(cut: float) -> str:
    """The key of an outlier cut in `by_cut` (millimetres): 0.02 -> '20mm'."""
    return f"{cut * 1000:g}mm"


def _finite_mean(vals: list[float]) -> float:
    vals = [v for v in vals if np.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def baseline_val_errors(model, dataset_dir: Path, batch_size: int) -> dict[str, float]:
    """An untrained model's errors on the validation samples the training loop validates on (`val_picks`:
    up to train.VAL_SAMPLES spread over the val split; pooled MAE / AbsRel as train.depth_errors computes
    them), so the report can say at which step each learned model's validation curve crosses the baseline."""
    from reconbench.families.mvs.predict import predict
    from reconbench.families.mvs.train import depth_errors

    val = load_samples(dataset_dir, "val")
    val = val.select(val_picks(len(val)))
    depth, _ = predict(model, val, batch_size=batch_size, on_bad="skip")
    return depth_errors(depth, val.depth_gt, val.depth_min, val.depth_max)


def val_picks(n: int) -> np.ndarray:
    """The indices of the val samples train.hooks validates on: up to VAL_SAMPLES spread evenly over n.

    >>> val_picks(20).tolist(), val_picks(3).tolist()
    ([0, 3, 5, 8, 11, 14, 16, 19], [0, 1, 2])
    """
    from reconbench.families.mvs.train import VAL_SAMPLES

    # the same expression as train.hooks (left there: train.py's source is part of the training fingerprint)
    return np.unique(np.linspace(0, n - 1, min(VAL_SAMPLES, n)).round().astype(int))


def _numeric(row: dict) -> dict[str, float]:
    return {k: v for k, v in row.items() if isinstance(v, float) and k != "view"}


def stereo_metrics(arrays: MVSBatchArrays, depth: np.ndarray, orig_scale: float) -> dict[str, float]:
    """EPE and bad-pixel rates of the predicted disparity (disp_scale / depth), in original pixels."""
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = arrays.disp_scale[:, None, None] / depth
        gt = arrays.disp_scale[:, None, None] / arrays.depth_gt
    # thresholds are in original pixels: compare in stored pixels scaled back by orig_scale
    m = dm.disparity_metrics(pred / orig_scale, gt / orig_scale, bad_thresholds=(1.0, 2.0, 4.0))
    return {**m, "resolution_scale": orig_scale}


def _figures(cfg: MVSConfig, loaded: dict, predictions: dict, fig_dir: Path) -> None:
    """Depth figures for a few test views (all runs side by side)."""
    test = loaded["test"]
    n = len(test)
    picks = np.linspace(0, n - 1, min(cfg.eval.figure_views, n)).astype(int) if n else []
    for i in picks:
        preds = {run: (p["test"][0][i], p["test"][1][i]) for run, p in predictions.items()}
        depth_figure(fig_dir / f"depth_{test.scene[i]}_view{int(test.ref_view[i]):02d}.png",
                     f"{test.scene[i]} view {int(test.ref_view[i])}", test.images[i, 0], test.depth_gt[i], preds)
