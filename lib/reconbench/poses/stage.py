"""The `poses` stage: SfM for every canonical scene, scored where ground truth exists.

Per scene it writes, atomically, `out_root/<scene>/`:
    cameras.parquet  estimated cameras (source "sfm"), view indices of the scene's images;
                     unregistered views are absent (no file when nothing registered)
    sparse.ply       sparse SfM points with RGB colours
    pairs.parquet    per view pair: i, j, rot_err_deg, trans_err_deg (scenes with GT cameras)
    centers.parquet  per view: GT centre and Sim(3)-aligned estimated centre (for the report figure)
    log.txt          options, timings, per-view diagnosis, failure reason
    result.json      the scene's metrics and the input hash that makes it reusable
A scene whose result.json holds the same input hash (images, ground truth, scene.json, config,
pycolmap version) is reused without re-running SfM.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pycolmap
from tqdm import tqdm

from reconbench import scene_views
from reconbench.atomic import atomic_dir, scratch_dir
from reconbench.poses.config import PosesConfig
from reconbench.geometry import apply_sim3
from reconbench.poses.score import align_to_gt, score_cameras
from reconbench.poses.sfm import SfmResult, run_sfm
from reconbench.scene import Camera, Scene, list_scenes, write_cameras, write_ply

log = logging.getLogger("reconbench.poses")

# Bump when a change here alters results, so cached scene results are recomputed.
RESULT_VERSION = 6


class PosesStageError(RuntimeError):
    """The stage as a whole failed (too few views registered over the scenes with ground truth)."""


def write_pairs(path: Path, pairs: np.ndarray) -> None:
    """pairs.parquet from the (P, 4) table (i, j, rot_err_deg, trans_err_deg); inf = unregistered view."""
    pq.write_table(pa.table({"i": pairs[:, 0].astype(np.int32), "j": pairs[:, 1].astype(np.int32),
                             "rot_err_deg": pairs[:, 2], "trans_err_deg": pairs[:, 3]}), path)


def write_centers(path: Path, gt: list[Camera], est: dict[int, Camera]) -> None:
    """centers.parquet: per GT view, its centre and the Sim(3)-aligned estimated centre (null if unregistered)."""
    gt = sorted(gt, key=lambda c: c.view)
    sim = align_to_gt(gt, [est.get(c.view) for c in gt])
    aligned = [None if sim is None or c.view not in est else apply_sim3(*sim, est[c.view].center[None])[0].tolist()
               for c in gt]
    pq.write_table(pa.table({"view": pa.array([c.view for c in gt], pa.int32()),
                             "gt": pa.array([c.center.tolist() for c in gt], pa.list_(pa.float64(), 3)),
                             "est_aligned": pa.array(aligned, pa.list_(pa.float64(), 3))}), path)


def input_hash(scene: Scene, cfg: PosesConfig) -> str:
    """sha256 over the scene's images, ground truth, scene.json, the config and the pycolmap version."""
    h = hashlib.sha256()
    h.update(json.dumps({"cfg": dataclasses.asdict(cfg), "pycolmap": pycolmap.__version__,
                         "version": RESULT_VERSION}, sort_keys=True).encode())
    files = scene.image_paths() + [scene.root / "scene.json", scene.root / "cameras.parquet"]
    for p in files:
        if p.exists():
            h.update(p.name.encode())
            h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def skip_reason(scene: Scene, cfg: PosesConfig) -> str | None:
    n = len(scene.image_paths())
    if scene.info.extra.get("run_sfm", True) is False:
        return "scene.json extra.run_sfm is false"
    if n < cfg.min_images:
        return f"{n} image(s); SfM needs at least {cfg.min_images} (poses.min_images)"
    return None


def known_intrinsics(scene: Scene, gt: list[Camera]) -> tuple[dict[int, Camera], bool]:
    """Known intrinsics per view and whether they are exact.

    Ground-truth cameras are exact, and so is a user calibration of an `images` source (scene.json
    extra["calibration"]: fx fy cx cy dist width height, at the ingested image size). Otherwise
    focal lengths from scene.json `extra` are approximate priors (principal point at the image
    centre): per view `extra["views"][k]["focal_px_prior"]` (the images reader's EXIF focal), else
    one `extra["focal_px"]` for all views.
    """
    if gt:
        return {c.view: c for c in gt}, True
    from PIL import Image

    calib = scene.info.extra.get("calibration")
    out = {}
    if isinstance(calib, dict):
        for k, p in enumerate(scene.image_paths()):
            w, h = Image.open(p).size
            if (w, h) != (calib["width"], calib["height"]):
                raise ValueError(f"{scene.root}/scene.json: calibration is for {calib['width']}x{calib['height']} "
                                 f"images but {p.name} is {w}x{h}; calibrate at one image size or re-run ingest")
            out[k] = Camera(k, w, h, calib["fx"], calib["fy"], calib["cx"], calib["cy"], np.eye(3), np.zeros(3),
                            dist=tuple(calib.get("dist") or ()))
        return out, True
    records = scene.info.extra.get("views") or []
    for k, p in enumerate(scene.image_paths()):
        rec = records[k] if k < len(records) and isinstance(records[k], dict) else {}
        focal = rec.get("focal_px_prior") or scene.info.extra.get("focal_px")
        if focal:
            w, h = Image.open(p).size
            out[k] = Camera(k, w, h, float(focal), float(focal), (w - 1) / 2, (h - 1) / 2, np.eye(3), np.zeros(3))
    return out, False


