"""Middlebury sources.

`middlebury_mvs` (Seitz et al., CVPR 2006), e.g. templeSparseRing: `<name>_par.txt` whose first
line is the view count, then per view `img k11..k33 r11..r33 t1 t2 t3` with P = K [R | t]
(world-to-camera). The object's bounding box, given in the folder's README, goes to scene.json.

`middlebury_stereo` (Scharstein & Szeliski, CVPR 2003), e.g. cones: a rectified pair im2 (left)
and im6 (right) with 8-bit disparity maps disp2/disp6 (pixels = value / 4, 0 = unknown). No
calibration ships, so the two cameras use a documented nominal focal length and baseline
(options `focal_px`, `baseline_m`); the disparity maps are the ground truth.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from tqdm import tqdm

from reconbench.ingest.common import (IngestError, fit_scale, image_rel, license_note, load_rgb, new_scene_dir,
                                      parse_options, resize_nearest, resize_to, save_png)
from reconbench.scene import Camera, SceneInfo, write_cameras, write_scene_info

MVS_PROVENANCE = "Seitz, Curless, Diebel, Scharstein, Szeliski, CVPR 2006 (Middlebury multi-view stereo)"
STEREO_PROVENANCE = "Scharstein & Szeliski, CVPR 2003 (Middlebury stereo, 2003 datasets)"
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_TRIPLE = re.compile(rf"\(\s*({_NUM})[\s,]+({_NUM})[\s,]+({_NUM})\s*\)")


@dataclass
class MiddleburyMVSOptions:
    par_file: str = ""          # default: the single *_par.txt in the folder
    # templeSparseRing by inspection: the camera ring lies in a y = const plane above the temple,
    # whose columns run along +y (its bbox is 16 cm tall in y); camera roll varies, so it cannot be voted
    up: str = "y"
    provenance: str = ""


@dataclass
class MiddleburyStereoOptions:
    left: str = "im2.png"
    right: str = "im6.png"
    left_disparity: str = "disp2.pgm"
    right_disparity: str = "disp6.pgm"
    disparity_scale: float = 4.0    # stored value / disparity_scale = disparity in pixels (2003 sets: 4)
    # Nominal, not calibrated: f = image width (about 53 degrees horizontal field of view) and a
    # 10 cm baseline put the cones scene at roughly 0.7-3 m (depth = focal_px * baseline_m / disparity).
    focal_px: float = 0.0           # 0 = image width
    baseline_m: float = 0.1
    provenance: str = ""


def parse_par_file(path: Path) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """Parse a Middlebury `*_par.txt` into [(image name, K (3,3), R (3,3), t (3,))], world-to-camera.

    Raises IngestError naming the file and line when a line is malformed.
    """
    lines = [ln.split() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    if not lines or len(lines[0]) != 1 or not lines[0][0].isdigit():
        raise IngestError(f"{path}: first line must be the number of views")
    n = int(lines[0][0])
    if len(lines) - 1 != n:
        raise IngestError(f"{path}: header says {n} views but {len(lines) - 1} view lines follow")
    out = []
    for lineno, row in enumerate(lines[1:], start=2):
        if len(row) != 22:
            raise IngestError(f"{path}:{lineno}: expected image name + 21 numbers (K, R, t), got {len(row)} fields")
        try:
            v = np.array([float(x) for x in row[1:]])
        except ValueError as e:
            raise IngestError(f"{path}:{lineno}: non-numeric value ({e})") from e
        K, R, t = v[:9].reshape(3, 3), v[9:18].reshape(3, 3), v[18:]
        if abs(np.linalg.det(R) - 1.0) > 1e-3:
            raise IngestError(f"{path}:{lineno}: R is not a rotation (det {np.linalg.det(R):.4f})")
        out.append((row[0], K, R, t))
    return out


def parse_bbox(readme: Path) -> list[list[float]] | None:
    """The first two "(x y z)" triples in a Middlebury README: [[min xyz], [max xyz]], or None."""
    if not readme.is_file():
        return None
    triples = _TRIPLE.findall(readme.read_text(errors="replace"))
    if len(triples) < 2:
        return None
    lo, hi = ([float(x) for x in t] for t in triples[:2])
    return [lo, hi]


def read_middlebury_mvs(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(MiddleburyMVSOptions, src)
    root = ctx.resolve(src.path)
    if opts.par_file:
        par = root / opts.par_file
    else:
        pars = sorted(root.glob("*_par.txt"))
        if len(pars) != 1:
            raise IngestError(f"{root}: expected exactly one *_par.txt, found {[p.name for p in pars]}; "
                              f"set option par_file")
        par = pars[0]
    if not par.is_file():
        raise IngestError(f"{par}: camera parameter file missing")
    views = parse_par_file(par)
    scene_dir = new_scene_dir(scenes_root, src.name)
    cameras = []
    for i, (name, K, R, t) in enumerate(tqdm(views, desc=f"ingest {src.name}", unit="img", leave=False)):
        path = root / name
        if not path.is_file():
            raise IngestError(f"{par}: lists {name} but {path} does not exist")
        img = load_rgb(path, exif_transpose=False)
        if abs(K[0, 1]) > 1e-9:
            raise IngestError(f"{par}: view {name} has skew {K[0, 1]}; skewed intrinsics are not supported")
        cam = Camera(view=i, width=img.width, height=img.height, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2],
                     R=R, t=t, image=image_rel(i), source="gt")
        cam = cam.scaled(fit_scale(cam.width, cam.height, ctx.max_image_size))
        save_png(scene_dir / image_rel(i), resize_to(img, cam.width, cam.height), ctx.png_compress_level)
        cameras.append(cam)
    write_cameras(scene_dir / "cameras.parquet", cameras)
    extra = {"source_path": src.path, "original_files": [v[0] for v in views], "run_sfm": True}
    readmes = sorted(root.glob("README*"))
    bbox = parse_bbox(readmes[0]) if readmes else None
    if bbox is not None:
        extra["bbox"] = bbox
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="middlebury_mvs", up=opts.up,
        provenance=opts.provenance or MVS_PROVENANCE,
        license=license_note(root, "Middlebury multi-view stereo; cite Seitz et al. 2006"),
        has_gt_cameras=True, extra=extra))
    return [src.name]


def read_disparity_pgm(path: Path, scale: float) -> np.ndarray:
    """(H, W) float32 disparity in pixels from an 8-bit Middlebury map: value / scale, 0 -> NaN."""
    try:
        with Image.open(path) as im:
            raw = np.asarray(im.convert("L") if im.mode not in ("L", "I;16") else im).astype(np.float32)
    except OSError as e:
        raise IngestError(f"{path}: cannot read disparity map ({e})") from e
    disp = raw / np.float32(scale)
    disp[raw == 0] = np.nan
    return disp


def resize_disparity(disp: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W) disparity -> (height, width): nearest-neighbour sampling (keeps NaN unknowns unblended),
    values multiplied by the horizontal scale since disparity is measured in pixels."""
    return (resize_nearest(disp, width, height) * (width / disp.shape[1])).astype(np.float32)


