"""`pointcloud` source: a `.xyz` (ASCII `x y z ...` per line, metres) or `.ply` file, or a folder of them.

Each cloud becomes a scene with `geometry/points.ply` and no images (run_sfm: false). A single
file gives one scene named after the source; a folder gives `<source>_<file stem>` per file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from tqdm import tqdm

from reconbench.ingest.common import IngestError, license_note, new_scene_dir, parse_options, scene_name
from reconbench.scene import SceneInfo, write_scene_info

CLOUD_EXTENSIONS = (".xyz", ".ply")


@dataclass
class PointCloudOptions:
    provenance: str = ""
    up: str = "z"


def read_xyz(path: Path) -> np.ndarray:
    """(N, 3) float64 points from an ASCII file with at least three numeric columns per line."""
    try:
        pts = np.loadtxt(path, dtype=np.float64, ndmin=2, comments="#")
    except ValueError as e:
        raise IngestError(f"{path}: malformed .xyz point file ({e}); expected 'x y z' numbers per line") from e
    if pts.shape[0] == 0 or pts.shape[1] < 3:
        raise IngestError(f"{path}: no 'x y z' points found (shape {pts.shape})")
    return pts[:, :3]


def load_cloud(path: Path) -> o3d.geometry.PointCloud:
    """Read a .xyz or .ply point cloud; raises IngestError naming the file if empty or non-finite."""
    if path.suffix.lower() == ".xyz":
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(read_xyz(path)))
    else:
        cloud = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(cloud.points)
    if len(pts) == 0:
        raise IngestError(f"{path}: empty or unreadable point cloud")
    if not np.all(np.isfinite(pts)):
        raise IngestError(f"{path}: point cloud has non-finite coordinates")
    return cloud


def read_pointcloud(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(PointCloudOptions, src)
    root = ctx.resolve(src.path)
    if root.is_file():
        files, single = [root], True
    else:
        files = sorted(p for p in root.iterdir() if p.suffix.lower() in CLOUD_EXTENSIONS)
        single = False
    if not files:
        raise IngestError(f"{root}: no point cloud files ({', '.join(CLOUD_EXTENSIONS)})")
    names = []
    for path in tqdm(files, desc=f"ingest {src.name}", unit="cloud", leave=False):
        cloud = load_cloud(path)
        name = src.name if single else scene_name(src.name, path.stem)
        scene_dir = new_scene_dir(scenes_root, name)
        (scene_dir / "geometry").mkdir()
        if not o3d.io.write_point_cloud(str(scene_dir / "geometry" / "points.ply"), cloud, write_ascii=False):
            raise IngestError(f"{scene_dir / 'geometry' / 'points.ply'}: open3d failed to write the cloud")
        pts = np.asarray(cloud.points)
        write_scene_info(scene_dir, SceneInfo(
            name=name, kind="pointcloud", up=opts.up,
            provenance=opts.provenance or f"point cloud {path.name}",
            license=license_note(path), has_gt_cameras=False,
            extra={"source_path": src.path, "file": path.name, "run_sfm": False, "n_points": int(len(pts)),
                   "bbox": [pts.min(0).tolist(), pts.max(0).tolist()]}))
        names.append(name)
    return names