def uncalibrated_priors(scene: Scene) -> dict[int, Camera]:
    """Intrinsics a user without a calibration would have: EXIF / scene.json focal priors only."""
    if isinstance(scene.info.extra.get("calibration"), dict):
        return {}
    return known_intrinsics(scene, [])[0]


def scene_metrics(scene: Scene, res: SfmResult, gt: list[Camera], cfg: PosesConfig) -> tuple[dict, np.ndarray | None]:
    """The scene's metrics dict (see module docstring of reconbench.poses) and its pair table."""
    n = len(scene.image_paths())
    ratio = len(res.cameras) / n
    m: dict = {"registered_ratio": ratio, "num_images": n, "num_registered": len(res.cameras),
               "num_points": int(len(res.points)), "reproj_err_px": res.reproj_err_px,
               "sec_per_image": res.seconds.get("total", float("nan")) / n,
               "sfm_s": res.seconds.get("total", 0.0),
               "seconds": {k: float(v) for k, v in res.seconds.items()}}  # extract / match / map / final_ba / total
    pairs = None
    if gt:
        if len(gt) != n or sorted(c.view for c in gt) != list(range(n)):
            raise ValueError(f"{scene.root}/cameras.parquet: has views {sorted(c.view for c in gt)} but the scene "
                             f"has {n} images; ground truth must give one camera per image (re-run ingest)")
        by_view = {c.view: c for c in gt}
        gt_sorted = [by_view[k] for k in range(n)]
        gm, pairs = score_cameras(gt_sorted, [res.cameras.get(k) for k in range(n)])
        m.update(gm)
    ok = bool(res.cameras) and ratio >= cfg.min_registered_ratio
    m["status"] = "ok" if ok else "failed"
    m["num_gated"] = res.num_gated
    if res.reason:
        m["reason"] = res.reason
    elif not ok:
        m["reason"] = f"only {len(res.cameras)}/{n} registered"
    if not ok and res.cameras:
        m["reason"] += (f"; fewer than {cfg.min_registered_ratio:.0%} of the views posed: scene failed, its "
                        f"{len(res.cameras)} partial poses are in partial/ and not used downstream")
    return m, pairs


def process_scene(scene: Scene, cfg: PosesConfig, out_dir: Path) -> dict:
    """SfM + scoring of one scene, written atomically to out_dir; returns its metrics (never raises
    for SfM failures: those become status "failed" with a reason)."""
    t0 = time.perf_counter()
    key = input_hash(scene, cfg)
    cached = out_dir / "result.json"
    if cached.is_file():
        try:
            old = json.loads(cached.read_text())
            if old.get("input_hash") == key:
                log.info("%s: inputs unchanged, reusing %s", scene.name, out_dir)
                return old["metrics"]
        except (json.JSONDecodeError, KeyError):
            pass  # unreadable cache: recompute
    lines: list[str] = [f"scene {scene.name}: {len(scene.image_paths())} images", f"config {dataclasses.asdict(cfg)}",
                        f"pycolmap {pycolmap.__version__}"]
    reason = skip_reason(scene, cfg)
    crashed = False
    with atomic_dir(out_dir) as tmp:
        if reason:
            metrics = {"status": "skipped", "reason": reason, "num_images": len(scene.image_paths())}
        else:
            gt = [c for c in scene.cameras() if c.source == "gt"]
            priors, exact = known_intrinsics(scene, gt) if cfg.intrinsics_prior != "none" else ({}, False)
            names = [p.name for p in scene.image_paths()]
            # beside the output, PID-named: a stage killed mid-SfM leaves nothing the next run keeps
            with scratch_dir(out_dir) as work:
                res, crashed = _sfm(scene, names, cfg, priors, exact, lines, Path(work) / "main")
                metrics, pairs = scene_metrics(scene, res, gt, cfg)
                if gt and cfg.uncalibrated:
                    metrics["uncalibrated"] = uncalibrated_metrics(scene, names, gt, cfg, priors, exact, metrics,
                                                                   lines, Path(work))
            if res.cameras:
                # a failed scene's partial poses are kept for inspection under partial/, where no
                # downstream reader looks (they read <scene>/cameras.parquet and sparse.ply)
                dst = tmp if metrics["status"] == "ok" else tmp / "partial"
                dst.mkdir(exist_ok=True)
                write_cameras(dst / "cameras.parquet", [res.cameras[k] for k in sorted(res.cameras)])
                write_ply(dst / "sparse.ply", res.points, res.colors)
                if dst != tmp:
                    lines.append(f"partial poses of {len(res.cameras)} view(s) kept in partial/ (not used downstream)")
            if pairs is not None:
                write_pairs(tmp / "pairs.parquet", pairs)
                write_centers(tmp / "centers.parquet", gt, res.cameras)
        metrics["overhead_s"] = time.perf_counter() - t0 - metrics.get("sfm_s", 0.0)
        lines.append(f"status {metrics['status']}" + (f": {metrics['reason']}" if "reason" in metrics else ""))
        lines.append("metrics " + json.dumps(metrics, sort_keys=True, default=str))
        (tmp / "log.txt").write_text("\n".join(lines) + "\n")
        # a crash may be transient (memory, a killed worker): never reuse it
        (tmp / "result.json").write_text(json.dumps({"input_hash": None if crashed else key,
                                                     "metrics": _clean(metrics)}, indent=2, sort_keys=True) + "\n")
    return _clean(metrics)


