"""pycolmap SfM of one image set on the CPU: SIFT extraction, matching, incremental mapping.

Pixel conventions differ: COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV
(and reconbench) at (0, 0), so principal points are shifted by 0.5 px on the way in and out.
"""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np
import pycolmap
from PIL import Image

from reconbench.poses.config import PosesConfig
from reconbench.scene import Camera

COLMAP_PIXEL_OFFSET = 0.5


@dataclass
class SfmResult:
    """What one SfM run produced. `cameras` maps view index -> estimated Camera (registered only)."""

    num_images: int
    cameras: dict[int, Camera] = field(default_factory=dict)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))          # (P, 3) world points
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))  # (P, 3) RGB
    reproj_err_px: float = float("nan")
    num_models: int = 0
    seconds: dict[str, float] = field(default_factory=dict)   # extract / match / map / total
    reason: str | None = None                                 # why views or the scene failed
    num_gated: int = 0                                        # registered views the pose gate dropped
    log: list[str] = field(default_factory=list)


def _intrinsics_params(model: str, cam: Camera) -> list[float]:
    """COLMAP parameter vector of `model` for a known camera `cam`.

    Distortion terms come from `cam.dist` (OpenCV k1 k2 p1 p2 k3 ...; missing terms are 0).
    """
    f = 0.5 * (cam.fx + cam.fy)
    cx, cy = cam.cx + COLMAP_PIXEL_OFFSET, cam.cy + COLMAP_PIXEL_OFFSET
    d = list(cam.dist) + [0.0] * (8 - len(cam.dist))
    return {
        "SIMPLE_PINHOLE": [f, cx, cy],
        "PINHOLE": [cam.fx, cam.fy, cx, cy],
        "SIMPLE_RADIAL": [f, cx, cy, d[0]],
        "RADIAL": [f, cx, cy, d[0], d[1]],
        "OPENCV": [cam.fx, cam.fy, cx, cy, *d[:4]],
        "FULL_OPENCV": [cam.fx, cam.fy, cx, cy, *d[:4], d[4], d[5], d[6], d[7]],
    }[model]


def fixed_model(priors: dict[int, Camera]) -> str:
    """COLMAP model that holds known intrinsics exactly: PINHOLE, OPENCV (k1 k2 p1 p2) or FULL_OPENCV."""
    dists = [tuple(c.dist) + (0.0,) * (8 - len(c.dist)) for c in priors.values()]
    if any(any(d[4:]) for d in dists):
        return "FULL_OPENCV"
    return "OPENCV" if any(any(d[:4]) for d in dists) else "PINHOLE"


def to_camera(view: int, image_name: str, cam: "pycolmap.Camera", cam_from_world: "pycolmap.Rigid3d") -> Camera:
    """A reconbench Camera (source "sfm", OpenCV pixel convention) from a COLMAP camera and pose."""
    p = list(cam.params)
    model = cam.model_name if hasattr(cam, "model_name") else str(cam.model).split(".")[-1]
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        dist = () if model == "SIMPLE_PINHOLE" else (p[3], p[4] if model == "RADIAL" else 0.0, 0.0, 0.0)
    elif model in ("PINHOLE", "OPENCV", "FULL_OPENCV"):
        fx, fy, cx, cy = p[:4]
        dist = tuple(p[4:]) if model != "PINHOLE" else ()
    else:
        raise ValueError(f"camera model {model} is not supported; use one of SIMPLE_PINHOLE, PINHOLE, "
                         "SIMPLE_RADIAL, RADIAL, OPENCV")
    return Camera(view, cam.width, cam.height, fx, fy, cx - COLMAP_PIXEL_OFFSET, cy - COLMAP_PIXEL_OFFSET,
                  cam_from_world.rotation.matrix(), np.asarray(cam_from_world.translation), image=image_name,
                  dist=tuple(float(d) for d in dist), source="sfm")


