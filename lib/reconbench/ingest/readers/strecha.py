"""`strecha` source: Strecha et al. (CVPR 2008) posed captures, e.g. fountain-P11, Herz-Jesus-P8.

Layout: `images/NNNN.jpg` and `gt_dense_cameras/NNNN.jpg.camera`. A .camera file has 9 lines:
K (3 rows), radial distortion (`0 0 0`, images are undistorted), R (3 rows), camera centre C
(world metres), `width height`. R is camera-to-world, so world-to-camera is R^T, t = -R^T C.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from reconbench.ingest.common import (IngestError, fit_scale, image_rel, license_note, load_rgb, new_scene_dir,
                                      parse_options, resize_to, save_png, up_from_cameras)
from reconbench.scene import Camera, SceneInfo, write_cameras, write_scene_info

PROVENANCE = "Strecha et al., CVPR 2008 (EPFL CVLab), via openMVG SfM_quality_evaluation"
_ROW_LENGTHS = (3, 3, 3, 3, 3, 3, 3, 3, 2)


@dataclass
class StrechaOptions:
    provenance: str = ""


def parse_strecha_camera(path: Path, view: int = 0, image: str = "") -> Camera:
    """Read one Strecha .camera file into a world-to-camera `Camera` (full resolution).

    Raises IngestError naming the file if it is missing, has the wrong shape, or R is not a rotation.
    """
    if not path.is_file():
        raise IngestError(f"{path}: camera file missing; every image needs gt_dense_cameras/<image>.camera")
    rows = [ln.split() for ln in path.read_text(errors="replace").splitlines() if ln.strip()]
    try:
        values = [[float(v) for v in row] for row in rows]
    except ValueError as e:
        raise IngestError(f"{path}: malformed camera file, non-numeric value ({e})") from e
    if tuple(len(r) for r in values) != _ROW_LENGTHS:
        raise IngestError(f"{path}: malformed camera file, expected 9 lines of 3,3,3,3,3,3,3,3,2 numbers "
                          f"(K, distortion, R, C, width height), got {[len(r) for r in values]}")
    K = np.array(values[0:3])
    R_c2w = np.array(values[4:7])
    C = np.array(values[7])
    width, height = int(values[8][0]), int(values[8][1])
    if not np.all(np.isfinite(K)) or not np.all(np.isfinite(R_c2w)) or not np.all(np.isfinite(C)):
        raise IngestError(f"{path}: malformed camera file, non-finite values")
    if abs(np.linalg.det(R_c2w) - 1.0) > 1e-3 or np.abs(R_c2w @ R_c2w.T - np.eye(3)).max() > 1e-3:
        raise IngestError(f"{path}: lines 5-7 are not a rotation matrix (det {np.linalg.det(R_c2w):.4f})")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or width <= 0 or height <= 0:
        raise IngestError(f"{path}: non-positive focal length or image size")
    R = R_c2w.T
    return Camera(view=view, width=width, height=height, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2],
                  R=R, t=-R @ C, image=image, dist=tuple(values[3]) if any(values[3]) else (), source="gt")


def read_strecha(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(StrechaOptions, src)
    root = ctx.resolve(src.path)
    img_dir, cam_dir = root / "images", root / "gt_dense_cameras"
    if not img_dir.is_dir() or not cam_dir.is_dir():
        raise IngestError(f"{root}: not a Strecha folder (needs images/ and gt_dense_cameras/)")
    files = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
    if not files:
        raise IngestError(f"{img_dir}: no images")
    scene_dir = new_scene_dir(scenes_root, src.name)
    cameras, names = [], []
    for i, path in enumerate(tqdm(files, desc=f"ingest {src.name}", unit="img", leave=False)):
        cam = parse_strecha_camera(cam_dir / f"{path.name}.camera", view=i, image=image_rel(i))
        img = load_rgb(path, exif_transpose=False)  # the calibration refers to the stored pixel grid
        if img.size != (cam.width, cam.height):
            raise IngestError(f"{path}: image is {img.size[0]}x{img.size[1]} but its .camera file says "
                              f"{cam.width}x{cam.height}")
        cam = cam.scaled(fit_scale(cam.width, cam.height, ctx.max_image_size))
        save_png(scene_dir / image_rel(i), resize_to(img, cam.width, cam.height), ctx.png_compress_level)
        cameras.append(cam)
        names.append(path.name)
    write_cameras(scene_dir / "cameras.parquet", cameras)
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="strecha", up=up_from_cameras(cameras) or "unknown",
        provenance=opts.provenance or PROVENANCE,
        license=license_note(root, "research use; cite Strecha et al. 2008"), has_gt_cameras=True,
        extra={"source_path": src.path, "original_files": names, "run_sfm": True}))
    return [src.name]
