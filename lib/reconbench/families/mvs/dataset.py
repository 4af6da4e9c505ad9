"""dataset@mvs: canonical scenes -> MVS samples (see data.py for the layout on disk).

For each scene: the sparse points (synthetic: drawn from the GT depth maps; real: the SfM points of
data/poses with `poses_source: sfm`, else points triangulated from the GT cameras), which views see
each point, MVSNet's view-selection score per view pair, then one sample per reference view: the
N best-scoring source views, the depth range from the reference's GT depth (percentiles) or from
the sparse points it sees, images and GT depth resized to the stored resolution.

Bad input never becomes a silent NaN sample: a scene with an invalid camera raises naming it; a
reference whose sources do not overlap, whose depth range is empty, or whose image is all black is
skipped with a warning naming the sample, and the skips are listed in the returned summary.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm.auto import tqdm

from reconbench.atomic import atomic_dir, write_json
from reconbench.families.mvs.config import DataConfig, MVSConfig
from reconbench.families.mvs.data import DatasetError, MVSBatchArrays, write_manifest, write_split
from reconbench.families.mvs.fusion import backproject, project, sample_nearest
from reconbench.geometry import resize_nearest, scale_intrinsics, triangulate_dlt
from reconbench.scene import Camera, Scene, SceneError, read_cameras, read_ply_points, write_ply
from reconbench.scene_views import only_benchmark, require_benchmark

log = logging.getLogger("reconbench.mvs.dataset")


# ----------------------------------------------------------------------------- view selection

def visibility(points: np.ndarray, K: np.ndarray, E: np.ndarray, hw: tuple[int, int],
               depths: np.ndarray | None = None, tol: float = 0.01) -> np.ndarray:
    """(V, P) bool: point p projects in front of and inside view v (and, given GT depths (V, H, W),
    agrees with the view's depth within relative `tol`, i.e. is not occluded). points (P, 3)."""
    V = len(K)
    H, W = hw
    vis = np.zeros((V, len(points)), bool)
    for v in range(V):
        uv, z = project(points, K[v], E[v])
        with np.errstate(invalid="ignore"):
            ok = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < H - 0.5)
        if depths is not None:
            d, inside = sample_nearest(depths[v], uv)
            with np.errstate(invalid="ignore"):
                ok &= inside & (np.abs(d - z) < tol * z)
        vis[v] = ok
    return vis


def view_selection_scores(points: np.ndarray, vis: np.ndarray, centers: np.ndarray, theta0_deg: float = 5.0,
                          sigma1_deg: float = 1.0, sigma2_deg: float = 10.0) -> np.ndarray:
    """MVSNet's score matrix (V, V): s(i, j) = sum_p vis_i(p) vis_j(p) G(theta_ij(p)), diagonal 0.

    theta_ij(p) is the angle (degrees) between the rays c_i -> p and c_j -> p;
    G(theta) = exp(-(theta - theta0)^2 / (2 sigma^2)), sigma = sigma1 for theta <= theta0, else sigma2.
    points (P, 3), vis (V, P) bool, centers (V, 3).
    """
    V = len(centers)
    rays = points[None] - centers[:, None]                       # (V, P, 3)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    S = np.zeros((V, V))
    for i in range(V):
        for j in range(i + 1, V):
            both = vis[i] & vis[j]
            if not both.any():
                continue
            cos = np.clip((rays[i, both] * rays[j, both]).sum(-1), -1, 1)
            theta = np.degrees(np.arccos(cos))
            sigma = np.where(theta <= theta0_deg, sigma1_deg, sigma2_deg)
            S[i, j] = S[j, i] = np.exp(-((theta - theta0_deg) ** 2) / (2 * sigma**2)).sum()
    return S


def ranked_views(scores: np.ndarray, ref: int, min_score: float) -> list[int]:
    """Views other than `ref` ordered by decreasing score, those below `min_score` dropped."""
    order = np.argsort(-scores[ref], kind="stable")
    return [int(j) for j in order if j != ref and scores[ref, j] >= min_score]