def extraction_options(cfg: PosesConfig, long_side: int = 0) -> pycolmap.FeatureExtractionOptions:
    """SIFT extraction options for images whose long side is `long_side` px (0 = small): images above
    sift.large_image_size (after the max_image_size downscale) get the large-image octave and threshold."""
    o = pycolmap.FeatureExtractionOptions()
    o.num_threads = cfg.num_threads
    o.max_image_size = cfg.sift.max_image_size
    large = min(long_side, cfg.sift.max_image_size) > cfg.sift.large_image_size
    s = o.sift
    s.max_num_features = cfg.sift.max_num_features
    s.first_octave = cfg.sift.large_first_octave if large else cfg.sift.first_octave
    s.peak_threshold = cfg.sift.large_peak_threshold if large else cfg.sift.peak_threshold
    s.estimate_affine_shape = cfg.sift.estimate_affine_shape
    s.domain_size_pooling = cfg.sift.domain_size_pooling
    s.dsp_num_scales = cfg.sift.dsp_num_scales
    return o


def matching_options(cfg: PosesConfig) -> tuple[pycolmap.FeatureMatchingOptions, pycolmap.TwoViewGeometryOptions]:
    m = pycolmap.FeatureMatchingOptions()
    m.num_threads = cfg.num_threads
    m.guided_matching = cfg.sift.guided_matching
    m.sift.max_ratio = cfg.sift.max_ratio
    m.sift.max_distance = cfg.sift.max_distance
    m.sift.cross_check = cfg.sift.cross_check
    v = pycolmap.TwoViewGeometryOptions()
    v.min_num_inliers = cfg.min_num_inliers
    v.ransac.random_seed = cfg.seed
    return m, v


def mapping_options(cfg: PosesConfig, fixed_intrinsics: bool) -> pycolmap.IncrementalPipelineOptions:
    o = pycolmap.IncrementalPipelineOptions()
    o.num_threads = cfg.num_threads
    o.random_seed = cfg.seed
    o.mapper.random_seed = o.triangulation.random_seed = cfg.seed
    o.min_num_matches = cfg.min_num_inliers
    o.max_runtime_seconds = int(cfg.max_runtime_s)
    o.ba_refine_principal_point = cfg.ba_refine_principal_point and not fixed_intrinsics
    o.ba_global_max_refinements = cfg.ba_global_max_refinements
    o.mapper.init_min_num_inliers = cfg.init_min_num_inliers
    o.mapper.abs_pose_min_num_inliers = cfg.abs_pose_min_num_inliers
    if fixed_intrinsics:
        o.ba_refine_focal_length = False
        o.ba_refine_extra_params = False
        o.mapper.abs_pose_refine_focal_length = False
        o.mapper.abs_pose_refine_extra_params = False
    return o


def canonical_ids(db_path: Path, image_names: list[str]) -> None:
    """Renumber the database's images, frames, cameras and rigs in `image_names` order (ids 1..n).

    COLMAP's extractor threads write images in the order they finish, so with several threads the
    ids (hence the order of matching, RANSAC streams and mapping) change from run to run although
    every image's features are identical; renumbering makes the rest of SfM see one order.
    Tables and columns are those of COLMAP 4's database schema.
    """
    order = {n: k + 1 for k, n in enumerate(image_names)}
    con = sqlite3.connect(db_path)
    try:
        with con:
            rows = con.execute("SELECT image_id, name, camera_id FROM images").fetchall()
            img = {old: order[name] for old, name, _ in rows}
            cam: dict[int, int] = {}
            for _, name, cid in sorted(rows, key=lambda r: order[r[1]]):
                cam.setdefault(cid, len(cam) + 1)
            fd = con.execute("SELECT frame_id, data_id FROM frame_data WHERE sensor_type = 0").fetchall()
            frame = {f: img[d] for f, d in fd}
            rig_of = dict(con.execute("SELECT frame_id, rig_id FROM frames").fetchall())
            rig: dict[int, int] = {}
            for f in sorted(rig_of, key=lambda f: frame.get(f, 1 << 30)):
                rig.setdefault(rig_of[f], len(rig) + 1)
            off = 1 << 24  # two passes through ids no table holds, so no update collides
            for table, col, m in (("images", "image_id", img), ("keypoints", "image_id", img),
                                  ("descriptors", "image_id", img), ("images", "camera_id", cam),
                                  ("cameras", "camera_id", cam), ("frames", "frame_id", frame),
                                  ("frame_data", "frame_id", frame), ("frames", "rig_id", rig),
                                  ("rigs", "rig_id", rig), ("rig_sensors", "rig_id", rig)):
                for old, new in m.items():
                    con.execute(f"UPDATE {table} SET {col} = ? WHERE {col} = ?", (new + off, old))
                con.execute(f"UPDATE {table} SET {col} = {col} - ? WHERE {col} >= ?", (off, off))
            for old, new in img.items():
                con.execute("UPDATE frame_data SET data_id = ? WHERE data_id = ? AND sensor_type = 0", (new + off, old))
            con.execute("UPDATE frame_data SET data_id = data_id - ? WHERE data_id >= ? AND sensor_type = 0", (off, off))
            for old, new in cam.items():
                for q in ("UPDATE frame_data SET sensor_id = ? WHERE sensor_id = ? AND sensor_type = 0",
                          "UPDATE rigs SET ref_sensor_id = ? WHERE ref_sensor_id = ? AND ref_sensor_type = 0",
                          "UPDATE rig_sensors SET sensor_id = ? WHERE sensor_id = ? AND sensor_type = 0"):
                    con.execute(q, (new + off, old))
            for q in ("UPDATE frame_data SET sensor_id = sensor_id - ? WHERE sensor_id >= ? AND sensor_type = 0",
                      "UPDATE rigs SET ref_sensor_id = ref_sensor_id - ? WHERE ref_sensor_id >= ? AND ref_sensor_type = 0",
                      "UPDATE rig_sensors SET sensor_id = sensor_id - ? WHERE sensor_id >= ? AND sensor_type = 0"):
                con.execute(q, (off, off))
    finally:
        con.close()


