"""`colmap` source: an existing COLMAP sparse model (cameras/images/points3D, .bin or .txt) and its images.

Registered images become views (sorted by image name), points3D become `geometry/points.ply`.
Pixel convention: COLMAP puts the centre of the top-left pixel at (0.5, 0.5), this project (OpenCV)
at (0, 0), so cx, cy are shifted by -0.5. Supported camera models are the pinhole ones with OpenCV
distortion (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import open3d as o3d
from tqdm import tqdm

from reconbench.ingest.common import (IngestError, fit_scale, image_rel, license_note, load_rgb, new_scene_dir,
                                      parse_options, resize_to, save_png, up_from_cameras)
from reconbench.scene import Camera, SceneInfo, write_cameras, write_scene_info


@dataclass
class ColmapOptions:
    images: str = ""                        # image folder (relative to the repo root); default: found next to the model
    source: Literal["gt", "sfm"] = "gt"     # how downstream stages should treat these cameras
    provenance: str = ""


def colmap_intrinsics(model: str, params: np.ndarray) -> tuple[float, float, float, float, tuple[float, ...]]:
    """COLMAP camera `model` + `params` -> (fx, fy, cx, cy, OpenCV dist) with OpenCV pixel centres.

    >>> colmap_intrinsics("PINHOLE", np.array([500.0, 510.0, 320.5, 240.5]))
    (500.0, 510.0, 320.0, 240.0, ())
    """
    p = [float(v) for v in params]
    if model == "SIMPLE_PINHOLE":
        f, cx, cy = p
        fx, fy, dist = f, f, ()
    elif model == "PINHOLE":
        fx, fy, cx, cy = p
        dist = ()
    elif model == "SIMPLE_RADIAL":
        f, cx, cy, k = p
        fx, fy, dist = f, f, (k, 0.0, 0.0, 0.0)
    elif model == "RADIAL":
        f, cx, cy, k1, k2 = p
        fx, fy, dist = f, f, (k1, k2, 0.0, 0.0)
    elif model == "OPENCV":
        fx, fy, cx, cy = p[:4]
        dist = tuple(p[4:8])
    elif model == "FULL_OPENCV":
        fx, fy, cx, cy = p[:4]
        dist = tuple(p[4:12])
    else:
        raise IngestError(f"COLMAP camera model {model} is not supported; undistort the model first "
                          f"(colmap image_undistorter) or use a pinhole/OpenCV model")
    if dist and not any(dist):
        dist = ()
    return fx, fy, cx - 0.5, cy - 0.5, dist


def find_image_dir(model_dir: Path) -> Path | None:
    """COLMAP layouts keep images at <project>/images with the model at <project>/sparse[/0]."""
    for d in (model_dir / "images", model_dir.parent / "images", model_dir.parent.parent / "images"):
        if d.is_dir():
            return d
    return None


def is_colmap_model(folder: Path) -> bool:
    return any((folder / f"cameras{ext}").is_file() and (folder / f"images{ext}").is_file() for ext in (".bin", ".txt"))


def read_colmap(src, scenes_root: Path, ctx) -> list[str]:
    import pycolmap

    opts = parse_options(ColmapOptions, src)
    model_dir = ctx.resolve(src.path)
    for sub in ("sparse/0", "sparse"):  # a COLMAP project folder instead of the model folder itself
        if not is_colmap_model(model_dir) and is_colmap_model(model_dir / sub):
            model_dir = model_dir / sub
    if not is_colmap_model(model_dir):
        raise IngestError(f"{model_dir}: not a COLMAP model folder (needs cameras.bin/images.bin or .txt)")
    try:
        rec = pycolmap.Reconstruction(str(model_dir))
    except Exception as e:  # pycolmap raises RuntimeError/ValueError on malformed models
        raise IngestError(f"{model_dir}: pycolmap cannot read the model ({e})") from e
    image_dir = ctx.resolve(opts.images) if opts.images else find_image_dir(model_dir)
    if image_dir is None or not image_dir.is_dir():
        raise IngestError(f"{model_dir}: image folder not found; set option images: <folder>")
    images = sorted((img for img in rec.images.values() if img.has_pose), key=lambda img: img.name)
    if not images:
        raise IngestError(f"{model_dir}: the model has no registered images")
    scene_dir = new_scene_dir(scenes_root, src.name)
    cameras, names = [], []
    for i, img in enumerate(tqdm(images, desc=f"ingest {src.name}", unit="img", leave=False)):
        cam = rec.cameras[img.camera_id]
        fx, fy, cx, cy, dist = colmap_intrinsics(cam.model.name, np.asarray(cam.params))
        pose = img.cam_from_world()
        path = image_dir / img.name
        if not path.is_file():
            raise IngestError(f"{model_dir}: image {img.name} of the model is missing from {image_dir}")
        rgb = load_rgb(path, exif_transpose=False)
        if rgb.size != (cam.width, cam.height):
            raise IngestError(f"{path}: image is {rgb.width}x{rgb.height} but COLMAP camera {img.camera_id} "
                              f"is {cam.width}x{cam.height}")
        c = Camera(i, cam.width, cam.height, fx, fy, cx, cy, pose.rotation.matrix(), np.asarray(pose.translation),
                   image_rel(i), dist, opts.source)
        c = c.scaled(fit_scale(c.width, c.height, ctx.max_image_size))
        save_png(scene_dir / image_rel(i), resize_to(rgb, c.width, c.height), ctx.png_compress_level)
        cameras.append(c)
        names.append(img.name)
    write_cameras(scene_dir / "cameras.parquet", cameras)
    n_points = rec.num_points3D()
    if n_points:
        xyz = np.array([p.xyz for p in rec.points3D.values()], dtype=np.float64)
        rgb = np.array([p.color for p in rec.points3D.values()], dtype=np.float64) / 255.0
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        cloud.colors = o3d.utility.Vector3dVector(rgb)
        (scene_dir / "geometry").mkdir()
        o3d.io.write_point_cloud(str(scene_dir / "geometry" / "points.ply"), cloud)
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="colmap", up=up_from_cameras(cameras) or "unknown",
        provenance=opts.provenance or f"COLMAP model {src.path}",
        license=license_note(model_dir), has_gt_cameras=opts.source == "gt",
        extra={"source_path": src.path, "image_dir": os.path.relpath(image_dir, ctx.repo_root), "original_files": names,
               "camera_source": opts.source, "n_points": int(n_points), "run_sfm": opts.source != "gt",
               "units_note": "COLMAP models are metric only if the capture was scaled; check before use"}))
    return [src.name]