def depth_range(z: np.ndarray, percentiles: tuple[float, float], margin: float) -> tuple[float, float]:
    """(depth_min, depth_max) from depths z (any shape, NaN ignored): the percentiles, widened by
    `margin` of their span on each side; (nan, nan) when fewer than 2 finite positive values."""
    z = np.asarray(z, np.float64)
    z = z[np.isfinite(z) & (z > 0)]
    if len(z) < 2:
        return float("nan"), float("nan")
    lo, hi = np.percentile(z, percentiles)
    span = hi - lo
    return float(max(lo - margin * span, 1e-3 * hi)), float(hi + margin * span)


# ----------------------------------------------------------------------------- resizing

def resize_image(img: np.ndarray, H: int, W: int) -> np.ndarray:
    """(h, w, 3) uint8 -> (3, H, W) float32 in [0, 1] (area-like antialiasing when shrinking)."""
    if img.shape[:2] != (H, W):
        img = np.asarray(Image.fromarray(img).resize((W, H), Image.Resampling.BOX if img.shape[0] > H else
                                                     Image.Resampling.BILINEAR))
    return img.astype(np.float32).transpose(2, 0, 1) / 255.0


def fit_size(w: int, h: int, long_side: int, multiple: int) -> tuple[int, int]:
    """(W, H) with the long side `long_side` and the aspect kept as well as multiples of `multiple` allow."""
    s = long_side / max(w, h)
    W = max(multiple, int(round(w * s / multiple)) * multiple)
    H = max(multiple, int(round(h * s / multiple)) * multiple)
    return W, H


# ----------------------------------------------------------------------------- scenes -> samples

def load_scene_cameras(scene: Scene, ctx_poses: Path, poses_source: str) -> list[Camera]:
    """The scene's cameras (ground truth, or the poses stage's SfM estimate); errors name the file."""
    try:
        if poses_source == "sfm":
            cams = read_cameras(ctx_poses / scene.name / "cameras.parquet")
        else:
            cams = scene.cameras()
    except SceneError as e:
        raise SceneError(f"scene {scene.name!r}: {e}") from e
    if len(cams) < 2:
        raise SceneError(f"scene {scene.name!r}: needs at least 2 cameras ({poses_source}), found {len(cams)}")
    return cams