def _set_priors(db_path: Path, image_names: list[str], priors: dict[int, Camera], model: str) -> int:
    """Write known intrinsics into the database cameras; returns how many cameras got a prior."""
    view_of = {n: k for k, n in enumerate(image_names)}
    db = pycolmap.Database.open(str(db_path))
    try:
        done = set()
        for image in db.read_all_images():
            view = view_of.get(image.name)
            if view not in priors or image.camera_id in done:
                continue
            cam = db.read_camera(image.camera_id)
            prior = priors[view]
            if (cam.width, cam.height) != (prior.width, prior.height):
                raise ValueError(f"view {view} ({image.name}): image is {cam.width}x{cam.height} but its known "
                                 f"camera is {prior.width}x{prior.height}; re-run ingest")
            cam.params = _intrinsics_params(model, prior)
            cam.has_prior_focal_length = True
            db.update_camera(cam)
            done.add(image.camera_id)
        return len(done)
    finally:
        db.close()


def refine_intrinsics(rec: "pycolmap.Reconstruction", cfg: PosesConfig,
                      say: Callable[[str], None]) -> "pycolmap.Reconstruction":
    """Final global bundle adjustment of a self-calibrated model: focal, distortion and principal point
    of the (shared) cameras with every pose and point. Returns the refined copy, or `rec` itself when
    the refinement is rejected.

    Incremental mapping keeps the principal point at the image centre (refining it on a few views is
    ill-conditioned); on the whole model it is well determined: on fountain-P11 the centre is 8 px off
    the true one, and refining it here lifts AUC@5 from 0.93 to 0.98. A refinement that moves the
    principal point further than `final_ba_max_pp_shift` of the image size (an ill-conditioned
    model: a short ring of a small object), or raises the mean reprojection error by over 1%, is rejected.
    """
    out = pycolmap.Reconstruction(rec)
    err0 = rec.compute_mean_reprojection_error()
    o = pycolmap.BundleAdjustmentOptions()
    o.refine_focal_length = o.refine_extra_params = True
    o.refine_principal_point = cfg.final_ba_refine_principal_point
    o.print_summary = False
    pycolmap.bundle_adjustment(out, o)
    err1 = out.compute_mean_reprojection_error()
    shift = max((float(np.hypot(c.principal_point_x - rec.cameras[cid].principal_point_x,
                                c.principal_point_y - rec.cameras[cid].principal_point_y)) / max(c.width, c.height)
                 for cid, c in out.cameras.items()), default=0.0)
    if not err1 <= err0 * 1.01 or shift > cfg.final_ba_max_pp_shift:  # mean error may rise a little: BA minimises squares
        say(f"final BA rejected: reprojection {err0:.4f} -> {err1:.4f} px, principal point moved {shift:.3%} "
            f"of the image size (limit {cfg.final_ba_max_pp_shift:.1%})")
        return rec
    cams = "; ".join(f"{np.round(c.params, 3).tolist()}" for c in out.cameras.values())
    say(f"final BA (focal, distortion{', principal point' if o.refine_principal_point else ''}): reprojection "
        f"{err0:.4f} -> {err1:.4f} px, principal point moved {shift:.3%} of the image size, cameras {cams}")
    return out


