"""`reconbench export SCENE --format colmap|nerfstudio|ply|splat DIR`: standard files from a scene's cameras
(data/scenes/<scene>, or the poses stage's SfM cameras when the scene has no ground truth) and its
reconstruction (data/reconstructions/<source>/).

- colmap: `cameras.txt`, `images.txt`, `points3D.txt` (COLMAP's text model; `pycolmap.Reconstruction(DIR)`
  reads it) with every posed image, PINHOLE cameras at the scene's image size, the sparse (else fused) points
  without tracks, and `images/` holding the scene's images under the names the model uses;
- nerfstudio: `transforms.json` (per-frame intrinsics at the images' stored size, camera-to-world in the
  OpenGL convention: x right, y up, z back) and `images/`;
- ply: the fused clouds and the mesh as they are;
- splat: `gaussians.ply`, the scene's 3D Gaussians in the standard 3D Gaussian Splatting PLY layout (x y z
  nx ny nz f_dc_0..2 opacity scale_0..2 rot_0..3, float32; reconstruct.gaussians) as the reconstruct stage
  wrote them: initialised from the fused cloud, not fitted.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from reconbench.scene import Camera, Scene, read_cameras

FORMATS = ("colmap", "nerfstudio", "ply", "splat")


class ExportError(ValueError):
    """A scene cannot be exported (missing scene, cameras or products); the message names the fix."""


def _rot_to_qvec(R: np.ndarray) -> np.ndarray:
    """(w, x, y, z) unit quaternion of a rotation matrix (COLMAP's order)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


def scene_cameras(root: Path, scene: str) -> tuple[Scene, list[Camera], str]:
    """(scene, cameras sorted by view, "gt"|"sfm") for `scene` under the checkout `root`."""
    d = root / "data" / "scenes" / scene
    if not (d / "scene.json").is_file():
        raise ExportError(f"scene {scene!r} not found under {d.parent}; run `reconbench ingest` / `reconbench run` "
                          f"first (scenes: {sorted(p.name for p in d.parent.iterdir() if p.is_dir()) if d.parent.is_dir() else []})")
    sc = Scene.open(d)
    cams = sc.cameras() if sc.info.has_gt_cameras else []
    source = "gt"
    if not cams:
        p = root / "data" / "poses" / scene / "cameras.parquet"
        if not p.is_file():
            raise ExportError(f"scene {scene!r} has no cameras: no ground truth and no SfM result at {p}")
        cams, source = read_cameras(p), "sfm"
    return sc, sorted(cams, key=lambda c: c.view), source


def reconstruction_dir(root: Path, sc: Scene) -> Path | None:
    """data/reconstructions/<source>[/<scene>] of the scene, None when not reconstructed."""
    src = sc.info.extra.get("source", sc.name)
    base = root / "data" / "reconstructions" / src
    for d in (base / sc.name, base):
        if (d / "mesh.ply").exists() or any(d.glob("fused_*.ply")):
            return d
    return None


def _copy_images(sc: Scene, cams: list[Camera], out: Path) -> list[str]:
    paths = sc.image_paths()
    (out / "images").mkdir(parents=True, exist_ok=True)
    names = []
    for c in cams:
        name = f"{c.view:04d}.png"
        shutil.copy2(paths[c.view], out / "images" / name)
        names.append(name)
    return names


def _points(root: Path, sc: Scene) -> tuple[np.ndarray, np.ndarray]:
    from reconbench.reconstruct.run import read_colored_ply

    rec = reconstruction_dir(root, sc)
    for p in ([rec / "sparse.ply"] if rec else []) + [root / "data" / "poses" / sc.name / "sparse.ply"] + \
            (sorted(rec.glob("fused_*.ply")) if rec else []):
        if p.is_file():
            return read_colored_ply(p)
    return np.zeros((0, 3)), np.zeros((0, 3))


def export_colmap(root: Path, scene: str, out: Path) -> dict:
    sc, cams, source = scene_cameras(root, scene)
    names = _copy_images(sc, cams, out)
    cam_lines = ["# Camera list with one line of data per camera:", "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]"]
    img_lines = ["# Image list with two lines of data per image:",
                 "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME", "#   POINTS2D[] as (X, Y, POINT3D_ID)"]
    for k, (c, name) in enumerate(zip(cams, names), start=1):
        # COLMAP puts the first pixel's corner at (0, 0); reconbench (OpenCV) its centre: cx + 0.5
        cam_lines.append(f"{k} PINHOLE {c.width} {c.height} {c.fx!r} {c.fy!r} {c.cx + 0.5!r} {c.cy + 0.5!r}")
        q = _rot_to_qvec(c.R)
        img_lines.append(f"{k} {' '.join(repr(float(v)) for v in q)} {' '.join(repr(float(v)) for v in c.t)} {k} {name}")
        img_lines.append("")
    pts, cols = _points(root, sc)
    rgb = np.clip(np.round(cols * 255), 0, 255).astype(int)
    pt_lines = ["# 3D point list with one line of data per point:",
                "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"]
    pt_lines += [f"{i + 1} {p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]} 0" for i, (p, c) in
                 enumerate(zip(pts.tolist(), rgb.tolist()))]
    for fname, lines in (("cameras.txt", cam_lines), ("images.txt", img_lines), ("points3D.txt", pt_lines)):
        (out / fname).write_text("\n".join(lines) + "\n")
    return {"format": "colmap", "images": len(cams), "points": int(len(pts)), "cameras": source}


def export_nerfstudio(root: Path, scene: str, out: Path) -> dict:
    sc, cams, source = scene_cameras(root, scene)
    names = _copy_images(sc, cams, out)
    frames = []
    flip = np.diag([1.0, -1.0, -1.0, 1.0])   # OpenCV camera axes -> OpenGL (y up, z back)
    for c, name in zip(cams, names):
        c2w = np.linalg.inv(c.world_to_cam) @ flip
        frames.append({"file_path": f"images/{name}", "transform_matrix": c2w.tolist(),
                       "fl_x": c.fx, "fl_y": c.fy, "cx": c.cx + 0.5, "cy": c.cy + 0.5, "w": c.width, "h": c.height})
    doc = {"camera_model": "OPENCV", "frames": frames,
           "reconbench": {"scene": scene, "cameras": source,
                          "scale": "arbitrary (SfM)" if source == "sfm" else sc.info.units}}
    rec = reconstruction_dir(root, sc)
    if rec is not None and (rec / "sparse.ply").is_file():
        shutil.copy2(rec / "sparse.ply", out / "sparse_pc.ply")
        doc["ply_file_path"] = "sparse_pc.ply"
    (out / "transforms.json").write_text(json.dumps(doc, indent=2) + "\n")
    return {"format": "nerfstudio", "frames": len(frames), "cameras": source}


def export_ply(root: Path, scene: str, out: Path) -> dict:
    d = root / "data" / "scenes" / scene
    if not (d / "scene.json").is_file():
        raise ExportError(f"scene {scene!r} not found under {d.parent}")
    rec = reconstruction_dir(root, Scene.open(d))
    if rec is None:
        raise ExportError(f"scene {scene!r} has no reconstruction (fused cloud or mesh); run `reconbench run` "
                          f"(stage reconstruct@<source>) or see its manifest.json for what is missing")
    files = sorted(p for p in rec.glob("*.ply") if p.name != "gaussians.ply")   # that one is --format splat
    for p in files:
        shutil.copy2(p, out / p.name)
    return {"format": "ply", "files": [p.name for p in files]}


def export_splat(root: Path, scene: str, out: Path) -> dict:
    d = root / "data" / "scenes" / scene
    if not (d / "scene.json").is_file():
        raise ExportError(f"scene {scene!r} not found under {d.parent}")
    sc = Scene.open(d)
    rec = reconstruction_dir(root, sc)
    if rec is None or not (rec / "gaussians.ply").is_file():
        why = ""
        base = root / "data" / "reconstructions" / sc.info.extra.get("source", sc.name)
        if (base / "manifest.json").is_file():
            entry = json.loads((base / "manifest.json").read_text()).get("scenes", {}).get(sc.name, {})
            why = "; ".join(m["reason"] for m in entry.get("missing", []) if m.get("product") == "gaussians")
        raise ExportError(f"scene {scene!r} has no gaussians.ply" + (f": {why}" if why else "") +
                          "; run `reconbench run` (stage reconstruct@<source>) or see its manifest.json")
    shutil.copy2(rec / "gaussians.ply", out / "gaussians.ply")
    from reconbench.reconstruct.gaussians import read_splat_ply

    names, vals = read_splat_ply(out / "gaussians.ply")
    return {"format": "splat", "files": ["gaussians.ply"], "gaussians": int(len(vals)), "properties": names}


def export_scene(root: str | Path, scene: str, fmt: str, out: str | Path) -> dict:
    """Write `scene` in format `fmt` into folder `out` (created); returns a summary dict."""
    if fmt not in FORMATS:
        raise ExportError(f"unknown export format {fmt!r}; valid: {list(FORMATS)}")
    root, out = Path(root), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return {"colmap": export_colmap, "nerfstudio": export_nerfstudio, "ply": export_ply,
            "splat": export_splat}[fmt](root, scene, out)
