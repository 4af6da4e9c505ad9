"""User calibration of an `images` source (OpenCV YAML, COLMAP cameras.txt, K + dist) used by SfM as a fixed prior."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from test_poses import render_ring

from reconbench.config import ConfigError
from reconbench.ingest import IngestContext, IngestError, SourceConfig
from reconbench.ingest.readers.images import read_colmap_cameras_txt, read_images, read_opencv_yaml
from reconbench.poses import PosesConfig, run_poses
from reconbench.scene import read_cameras, read_scene_info

OPENCV_YAML = """%YAML:1.0
---
calibration_time: "2024-01-01"
image_width: 400
image_height: 300
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 350.5, 0., 199.25, 0., 351.5, 149.75, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.1, 0.02, 0.001, -0.002, 0.003 ]
avg_reprojection_error: 0.2
"""

COLMAP_TXT = """# Camera list with one line of data per camera:
#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]
1 OPENCV 400 300 350.5 351.5 199.75 150.25 -0.1 0.02 0.001 -0.002
"""


def test_calibration_files_parse_to_known_values(tmp_path):
    (tmp_path / "calib.yaml").write_text(OPENCV_YAML)
    c = read_opencv_yaml(tmp_path / "calib.yaml")
    assert (c.fx, c.fy, c.cx, c.cy, c.size) == (350.5, 351.5, 199.25, 149.75, (400, 300))
    assert c.dist == (-0.1, 0.02, 0.001, -0.002, 0.003)
    (tmp_path / "cameras.txt").write_text(COLMAP_TXT)
    c = read_colmap_cameras_txt(tmp_path / "cameras.txt")
    # COLMAP's pixel centres are at +0.5: OpenCV's principal point is 0.5 px smaller
    assert (c.fx, c.fy, c.cx, c.cy, c.size) == (350.5, 351.5, 199.25, 149.75, (400, 300))
    assert c.dist == (-0.1, 0.02, 0.001, -0.002)
    (tmp_path / "two.txt").write_text(COLMAP_TXT + "2 PINHOLE 10 10 1 1 5 5\n")
    with pytest.raises(IngestError, match="two.txt: expected exactly one camera"):
        read_colmap_cameras_txt(tmp_path / "two.txt")


def photos(folder: Path, n: int, size: tuple[int, int]) -> None:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k in range(n):
        Image.fromarray(rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(folder / f"{k}.png")


def test_calibration_scaled_with_the_photos_and_checked(tmp_path):
    photos(tmp_path / "p", 3, (400, 300))
    (tmp_path / "calib.yaml").write_text(OPENCV_YAML)
    ctx = IngestContext(seed=0, max_image_size=200, repo_root=tmp_path)
    read_images(SourceConfig("a", "images", "p", options={"calibration": "calib.yaml"}), tmp_path / "s", ctx)
    cal = read_scene_info(tmp_path / "s" / "a").extra["calibration"]
    assert (cal["width"], cal["height"]) == (200, 150)
    assert cal["fx"] == pytest.approx(350.5 / 2) and cal["cx"] == pytest.approx((199.25 + 0.5) / 2 - 0.5)
    assert cal["dist"] == [-0.1, 0.02, 0.001, -0.002, 0.003]  # unitless: unchanged by the resize
    # K option: given at the photos' own size unless calibration_size says otherwise
    read_images(SourceConfig("b", "images", "p", options={"K": [350.0, 350.0, 199.5, 149.5]}), tmp_path / "s", ctx)
    cal = read_scene_info(tmp_path / "s" / "b").extra["calibration"]
    assert (cal["fx"], cal["cx"], cal["dist"]) == (175.0, 99.5, [])
    with pytest.raises(IngestError, match=r"0.png: photo is 400x300 but the calibration is for 800x600"):
        read_images(SourceConfig("c", "images", "p", options={"K": [1, 1, 1, 1], "calibration_size": [800, 600]}),
                    tmp_path / "s", ctx)
    with pytest.raises(ConfigError, match="either `calibration`"):
        read_images(SourceConfig("d", "images", "p", options={"K": [1, 1, 1, 1], "calibration": "calib.yaml"}),
                    tmp_path / "s", ctx)
    with pytest.raises(IngestError, match="nope.yaml does not exist"):
        read_images(SourceConfig("e", "images", "p", options={"calibration": "nope.yaml"}), tmp_path / "s", ctx)


def test_poses_hold_a_user_calibration_fixed(tmp_path):
    ring = render_ring(tmp_path / "render", views=range(6))
    gt = read_cameras(ring / "cameras.parquet")
    (tmp_path / "photos").mkdir()
    for p in sorted((ring / "images").iterdir()):
        shutil.copy(p, tmp_path / "photos" / p.name)
    g = gt[0]
    (tmp_path / "cameras.txt").write_text(f"1 PINHOLE {g.width} {g.height} {g.fx} {g.fy} {g.cx + 0.5} {g.cy + 0.5}\n")
    ctx = IngestContext(seed=0, max_image_size=1600, repo_root=tmp_path)
    read_images(SourceConfig("mine", "images", "photos", options={"calibration": "cameras.txt"}), tmp_path / "s", ctx)
    m = run_poses(PosesConfig(), tmp_path / "s", tmp_path / "out")["scenes"]["mine"]
    assert m["status"] == "ok" and m["num_registered"] == 6
    est = read_cameras(tmp_path / "out" / "mine" / "cameras.parquet")
    assert np.allclose([(e.fx, e.fy, e.cx, e.cy) for e in est], [(g.fx, g.fy, g.cx, g.cy)] * 6)
    assert "intrinsics prior (fixed)" in (tmp_path / "out" / "mine" / "log.txt").read_text()