def _diagnose(db_path: Path, image_names: list[str], registered: set[int]) -> tuple[list[int], list[int], list[str]]:
    """Per view: number of keypoints and of verified image pairs, plus a line per unregistered view."""
    db = pycolmap.Database.open(str(db_path))
    try:
        id_of = {im.name: im.image_id for im in db.read_all_images()}
        kps = [db.num_keypoints_for_image(id_of[n]) if n in id_of else 0 for n in image_names]
        view_of_id = {id_of[n]: k for k, n in enumerate(image_names) if n in id_of}
        pairs = [0] * len(image_names)
        pair_ids, geoms = db.read_two_view_geometries()
        for pid, g in zip(pair_ids, geoms):
            if len(g.inlier_matches) == 0:
                continue
            a, b = pycolmap.pair_id_to_image_pair(pid)
            for i in (a, b):
                if i in view_of_id:
                    pairs[view_of_id[i]] += 1
    finally:
        db.close()
    lines = [f"view {k} ({image_names[k]}): not registered; " +
             (f"{kps[k]} SIFT keypoints, {pairs[k]} verified pairs" if image_names[k] in id_of else
              "COLMAP did not import the image (unreadable, or its size differs from the shared camera)")
             for k in range(len(image_names)) if k not in registered]
    return kps, pairs, lines


def denoised_copies(image_dir: Path, image_names: list[str], dst: Path, sigma: float) -> Path:
    """PNG copies of the images blurred by a Gaussian of `sigma` px (per channel), for the rescue pass.

    On a dark, noisy capture SIFT at a low DoG threshold detects sensor noise (and upsampling by
    first_octave -1 doubles it); a light blur before detection keeps the object's own features.
    Deterministic: the same images give the same bytes.
    """
    from scipy import ndimage

    dst.mkdir(parents=True, exist_ok=True)
    for n in image_names:
        a = np.asarray(Image.open(image_dir / n).convert("RGB"), dtype=np.float32)
        b = ndimage.gaussian_filter(a, (sigma, sigma, 0), mode="nearest")
        Image.fromarray(np.clip(np.round(b), 0, 255).astype(np.uint8)).save(dst / n)
    return dst


def _epipolar_px(rec: "pycolmap.Reconstruction", ia: "pycolmap.Image", ib: "pycolmap.Image",
                 ka: np.ndarray, kb: np.ndarray) -> np.ndarray:
    """Distances (px, in image b) of keypoints `kb` from the epipolar lines of `ka` under the model's poses."""
    Ka, Kb = ia.camera.calibration_matrix(), ib.camera.calibration_matrix()
    pa, pb = ia.cam_from_world(), ib.cam_from_world()
    Ra, ta = pa.rotation.matrix(), np.asarray(pa.translation)
    Rb, tb = pb.rotation.matrix(), np.asarray(pb.translation)
    R = Rb @ Ra.T
    t = tb - R @ ta
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    F = np.linalg.inv(Kb).T @ tx @ R @ np.linalg.inv(Ka)
    xa = np.c_[ka, np.ones(len(ka))]
    xb = np.c_[kb, np.ones(len(kb))]
    lines = xa @ F.T
    return np.abs((xb * lines).sum(1)) / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)


