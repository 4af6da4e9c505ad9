"""The hard sparse ring (issue 14 item 2): a dark, low-texture object on black, 16 views, registers."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from reconbench.poses import PosesConfig, run_poses
from reconbench.synthetic.dark_ring import DarkRingConfig, write_dark_ring


@pytest.fixture(scope="module")
def dark_ring(tmp_path_factory):
    root = tmp_path_factory.mktemp("dark")
    write_dark_ring(root / "scenes" / "dark_ring", DarkRingConfig(), seed=0)
    return root


def test_dark_ring_is_dark_sparse_and_deterministic(dark_ring, tmp_path):
    img = np.asarray(Image.open(dark_ring / "scenes" / "dark_ring" / "images" / "0000.png"))
    fg = img.sum(axis=2) > 0
    assert img.shape == (480, 640, 3) and 0.1 < fg.mean() < 0.4  # object on a black background
    assert img[fg].mean() < 50 and np.all(img[~fg] == 0)          # dark surface, black elsewhere
    again = write_dark_ring(tmp_path / "dark_ring", DarkRingConfig(), seed=0)
    assert (again / "images" / "0007.png").read_bytes() == \
        (dark_ring / "scenes" / "dark_ring" / "images" / "0007.png").read_bytes()


def test_dark_ring_registers_with_accurate_poses(dark_ring):
    # the default config, without the second (uncalibrated) run this test does not score
    m = run_poses(PosesConfig(uncalibrated=False), dark_ring / "scenes", dark_ring / "out")["scenes"]["dark_ring"]
    log = (dark_ring / "out" / "dark_ring" / "log.txt").read_text()
    first = int(log.split("rescue pass: ")[1].split("/")[0])
    assert first < 12, "the first pass alone should fail on this scene (that is what makes it a test case)"
    assert m["num_registered"] >= 15 and m["status"] == "ok"
    assert m["auc@20"] >= 0.9 and m["auc@5"] >= 0.8
    assert m["center_err_median_m"] < 0.005  # object 0.1 m across, ring radius 0.35 m


def test_dark_ring_is_an_ingest_kind(tmp_path):
    from reconbench.config import from_dict
    from reconbench.ingest import IngestConfig, run_ingest
    from reconbench.scene import Scene

    cfg = from_dict(IngestConfig, {"sources": [{"name": "dr", "kind": "synthetic_dark_ring",
                                                "options": {"n_views": 3, "width": 64, "height": 48}}]}, "ingest")
    assert run_ingest(cfg, tmp_path / "scenes", seed=0, repo_root=tmp_path) == ["dr"]
    scene = Scene.open(tmp_path / "scenes" / "dr")
    assert len(scene.image_paths()) == 3 and len(scene.cameras()) == 3 and scene.info.has_gt_cameras
    depth = scene.load_depth(0)  # the object at about the ring radius, NaN on the background
    assert np.isnan(depth).any() and 0.25 < np.nanmedian(depth) < 0.35
