"""Minimal writers of canonical scenes from the real captures in ../shared/data, for the poses
benchmark and tests only (the ingest stage has its own, fuller readers in reconbench.ingest).

Conventions are those of ../shared/data/README.md:
- Strecha `NNNN.jpg.camera`: K (3 rows), distortion (1 row), R camera-to-world (3 rows), centre C,
  `width height`; world-to-camera is R_wc = R^T, t_wc = -R^T C.
- Middlebury `*_par.txt`: `name k11..k33 r11..r33 t1 t2 t3` with P = K [R | t].
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from reconbench.scene import Camera, SceneInfo, write_cameras, write_scene_info


def _write_view(src: Path, dst: Path, cam: Camera, max_size: int) -> Camera:
    img = Image.open(src).convert("RGB")
    if (img.width, img.height) != (cam.width, cam.height):
        raise ValueError(f"{src}: image is {img.width}x{img.height} but its camera says {cam.width}x{cam.height}")
    s = min(1.0, max_size / max(img.width, img.height)) if max_size > 0 else 1.0
    cam = cam.scaled(s) if s < 1.0 else cam
    if s < 1.0:
        img = img.resize((cam.width, cam.height), Image.LANCZOS)
    dst.parent.mkdir(parents=True, exist_ok=True)
    img.save(dst)
    return cam


def strecha_scene(src: str | Path, dst: str | Path, max_size: int = 1600) -> Path:
    """Write a Strecha capture (folder with images/ and gt_dense_cameras/) as a canonical scene."""
    src, dst = Path(src), Path(dst)
    cams = []
    for view, img_path in enumerate(sorted((src / "images").glob("*.jpg"))):
        lines = (src / "gt_dense_cameras" / f"{img_path.name}.camera").read_text().split("\n")
        num = [[float(x) for x in ln.split()] for ln in lines if ln.strip()]
        K, R_cw, C, (w, h) = np.array(num[0:3]), np.array(num[4:7]), np.array(num[7]), num[8]
        cam = Camera(view, int(w), int(h), K[0, 0], K[1, 1], K[0, 2], K[1, 2], R_cw.T, -R_cw.T @ C,
                     image=f"{view:04d}.png")
        cams.append(_write_view(img_path, dst / "images" / f"{view:04d}.png", cam, max_size))
    write_cameras(dst / "cameras.parquet", cams)
    write_scene_info(dst, SceneInfo(name=dst.name, kind="strecha", has_gt_cameras=True, up="-y",
                                    provenance=f"{src} (Strecha et al., CVPR 2008)", license="research use"))
    return dst


def middlebury_scene(src: str | Path, dst: str | Path, max_size: int = 0, views: list[int] | None = None) -> Path:
    """Write a Middlebury multi-view capture (folder with *_par.txt) as a canonical scene.

    `views` picks a subset of the listed views (0-based, in file order); the scene renumbers them.
    """
    src, dst = Path(src), Path(dst)
    par = next(src.glob("*_par.txt"))
    rows = [ln.split() for ln in par.read_text().split("\n")[1:] if ln.strip()]
    rows = [rows[i] for i in views] if views is not None else rows
    cams = []
    for view, r in enumerate(rows):
        v = np.array([float(x) for x in r[1:]])
        K, R, t = v[:9].reshape(3, 3), v[9:18].reshape(3, 3), v[18:21]
        w, h = Image.open(src / r[0]).size
        cam = Camera(view, w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2], R, t, image=f"{view:04d}.png")
        cams.append(_write_view(src / r[0], dst / "images" / f"{view:04d}.png", cam, max_size))
    write_cameras(dst / "cameras.parquet", cams)
    write_scene_info(dst, SceneInfo(name=dst.name, kind="middlebury_mvs", has_gt_cameras=True,
                                    provenance=f"{par} (Seitz et al., CVPR 2006)", license="research use"))
    return dst


def darken_scene(scene_dir: str | Path, contrast: float = 0.2, brightness: float = -5.0, noise: float = 4.0,
                 seed: int = 0) -> Path:
    """Make a written scene's images darker, lower in contrast and noisier, in place (issue 29's hard case).

    Each 8-bit value v becomes round(contrast * v + brightness + N(0, noise^2)), clipped to 0..255: the
    defaults map the temple's 0..255 to about 0..46 with sensor-like noise of 4 levels (20 on the
    original scale). Deterministic: one numpy generator seeded with `seed`, images in name order.
    """
    rng = np.random.default_rng(seed)
    for p in sorted((Path(scene_dir) / "images").glob("*.png")):
        a = np.asarray(Image.open(p).convert("RGB"), dtype=np.float64)
        b = contrast * a + brightness + rng.normal(0.0, noise, a.shape)
        Image.fromarray(np.clip(np.round(b), 0, 255).astype(np.uint8)).save(p)
    return Path(scene_dir)