def pose_gate(db_path: Path, rec: "pycolmap.Reconstruction", max_px: float, min_inliers: int,
              ) -> tuple[set[str], list[str]]:
    """Names of the registered images whose poses disagree with their verified neighbours, and a line each.

    Every verified image pair of the database (two-view geometry with >= `min_inliers` inlier matches,
    both images registered) is an independent check of the model: its inlier matches must lie on the
    epipolar lines the two estimated poses imply. A pair agrees when the median distance is below
    `max_px`. A view is dropped when the inlier matches of its agreeing pairs are fewer than those of its
    disagreeing pairs (its neighbours, weighted by evidence, say its pose is wrong), or when no pair
    checks it at all. A forced registration (low thresholds, wrong matches) is caught this way even
    when it raises the view count.
    """
    reg = {im.name: im for im in rec.images.values() if im.has_pose}
    db = pycolmap.Database.open(str(db_path))
    try:
        name_of = {im.image_id: im.name for im in db.read_all_images()}
        kps: dict[str, np.ndarray] = {}
        agree = {n: 0 for n in reg}
        disagree = {n: 0 for n in reg}
        pair_ids, geoms = db.read_two_view_geometries()
        for pid, g in zip(pair_ids, geoms):
            m = np.asarray(g.inlier_matches)
            if len(m) < min_inliers:
                continue
            a, b = (name_of.get(i) for i in pycolmap.pair_id_to_image_pair(pid))
            if a not in reg or b not in reg:
                continue
            for n in (a, b):
                if n not in kps:
                    kps[n] = db.read_keypoints(reg[n].image_id)[:, :2]
            e = float(np.median(_epipolar_px(rec, reg[a], reg[b], kps[a][m[:, 0]], kps[b][m[:, 1]])))
            for n in (a, b):
                (agree if e < max_px else disagree)[n] += len(m)
    finally:
        db.close()
    bad = {n for n in reg if agree[n] == 0 or agree[n] < disagree[n]}
    lines = [f"pose gate: {n} dropped: verified pairs agreeing with its pose {agree[n]} inliers, "
             f"disagreeing {disagree[n]} (median epipolar distance limit {max_px:g} px)" for n in sorted(bad)]
    return bad, lines


@contextlib.contextmanager
def glog_level(level: int):
    """Temporarily set COLMAP's glog threshold (0 info, 1 warning, 2 error)."""
    old = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = level
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


def run_sfm(image_dir: str | Path, image_names: list[str], work_dir: str | Path, cfg: PosesConfig,
            priors: dict[int, Camera] | None = None, priors_exact: bool = True,
            log: Callable[[str], None] | None = None, reuse_db: str | Path | None = None) -> SfmResult:
    """Incremental SfM of `image_dir/<image_names[k]>`; view k is image_names[k].

    Args:
        image_dir: folder holding the images.
        image_names: file names in view order.
        work_dir: empty scratch folder (database and models go here).
        cfg: the poses config.
        priors: known intrinsics per view (used when cfg.intrinsics_prior != "none").
        priors_exact: the priors are calibrated (ground truth); only exact priors are held fixed
            under intrinsics_prior "fixed", approximate ones (EXIF focal) are always refined.
        log: called with each progress line (also stored in the result).
        reuse_db: the database.db of an earlier run on the same images with the same `sift` options
            (its features and raw matches are reused; cameras and verified geometries are redone).
    Returns:
        SfmResult of the reconstruction with the most registered images; `reason` says why
        views failed (or why there is no model at all).
    """
    # COLMAP's glog writes a log file per run; keep it in the stage's own temp folder (removed with it)
    pycolmap.logging.log_dir = tempfile.gettempdir()
    with glog_level(cfg.colmap_log_level):
        res = _run_sfm(Path(image_dir), image_names, Path(work_dir), cfg, priors or {}, priors_exact, log, reuse_db)
        if not (cfg.rescue and len(res.cameras) < len(image_names)):
            return res
        sift = replace(cfg.sift, peak_threshold=cfg.rescue_peak_threshold, guided_matching=cfg.rescue_guided_matching,
                       large_peak_threshold=min(cfg.sift.large_peak_threshold, cfg.rescue_peak_threshold),
                       estimate_affine_shape=cfg.sift.estimate_affine_shape or cfg.rescue_affine_dsp,
                       domain_size_pooling=cfg.sift.domain_size_pooling or cfg.rescue_affine_dsp,
                       dsp_num_scales=cfg.rescue_dsp_num_scales if cfg.rescue_affine_dsp else cfg.sift.dsp_num_scales)
        msg = (f"rescue pass: {len(res.cameras)}/{len(image_names)} registered; again with peak_threshold "
               f"{sift.peak_threshold}, guided matching {sift.guided_matching}, affine shape + DSP "
               f"{cfg.rescue_affine_dsp}, denoise sigma {cfg.rescue_denoise_sigma:g} px")
        res.log.append(msg)
        if log:
            log(msg)
        rescue_dir = Path(work_dir) / "rescue"
        rescue_dir.mkdir(exist_ok=True)
        src = Path(image_dir)
        if cfg.rescue_denoise_sigma > 0:
            src = denoised_copies(src, image_names, rescue_dir / "images", cfg.rescue_denoise_sigma)
        again = _run_sfm(src, image_names, rescue_dir, replace(cfg, sift=sift, rescue=False),
                         priors or {}, priors_exact, log)
        keep = again if len(again.cameras) > len(res.cameras) else res
        keep.seconds = {k: res.seconds.get(k, 0.0) + again.seconds.get(k, 0.0) for k in res.seconds}
        keep.log = res.log + again.log + [f"kept the {'rescue' if keep is again else 'first'} pass "
                                          f"({len(keep.cameras)}/{len(image_names)} registered)"]
        if log:
            log(keep.log[-1])
        return keep