def _clean(m: dict) -> dict:
    """JSON-safe copy: NaN / inf become None (as in atomic.write_json), nested dicts too."""
    return {k: _clean(v) if isinstance(v, dict) else (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in m.items()}


UNCALIBRATED_KEYS = ("auc@5", "auc@10", "auc@20", "center_err_median_m", "registered_ratio")


def _sfm(scene: Scene, names: list[str], cfg: PosesConfig, priors: dict[int, Camera], exact: bool,
         lines: list[str], work: Path, reuse_db: Path | None = None) -> tuple[SfmResult, bool]:
    """run_sfm in the new scratch folder `work`; a crash becomes a result with a reason (and crashed=True)."""
    try:
        work.mkdir(parents=True)
        return run_sfm(scene.root / "images", names, work, cfg, priors, exact,
                       log=lambda s: (lines.append(s), log.info("%s: %s", scene.name, s)), reuse_db=reuse_db), False
    except Exception as e:  # pycolmap raises RuntimeError on unreadable images and the like
        log.exception("%s: SfM crashed", scene.name)
        return SfmResult(num_images=len(names), reason=f"SfM raised {type(e).__name__}: {e}"), True


def uncalibrated_metrics(scene: Scene, names: list[str], gt: list[Camera], cfg: PosesConfig,
                         priors: dict[int, Camera], exact: bool, metrics: dict, lines: list[str], work: Path) -> dict:
    """Scores of a run that does not see ground-truth K: {auc@5, auc@10, auc@20, center_err_median_m,
    registered_ratio, sec_per_image}. The main run's when it saw no exact intrinsics, else a second run
    with EXIF focal priors only (self-calibration with the final BA of `sfm.refine_intrinsics`), reusing the
    main run's features and raw matches (`work/main/database.db`)."""
    if not (priors and exact and cfg.intrinsics_prior != "none"):
        return {k: metrics.get(k) for k in UNCALIBRATED_KEYS + ("sec_per_image",)}
    u_priors = uncalibrated_priors(scene)
    u_cfg = dataclasses.replace(cfg, intrinsics_prior="focal" if u_priors else "none")
    lines.append(f"--- uncalibrated run (intrinsics_prior {u_cfg.intrinsics_prior}, ground-truth K not used)")
    res, _ = _sfm(scene, names, u_cfg, u_priors, False, lines, work / "uncalibrated", work / "main" / "database.db")
    by_view = {c.view: c for c in gt}
    m, _ = score_cameras([by_view[k] for k in range(len(names))], [res.cameras.get(k) for k in range(len(names))])
    out = {k: m[k] for k in UNCALIBRATED_KEYS}
    out["sec_per_image"] = res.seconds.get("total", float("nan")) / len(names)
    out["seconds"] = {k: float(v) for k, v in res.seconds.items()}
    if res.reason:
        out["reason"] = res.reason
    lines.append(f"uncalibrated {json.dumps(_clean(out), sort_keys=True)}")
    return out


def run_poses(cfg: PosesConfig, scenes_root: str | Path, out_root: str | Path, only: list[str] | None = None) -> dict:
    """Run the poses stage over every canonical scene under `scenes_root`.

    Args:
        cfg: the poses config.
        scenes_root: folder of canonical scenes (data/scenes).
        out_root: output folder (data/poses); one sub-folder per scene, kept between runs as a cache.
        only: optional scene names to restrict to.
    Returns:
        {"scenes": {name: metrics}}; metrics hold registered_ratio, reproj_err_px, sec_per_image,
        status ("ok" | "failed" | "skipped"), reason (when not ok), and where ground truth exists
        auc@5, auc@10, auc@20, center_err_median_m, center_err_max_m, center_err_rel.
        A failing scene never stops the others; call `check_registration` afterwards.
    """
    out_root = Path(out_root)
    scenes = [s for s in list_scenes(scenes_root) if only is None or s.name in only]
    # Scenes that ask for no SfM (procedural training sets, stereo pairs, point clouds) are left out of
    # the metrics altogether: one log line instead of hundreds of "skipped" rows.
    no_sfm = [s.name for s in scenes if s.info.extra.get("run_sfm", True) is False]
    if no_sfm:
        log.info("%d scene(s) with run_sfm: false not posed (e.g. %s)", len(no_sfm), ", ".join(no_sfm[:3]))
    scenes = [s for s in scenes if s.name not in no_sfm]
    out: dict = {"scenes": {}}
    for scene in (bar := tqdm(scenes, desc="poses", unit="scene")):
        bar.set_postfix_str(scene.name)
        try:
            m = process_scene(scene, cfg, out_root / scene.name)
        except Exception as e:  # a malformed scene must not stop the others either
            log.exception("%s: failed", scene.name)
            m = {"status": "failed", "reason": f"{type(e).__name__}: {e}"}
        out["scenes"][scene.name] = m
        log.info("%s: %s%s", scene.name, m["status"], f" ({m['reason']})" if m.get("reason") else "")
    return out


def write_pose_views(scenes_root: str | Path, out_root: str | Path) -> None:
    """The digest views of `out_root` (data/poses): every scene's poses, the benchmark sources' and one per
    source, grouped as ingest's index (data/scenes/.sources.json) groups the scenes (`scene_views.write_views`)."""
    index_file = Path(scenes_root) / scene_views.SOURCES_INDEX
    index = json.loads(index_file.read_text()) if index_file.is_file() else {}
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    scene_views.write_views(out_root, scene_views.folder_contents(out_root), index)


def failed_scenes(metrics: dict, cfg: PosesConfig, gt_only: bool = True) -> dict[str, str]:
    """{scene: "registered k/n (reason)"} for every scene run (not skipped) whose registered share is below
    cfg.min_registered_ratio; only scenes with ground-truth cameras when `gt_only`."""
    bad = {}
    for name, m in metrics["scenes"].items():
        if m.get("status") == "skipped" or (gt_only and "auc@5" not in m):
            continue
        n, k = m.get("num_images") or 0, m.get("num_registered") or 0
        if n == 0 or k / n < cfg.min_registered_ratio or m.get("status") == "failed":
            bad[name] = f"registered {k}/{n}" + (f" ({m['reason']})" if m.get("reason") else "")
    return bad


def check_registration(metrics: dict, cfg: PosesConfig) -> float | None:
    """Judge each scene with ground-truth cameras that was run (not skipped): every one must register at
    least cfg.min_registered_ratio of its views. A scene below it is failed (named with its count, its
    partial poses out of the way downstream). With cfg.failed_scene_policy "continue" (default) the run
    goes on unless every such scene failed; with "fail" any failed scene raises PosesStageError naming each
    (a good scene never hides a failed one). Returns the pooled registered share of the scenes that
    passed, or None without such scenes.
    """
    gt = {n: m for n, m in metrics["scenes"].items() if m.get("status") != "skipped" and "auc@5" in m}
    if not gt:
        return None
    bad = failed_scenes(metrics, cfg)
    if bad and cfg.failed_scene_policy == "continue" and len(bad) < len(gt):
        # the failed scenes are marked (status, reason, count) and left out downstream; the run goes on
        log.warning("%d of %d scene(s) with ground truth failed registration (the run goes on): %s", len(bad),
                    len(gt), "; ".join(f"{n}: {r}" for n, r in sorted(bad.items())))
        ok = [m for n, m in gt.items() if n not in bad]
        return sum(m["num_registered"] for m in ok) / sum(m["num_images"] for m in ok)
    if bad:
        raise PosesStageError(f"FAILED {len(bad)} of {len(gt)} scene(s) with ground truth below "
                              f"poses.min_registered_ratio={cfg.min_registered_ratio}: "
                              + "; ".join(f"{n}: {r}" for n, r in sorted(bad.items())))
    return sum(m["num_registered"] for m in gt.values()) / sum(m["num_images"] for m in gt.values())
