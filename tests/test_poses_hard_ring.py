"""Issue 29: the real templeSparseRing made darker, lower in contrast and noisier registers all 16 views with
accurate poses; a ring where fewer than half the views can be posed fails with its reason and count, its
partial poses kept out of the way downstream, and the run goes on."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from reconbench.poses import PosesConfig, check_registration, run_poses
from reconbench.poses.fixtures import darken_scene, middlebury_scene
from reconbench.scene import read_cameras

# the real capture's ring order of three neighbouring views (file order is not ring order: views 0 and 10
# of templeSR_par.txt share one centre, 1 - 0 - 9 are 24 degrees apart in turn)
NEIGHBOURS = [1, 0, 9]


@pytest.fixture(scope="module")
def dark_temple(shared_data, tmp_path_factory):
    root = tmp_path_factory.mktemp("dark_temple")
    d = middlebury_scene(shared_data / "middlebury_mvs" / "templeSparseRing", root / "scenes" / "dark_temple")
    darken_scene(d, seed=0)
    return root


def test_darkened_temple_is_dark_noisy_and_deterministic(dark_temple, shared_data, tmp_path):
    img = np.asarray(Image.open(dark_temple / "scenes" / "dark_temple" / "images" / "0003.png"), dtype=float)
    orig = np.asarray(Image.open(shared_data / "middlebury_mvs" / "templeSparseRing" / "templeSR0004.png"), dtype=float)
    assert img.max() < 0.3 * orig.max() and img.mean() < 0.3 * orig.mean()
    assert (img[orig.sum(2) == 0] > 0).mean() > 0.05  # noise on the black background too (clipped below 0)
    again = darken_scene(middlebury_scene(shared_data / "middlebury_mvs" / "templeSparseRing", tmp_path / "d"), seed=0)
    assert (again / "images" / "0007.png").read_bytes() == \
        (dark_temple / "scenes" / "dark_temple" / "images" / "0007.png").read_bytes()


def test_darkened_temple_registers_all_views_accurately(dark_temple):
    m = run_poses(PosesConfig(uncalibrated=False), dark_temple / "scenes", dark_temple / "out")["scenes"]["dark_temple"]
    log = (dark_temple / "out" / "dark_temple" / "log.txt").read_text()
    first = int(log.split("rescue pass: ")[1].split("/")[0])
    assert first < 8, "the first pass alone fails on this capture (what makes it a test case)"
    assert m["status"] == "ok" and m["num_registered"] == 16, m
    assert m["auc@20"] >= 0.9 and m["auc@5"] >= 0.6, m
    assert m["num_gated"] == 0  # the pose gate passes accurate poses
    assert len(read_cameras(dark_temple / "out" / "dark_temple" / "cameras.parquet")) == 16


def test_ring_with_most_views_noise_fails_keeps_partial_poses_and_the_run_goes_on(shared_data, tmp_path):
    src = shared_data / "middlebury_mvs" / "templeSparseRing"
    bad = middlebury_scene(src, tmp_path / "scenes" / "a_half_noise", views=NEIGHBOURS + [2, 3, 4, 5])
    rng = np.random.default_rng(0)
    for k in range(3, 7):  # 4 of 7 views replaced by noise: at most 3 can be posed
        Image.fromarray(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)).save(bad / "images" / f"{k:04d}.png")
    middlebury_scene(src, tmp_path / "scenes" / "b_good", views=NEIGHBOURS)
    # without the rescue pass (the darkened-ring test above covers it): noise images at its low threshold
    # give 8192 features each, a minute of extraction and guided matching for the same failure
    cfg = PosesConfig(uncalibrated=False, rescue=False)
    metrics = run_poses(cfg, tmp_path / "scenes", tmp_path / "out")
    m = metrics["scenes"]["a_half_noise"]
    assert m["status"] == "failed" and m["num_registered"] < 4, m
    assert f"{m['num_registered']}/7" in m["reason"] and "partial" in m["reason"], m
    out = tmp_path / "out" / "a_half_noise"
    assert not (out / "cameras.parquet").exists() and not (out / "sparse.ply").exists()  # never read downstream
    assert m["num_registered"] == 3  # the three real views, kept for inspection
    assert sorted(c.view for c in read_cameras(out / "partial" / "cameras.parquet")) == [0, 1, 2]
    assert metrics["scenes"]["b_good"]["status"] == "ok"  # the run went on
    assert check_registration(metrics, cfg) == 1.0       # judged on the scenes that passed; no raise
    with pytest.raises(Exception, match="a_half_noise: registered"):
        check_registration(metrics, PosesConfig(failed_scene_policy="fail"))