def reusable(db_path: Path, image_names: list[str], mode: "pycolmap.CameraMode") -> bool:
    """Whether `db_path` holds features of exactly these images, with cameras shaped as `mode` wants."""
    if not Path(db_path).is_file():
        return False
    db = pycolmap.Database.open(str(db_path))
    try:
        names = sorted(im.name for im in db.read_all_images())
        n_cams = db.num_cameras()
        n_kp = sum(db.exists_keypoints(im.image_id) for im in db.read_all_images())
    finally:
        db.close()
    want = 1 if mode == pycolmap.CameraMode.SINGLE else len(image_names)
    return names == sorted(image_names) and n_kp == len(image_names) and n_cams == want


def reset_for_reuse(db_path: Path, model: str) -> None:
    """Cameras back to COLMAP's default guess of `model` (focal 1.2 x the long side, centred principal
    point, no prior) and verified geometries dropped, so matching only re-verifies the raw matches."""
    db = pycolmap.Database.open(str(db_path))
    try:
        for cam in db.read_all_cameras():
            fresh = pycolmap.Camera.create_from_model_name(cam.camera_id, model, 1.2 * max(cam.width, cam.height),
                                                           cam.width, cam.height)
            db.update_camera(fresh)
        db.clear_two_view_geometries()
    finally:
        db.close()