def points_from_depths(K: np.ndarray, E: np.ndarray, depths: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """About `n` world points drawn uniformly from the valid pixels of the GT depth maps (V, H, W) -> (P, 3)."""
    pts = []
    per_view = max(1, n // len(depths))
    for v in range(len(depths)):
        X = backproject(np.nan_to_num(depths[v], nan=0.0), K[v], E[v]).reshape(-1, 3)
        valid = np.flatnonzero(np.isfinite(depths[v].reshape(-1)) & (depths[v].reshape(-1) > 0))
        if len(valid):
            pts.append(X[rng.choice(valid, size=min(per_view, len(valid)), replace=False)])
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def scene_samples(name: str, kind: str, images: list[np.ndarray], cams: list[Camera], depths: list[np.ndarray] | None,
                  points: np.ndarray, size: tuple[int, int], cfg: DataConfig, refs: list[int] | None = None
                  ) -> tuple[MVSBatchArrays | None, list[dict], list[str]]:
    """Samples of one scene -> (arrays or None, manifest rows (without split/index), skip messages).

    images: (h, w, 3) uint8 per view; cams per view; depths (h, w) per view or None; points (P, 3)
    sparse points; size (W, H) stored resolution.
    """
    W, H = size
    Ks = np.stack([scale_intrinsics(c.K, W / c.width, H / c.height) for c in cams])
    Es = np.stack([c.world_to_cam for c in cams])
    imgs = np.stack([resize_image(im, H, W) for im in images])
    D = np.stack([resize_nearest(d, W, H).astype(np.float32) for d in depths]) if depths is not None else None
    vis = visibility(points, Ks, Es, (H, W), D)
    vs = cfg.view_selection
    S = view_selection_scores(points, vis, np.stack([c.center for c in cams]), vs.theta0_deg, vs.sigma1_deg,
                              vs.sigma2_deg)
    black = [float(im.max()) <= 1.0 / 255 for im in imgs]
    rows, skips, keep = [], [], []
    for ref in (range(len(cams)) if refs is None else refs):
        sname = f"{name}/view{ref}"
        if black[ref]:
            skips.append(f"{sname}: reference image is all black; skipped")
            continue
        ranked = [j for j in ranked_views(S, ref, vs.min_score) if not black[j]]
        if len(ranked) < cfg.n_src:
            skips.append(f"{sname}: only {len(ranked)} source view(s) overlap the reference (score >= "
                         f"{vs.min_score}), need n_src={cfg.n_src}; skipped")
            continue
        if D is not None:
            lo, hi = depth_range(D[ref], cfg.depth_percentiles, cfg.depth_margin)
        else:
            _, z = project(points[vis[ref]], Ks[ref], Es[ref])
            lo, hi = depth_range(z, cfg.depth_percentiles, cfg.depth_margin)
        if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
            skips.append(f"{sname}: depth range [{lo}, {hi}] is empty or inverted (too few visible points); skipped")
            continue
        src = ranked[: cfg.n_src]
        keep.append((ref, src, lo, hi))
        rows.append({"scene": name, "kind": kind, "ref_view": ref, "src_views": src,
                     "src_scores": [S[ref, j] for j in src], "neighbors": ranked[: cfg.neighbors],
                     "depth_min": lo, "depth_max": hi, "height": H, "width": W})
    for s in skips:
        log.warning(s)
    if not keep:
        return None, [], skips
    views = [[ref, *src] for ref, src, _, _ in keep]
    arrays = MVSBatchArrays(
        images=np.stack([imgs[v] for v in views]), intrinsics=np.stack([Ks[v] for v in views]).astype(np.float32),
        extrinsics=np.stack([Es[v] for v in views]).astype(np.float32),
        depth_min=np.array([k[2] for k in keep], np.float32), depth_max=np.array([k[3] for k in keep], np.float32),
        depth_gt=(np.stack([D[k[0]] for k in keep]) if D is not None else np.full((len(keep), H, W), np.nan, np.float32)),
        scene=np.array([name] * len(keep), dtype=object), ref_view=np.array([k[0] for k in keep]),
        src_views=np.array([k[1] for k in keep]), neighbors=np.zeros((len(keep), 0), np.int64),
        disp_scale=np.full(len(keep), np.nan))
    return arrays, rows, skips


def concat(parts: list[MVSBatchArrays]) -> MVSBatchArrays:
    from dataclasses import fields

    return MVSBatchArrays(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(MVSBatchArrays)
                             if f.name != "neighbors"}, neighbors=np.zeros((sum(len(p) for p in parts), 0), np.int64))


# ----------------------------------------------------------------------------- real scenes

def triangulate_gt_points(images: list[np.ndarray], cams: list[Camera], max_points: int, long_side: int = 640,
                          max_pair_angle_deg: float = 45.0, max_reproj_px: float = 1.0,
                          min_angle_deg: float = 2.0, seed: int = 0) -> np.ndarray:
    """Points triangulated from SIFT matches with the (ground-truth) cameras held fixed -> (P, 3).

    Features: COLMAP's SIFT (pycolmap, CPU) on grayscale images resized to `long_side`; matches:
    mutual nearest neighbours with Lowe's ratio 0.8 (scikit-image) between view pairs whose optical
    axes differ by less than `max_pair_angle_deg`; linear (DLT) triangulation, kept when in front of
    both cameras, the reprojection error in both views is below `max_reproj_px` (camera pixels) and the
    ray angle above `min_angle_deg`.
    """
    import pycolmap
    from skimage.feature import match_descriptors

    extractor = pycolmap.FeatureExtractor.create(pycolmap.FeatureExtractionOptions(), pycolmap.Device.cpu)
    feats = []
    for im, cam in tqdm(list(zip(images, cams)), desc="SIFT", leave=False):
        s = min(1.0, long_side / max(cam.width, cam.height))
        w, h = int(round(cam.width * s)), int(round(cam.height * s))
        gray = np.asarray(Image.fromarray(im).convert("L").resize((w, h), Image.Resampling.BOX), np.float32) / 255
        kps, desc = extractor.extract_from_float32_array(gray)
        if len(kps) < 8:
            feats.append(None)
            continue
        # COLMAP puts the image corner at (0, 0); here pixel centres are integers. Then back to camera pixels.
        kp = np.array([[k.x, k.y] for k in kps], np.float64) - 0.5
        kp = (kp + 0.5) / np.array([w / cam.width, h / cam.height]) - 0.5
        feats.append((kp, np.asarray(desc.data, np.float32)))
    P = [c.K @ c.world_to_cam[:3] for c in cams]
    axes = np.stack([c.R[2] for c in cams])
    pts = []
    for i in range(len(cams)):
        for j in range(i + 1, len(cams)):
            if feats[i] is None or feats[j] is None:
                continue
            if np.degrees(np.arccos(np.clip(axes[i] @ axes[j], -1, 1))) > max_pair_angle_deg:
                continue
            m = match_descriptors(feats[i][1], feats[j][1], cross_check=True, max_ratio=0.8)
            if len(m) < 8:
                continue
            a, b = feats[i][0][m[:, 0]], feats[j][0][m[:, 1]]
            X = triangulate_dlt([P[i], P[j]], np.stack([a, b]))
            ok = np.ones(len(X), bool)
            for Pk, x in ((P[i], a), (P[j], b)):
                proj = X @ Pk[:, :3].T + Pk[:, 3]
                with np.errstate(divide="ignore", invalid="ignore"):
                    ok &= (proj[:, 2] > 0) & (np.linalg.norm(proj[:, :2] / proj[:, 2:] - x, axis=1) < max_reproj_px)
            r1 = X - cams[i].center
            r2 = X - cams[j].center
            cos = (r1 * r2).sum(1) / (np.linalg.norm(r1, axis=1) * np.linalg.norm(r2, axis=1) + 1e-12)
            ok &= np.degrees(np.arccos(np.clip(cos, -1, 1))) > min_angle_deg
            pts.append(X[ok])
    pts = np.concatenate(pts) if pts else np.zeros((0, 3))
    if len(pts) > max_points:
        pts = pts[np.random.default_rng(seed).choice(len(pts), max_points, replace=False)]
    return pts


# ----------------------------------------------------------------------------- stereo

def stereo_sample(scene: Scene, cfg: DataConfig) -> tuple[MVSBatchArrays, list[dict], float]:
    """A rectified stereo scene (ingest kind middlebury_stereo) as one 2-view sample -> (arrays, rows, orig_scale).

    View 0 (left) is the reference, view 1 (right) the source; the scene's nominal calibration (no
    real one ships) gives depth = f * baseline / disparity, and `disp_scale` = f * baseline at the
    stored resolution turns a predicted depth back into disparity. GT: geometry/disp2.npy (left view,
    pixels of the scene images, NaN unknown). `orig_scale` = stored / original pixel size.
    """
    name = scene.name
    disp_path = scene.root / "geometry" / "disp2.npy"
    if not disp_path.is_file():
        raise DatasetError(f"{disp_path}: missing; the stereo scene {name!r} needs its left disparity (re-run ingest)")
    cams = scene.cameras()
    if len(cams) != 2:
        raise DatasetError(f"stereo scene {name!r}: expected 2 cameras (left, right), found {len(cams)}")
    left, right = scene.load_image(0), scene.load_image(1)
    disp = np.load(disp_path).astype(np.float32)
    h, w = disp.shape
    W = cfg.stereo_width
    H = max(cfg.size_multiple, int(round(h * W / w / cfg.size_multiple)) * cfg.size_multiple)
    sx = W / w
    Ks = [scale_intrinsics(c.K, W / c.width, H / c.height) for c in cams]
    baseline = float(np.linalg.norm(cams[1].center - cams[0].center))
    f = float(Ks[0][0, 0])
    disp_s = resize_nearest(np.where(disp > 0, disp, np.nan), W, H).astype(np.float32) * sx  # in stored pixels
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = np.where(np.isfinite(disp_s) & (disp_s > 0), f * baseline / disp_s, np.nan).astype(np.float32)
    lo, hi = depth_range(depth, cfg.depth_percentiles, cfg.depth_margin)
    if not (np.isfinite(lo) and 0 < lo < hi):
        raise DatasetError(f"stereo scene {name!r}: no valid disparity in {disp_path} (depth range [{lo}, {hi}])")
    arrays = MVSBatchArrays(
        images=np.stack([resize_image(left, H, W), resize_image(right, H, W)])[None],
        intrinsics=np.stack(Ks)[None].astype(np.float32),
        extrinsics=np.stack([c.world_to_cam for c in cams])[None].astype(np.float32),
        depth_min=np.array([lo], np.float32), depth_max=np.array([hi], np.float32), depth_gt=depth[None],
        scene=np.array([name], dtype=object), ref_view=np.array([0]), src_views=np.array([[1]]),
        neighbors=np.zeros((1, 0), np.int64), disp_scale=np.array([f * baseline]))
    rows = [{"scene": name, "kind": "stereo", "ref_view": 0, "src_views": [1], "src_scores": [1.0], "neighbors": [1],
             "depth_min": lo, "depth_max": hi, "height": H, "width": W, "disp_scale": f * baseline}]
    orig_scale = sx * float(scene.info.extra.get("scale", 1.0))
    return arrays, rows, orig_scale


# ----------------------------------------------------------------------------- the stage

def split_tabletop(names: list[str], val: int, test: int) -> dict[str, list[str]]:
    """Sorted tabletop scene names -> {train, val, test}; test and val from the end of the list."""
    names = sorted(names)
    if len(names) < val + test + 1:
        raise DatasetError(f"mvs: {len(names)} tabletop scene(s) {names} cannot fill val={val}, test={test} and a "
                           f"train split; raise tabletop n_scenes or lower data.val_scenes / data.test_scenes")
    n_train = len(names) - val - test
    return {"train": names[:n_train], "val": names[n_train:n_train + val], "test": names[n_train + val:]}


def build(cfg: MVSConfig, ctx) -> dict:
    """Write data/datasets/mvs/ (atomically, as one folder) -> summary {splits, skipped}."""
    dc = cfg.data
    scenes = {}
    for d in sorted(Path(ctx.scenes).iterdir()) if Path(ctx.scenes).is_dir() else []:
        if (d / "scene.json").exists():
            scenes[d.name] = Scene.open(d)
    tabletop = only_benchmark(ctx.scenes, [n for n, s in scenes.items() if s.info.kind == "synthetic_tabletop"])
    if not tabletop:
        raise DatasetError(f"{ctx.scenes}: no scene of kind synthetic_tabletop; add a `synthetic_tabletop` source "
                           f"to ingest.sources and re-run ingest")
    assignment = split_tabletop(tabletop, dc.val_scenes, dc.test_scenes)
    rng = np.random.default_rng([int(getattr(ctx, "seed", 0)), 2])
    rows, splits, skipped = [], {}, []
    out_dir = Path(ctx.dataset)
    with atomic_dir(out_dir) as tmp:
        for split, names in assignment.items():
            parts = []
            for name in tqdm(names, desc=f"mvs samples {split}", leave=False):
                sc = scenes[name]
                cams = load_scene_cameras(sc, Path(ctx.poses), "gt")  # synthetic: exact cameras
                images = [sc.load_image(i) for i in range(len(cams))]
                depths = [sc.load_depth(i) for i in range(len(cams))]
                if any(d is None for d in depths):
                    raise DatasetError(f"scene {name!r}: tabletop scene lacks depth/NNNN.npy; re-run ingest")
                K = np.stack([c.K for c in cams])
                E = np.stack([c.world_to_cam for c in cams])
                pts = points_from_depths(K, E, np.stack(depths), dc.view_selection.sparse_points, rng)
                arr, r, sk = scene_samples(name, "synthetic", images, cams, depths, pts, (dc.width, dc.height), dc)
                skipped += sk
                if arr is not None:
                    parts.append(arr)
                    rows += [{**x, "split": split} for x in r]
            _finish_split(tmp, split, "synthetic", parts, rows, splits)
        for name in dc.real_scenes:
            if name not in scenes:
                msg = f"real scene {name!r} not in {ctx.scenes}; skipped (add its ingest source)"
                log.warning(msg)
                skipped.append(msg)
                continue
            try:
                require_benchmark(ctx.scenes, name, "mvs.data.real_scenes")
            except ValueError as e:
                raise DatasetError(str(e)) from None
            sc = scenes[name]
            try:
                cams = load_scene_cameras(sc, Path(ctx.poses), dc.poses_source)
            except SceneError as e:
                if dc.poses_source == "sfm":
                    skipped.append(f"{name}: {e}; skipped")
                    log.warning(skipped[-1])
                    continue
                raise
            paths = sc.image_paths()
            views = [c.view for c in cams]
            images = [np.asarray(Image.open(paths[v]).convert("RGB")) for v in views]
            pts = _real_points(sc, cams, images, dc, Path(ctx.poses), tmp)
            if len(pts) < 10:
                skipped.append(f"{name}: only {len(pts)} sparse/triangulated points; cannot choose views or depth "
                               f"ranges; skipped")
                log.warning(skipped[-1])
                continue
            size = fit_size(cams[0].width, cams[0].height, dc.real_long_side, dc.size_multiple)
            arr, r, sk = scene_samples(name, "real", images, cams, None, pts, size, dc)
            skipped += sk
            if arr is not None:
                # ref_view / src_views are positions in `cams`; store the scene's view ids
                ids = np.array(views)
                arr.ref_view, arr.src_views = ids[arr.ref_view], ids[arr.src_views]
                for x in r:
                    x["ref_view"] = int(ids[x["ref_view"]])
                    x["src_views"] = [int(ids[j]) for j in x["src_views"]]
                    x["neighbors"] = [int(ids[j]) for j in x["neighbors"]]
                rows += [{**x, "split": name} for x in r]
                _finish_split(tmp, name, "real", [arr], rows, splits)
        for name in dc.stereo_scenes:
            if name not in scenes:
                skipped.append(f"stereo scene {name!r} not in {ctx.scenes}; skipped (add its middlebury_stereo source)")
                log.warning(skipped[-1])
                continue
            arr, r, orig_scale = stereo_sample(scenes[name], dc)
            rows += [{**x, "split": name} for x in r]
            _finish_split(tmp, name, "stereo", [arr], rows, splits)
            splits[name]["orig_scale"] = orig_scale  # stored / original pixel size, for EPE in original px
        # paths relative to the repo root: the summary is the same in every clone
        skipped = [_repo_relative(m, ctx) for m in skipped]
        write_manifest(tmp, rows, splits)
        write_json(tmp / "summary.json", {"splits": splits, "skipped": skipped})
    return {"splits": splits, "skipped": skipped}


def _repo_relative(text: str, ctx) -> str:
    """`text` with the clone's absolute root (and its data/scenes) written relative to the repo root."""
    root = getattr(ctx, "root", None)
    if root is None:
        return text
    for r in {str(Path(root)), str(Path(root).resolve())}:
        text = text.replace(r + os.sep, "").replace(r, ".")
    return text


def _real_points(sc: Scene, cams: list[Camera], images: list[np.ndarray], dc: DataConfig, poses_root: Path,
                 out_dir: Path) -> np.ndarray:
    """Sparse points of a real scene in the frame of `cams` (see module doc); saved as points/<scene>.ply."""
    sfm_ply = poses_root / sc.name / "sparse.ply"
    if dc.poses_source == "sfm" and sfm_ply.is_file():
        pts = read_ply_points(sfm_ply)
    else:
        pts = triangulate_gt_points(images, cams, dc.max_triangulated)
    write_ply(out_dir / "points" / f"{sc.name}.ply", pts)
    return pts


def _finish_split(tmp: Path, split: str, kind: str, parts: list[MVSBatchArrays], rows: list[dict],
                  splits: dict[str, dict]) -> None:
    """Write the split's arrays and give its manifest rows their index."""
    mine = [r for r in rows if r["split"] == split]
    if not parts:
        log.warning("split %s has no samples", split)
        return
    arr = concat(parts)
    for i, r in enumerate(mine):
        r["index"] = i
    write_split(tmp, split, arr)
    H, W = arr.images.shape[-2:]
    splits[split] = {"kind": kind, "samples": len(arr), "height": int(H), "width": int(W),
                     "views": int(arr.images.shape[1]), "scenes": sorted(set(arr.scene.tolist()))}