def read_middlebury_stereo(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(MiddleburyStereoOptions, src)
    root = ctx.resolve(src.path)
    paths = [root / opts.left, root / opts.right, root / opts.left_disparity, root / opts.right_disparity]
    for p in paths:
        if not p.is_file():
            raise IngestError(f"{p}: missing (middlebury_stereo needs {[q.name for q in paths]})")
    left, right = load_rgb(paths[0], exif_transpose=False), load_rgb(paths[1], exif_transpose=False)
    disps = [read_disparity_pgm(paths[2], opts.disparity_scale), read_disparity_pgm(paths[3], opts.disparity_scale)]
    for img, d, p in zip((left, right), disps, paths[2:]):
        if d.shape != (img.height, img.width):
            raise IngestError(f"{p}: disparity is {d.shape[1]}x{d.shape[0]} but its image is {img.width}x{img.height}")
    w, h = left.size
    f = opts.focal_px or float(w)
    cx, cy = (w - 1) / 2.0, (h - 1) / 2.0
    # Rectified pair: both cameras share orientation; the right centre is baseline_m along +x.
    cams = [Camera(0, w, h, f, f, cx, cy, np.eye(3), np.zeros(3), image_rel(0), source="gt"),
            Camera(1, w, h, f, f, cx, cy, np.eye(3), np.array([-opts.baseline_m, 0.0, 0.0]), image_rel(1),
                   source="gt")]
    s = fit_scale(w, h, ctx.max_image_size)
    if s != 1.0:
        cams = [c.scaled(s) for c in cams]
        disps = [resize_disparity(d, cams[0].width, cams[0].height) for d in disps]
        left, right = (resize_to(im, cams[0].width, cams[0].height) for im in (left, right))
    scene_dir = new_scene_dir(scenes_root, src.name)
    for i, img in enumerate((left, right)):
        save_png(scene_dir / image_rel(i), img, ctx.png_compress_level)
    (scene_dir / "geometry").mkdir()
    for name, d in zip(("disp2.npy", "disp6.npy"), disps):
        np.save(scene_dir / "geometry" / name, d.astype(np.float32))
    write_cameras(scene_dir / "cameras.parquet", cams)
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="middlebury_stereo", up="-y",
        provenance=opts.provenance or STEREO_PROVENANCE,
        license=license_note(root, "Middlebury stereo 2003; cite Scharstein & Szeliski 2003"),
        has_gt_cameras=True,
        extra={"source_path": src.path, "run_sfm": False, "rectified": True,
               "disparity": {"images/0000.png": "geometry/disp2.npy", "images/0001.png": "geometry/disp6.npy",
                             "units": "pixels", "unknown": "NaN",
                             "convention": "x_right = x_left - d (left map); x_left = x_right + d (right map)"},
               "focal_px": cams[0].fx, "baseline_m": opts.baseline_m, "scale": s, "calibration": "nominal (none ships)",
               "depth_from_disparity": "depth = focal_px * baseline_m / disparity (nominal units)"}))
    return [src.name]