def _run_sfm(image_dir: Path, image_names: list[str], work_dir: Path, cfg: PosesConfig, priors: dict[int, Camera],
             priors_exact: bool, log: Callable[[str], None] | None, reuse_db: str | Path | None = None) -> SfmResult:
    res = SfmResult(num_images=len(image_names))

    def say(msg: str) -> None:
        res.log.append(msg)
        if log:
            log(msg)

    pycolmap.set_random_seed(cfg.seed)
    db = work_dir / "database.db"
    use_prior = cfg.intrinsics_prior != "none" and bool(priors)
    fixed = cfg.intrinsics_prior == "fixed" and use_prior and priors_exact
    model = fixed_model(priors) if fixed else cfg.camera_model
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = model
    mode = {"auto": pycolmap.CameraMode.AUTO, "single": pycolmap.CameraMode.SINGLE,
            "per_image": pycolmap.CameraMode.PER_IMAGE}[cfg.camera_mode]
    sizes = {Image.open(image_dir / n).size for n in image_names}
    if cfg.camera_mode == "single":
        # one shared camera needs one image size and one set of known intrinsics; else one camera each
        distinct = {tuple(np.round(_intrinsics_params(model, c), 3)) for c in priors.values()} if use_prior else set()
        if len(sizes) > 1 or len(distinct) > 1:
            mode = pycolmap.CameraMode.PER_IMAGE
            say(f"camera_mode single -> per_image: {len(sizes)} image sizes, {len(distinct)} known intrinsics")
    t0 = time.perf_counter()
    if reuse_db is not None and reusable(Path(reuse_db), image_names, mode):
        shutil.copy(reuse_db, db)
        reset_for_reuse(db, model)
        say(f"features and raw matches reused from {Path(reuse_db).parent.name}/; cameras reset to {model}")
    else:
        ex = extraction_options(cfg, max(max(sz) for sz in sizes))
        pycolmap.extract_features(db, image_dir, image_names=image_names, camera_mode=mode, reader_options=reader,
                                  extraction_options=ex, device=pycolmap.Device.cpu)
        canonical_ids(db, image_names)
        say(f"SIFT first_octave {ex.sift.first_octave}, peak_threshold {ex.sift.peak_threshold:g}")
    t1 = time.perf_counter()
    if use_prior:
        n = _set_priors(db, image_names, priors, model)
        say(f"intrinsics prior ({'fixed' if fixed else 'refined'}) set on {n} camera(s), model {model}")
    mopt, vopt = matching_options(cfg)
    exhaustive = cfg.matcher == "exhaustive" or (cfg.matcher == "auto" and len(image_names) <= cfg.exhaustive_max_images)
    if exhaustive:
        pycolmap.match_exhaustive(db, matching_options=mopt, verification_options=vopt, device=pycolmap.Device.cpu)
    else:
        popt = pycolmap.SequentialPairingOptions()
        popt.overlap = cfg.sequential_overlap
        pycolmap.match_sequential(db, matching_options=mopt, pairing_options=popt, verification_options=vopt,
                                  device=pycolmap.Device.cpu)
    t2 = time.perf_counter()
    say(f"features {t1 - t0:.1f} s, {'exhaustive' if exhaustive else 'sequential'} matching {t2 - t1:.1f} s")
    (work_dir / "models").mkdir(exist_ok=True)
    models = pycolmap.incremental_mapping(db, image_dir, work_dir / "models", mapping_options(cfg, fixed))
    t3 = time.perf_counter()
    res.num_models = len(models)
    best = max(models.values(), key=lambda r: r.num_reg_images(), default=None)
    if best is not None and not fixed and cfg.final_ba and best.num_reg_images() >= 3:
        best = refine_intrinsics(best, cfg, say)
    t4 = time.perf_counter()
    res.seconds = {"extract": t1 - t0, "match": t2 - t1, "map": t3 - t2, "final_ba": t4 - t3, "total": t4 - t0}
    say(f"mapping {t3 - t2:.1f} s: {len(models)} model(s), sizes "
        f"{sorted((r.num_reg_images() for r in models.values()), reverse=True)}")
    view_of = {n: k for k, n in enumerate(image_names)}
    dropped: set[str] = set()
    if best is not None and cfg.gate_max_epipolar_px > 0:
        dropped, gate_lines = pose_gate(db, best, cfg.gate_max_epipolar_px, cfg.min_num_inliers)
        for ln in gate_lines:
            say(ln)
        res.num_gated = len(dropped)
    if best is not None:
        for image in best.images.values():
            if image.has_pose and image.name not in dropped:
                k = view_of[image.name]
                res.cameras[k] = to_camera(k, f"images/{image.name}", image.camera, image.cam_from_world())
        pts = list(best.points3D.values())
        res.points = np.array([p.xyz for p in pts], dtype=np.float64).reshape(-1, 3)
        res.colors = np.array([p.color for p in pts], dtype=np.uint8).reshape(-1, 3)
        res.reproj_err_px = float(best.compute_mean_reprojection_error()) if pts else float("nan")
        say(f"kept model: {len(res.cameras)}/{len(image_names)} registered, {len(pts)} points, "
            f"mean reprojection error {res.reproj_err_px:.3f} px")
    kps, pairs, lines = _diagnose(db, image_names, set(res.cameras))
    for ln in lines:
        say(ln)
    if best is None:
        if sum(kps) == 0:
            res.reason = "no SIFT features found in any image (blank or textureless images?)"
        elif sum(pairs) == 0:
            res.reason = (f"no image pair has {cfg.min_num_inliers}+ geometrically verified matches "
                          "(images lack texture or do not overlap)")
        else:
            res.reason = (f"no initial pair found: no pair with {cfg.init_min_num_inliers}+ inliers and enough "
                          "triangulation angle, or no model reached the minimum size")
    elif len(res.cameras) < len(image_names):
        missing = [k for k in range(len(image_names)) if k not in res.cameras]
        res.reason = (f"only {len(res.cameras)}/{len(image_names)} registered; unregistered views {missing}"
                      + (f" ({len(dropped)} dropped by the pose gate)" if dropped else ""))
    return res
