"""Poses are deterministic for a fixed seed at a pinned thread count (issue 9, item 12).

COLMAP's multi-threaded extractor gives images database ids in the order its threads finish;
`canonical_ids` renumbers them in name order. The check: extracting in a shuffled order and
renumbering gives exactly the SfM result of extracting in name order; reruns on one thread are bitwise
equal, and reruns on two threads (pinned, not "all": the count, and so the floats, must not depend on
the machine) agree to 1e-3 relative: with several threads COLMAP's solvers sum in thread order, and two
runs differ by about 1e-4 relative (conftest.shrink_tiny, issue 9 item 12).
"""

import sqlite3
import tempfile
from pathlib import Path

import numpy as np
import pycolmap
import pytest
from test_poses import render_ring

from reconbench.poses import PosesConfig
from reconbench.poses.sfm import canonical_ids, extraction_options, mapping_options, matching_options, run_sfm


@pytest.fixture(scope="module")
def ring(tmp_path_factory):
    return render_ring(tmp_path_factory.mktemp("det") / "ring", views=range(8))


def sfm_after_extraction_order(ring: Path, names: list[str], order: list[str], cfg: PosesConfig) -> np.ndarray:
    """Extract in `order`, renumber to `names`, match, map: (n, 13) rows R, t, f of every image."""
    with tempfile.TemporaryDirectory() as work:
        db = Path(work) / "db.db"
        for n in order:  # one image per call: database ids follow `order`
            pycolmap.extract_features(db, ring / "images", image_names=[n], camera_mode=pycolmap.CameraMode.SINGLE,
                                      extraction_options=extraction_options(cfg), device=pycolmap.Device.cpu)
        ids = dict(sqlite3.connect(db).execute("SELECT name, image_id FROM images").fetchall())
        assert ids == {n: k + 1 for k, n in enumerate(order)}
        canonical_ids(db, names)
        con = sqlite3.connect(db)
        assert dict(con.execute("SELECT name, image_id FROM images").fetchall()) == {n: k + 1 for k, n in enumerate(names)}
        assert con.execute("SELECT COUNT(*) FROM frame_data JOIN images ON data_id = image_id").fetchone()[0] == len(names)
        con.close()
        m, v = matching_options(cfg)
        pycolmap.match_exhaustive(db, matching_options=m, verification_options=v, device=pycolmap.Device.cpu)
        (Path(work) / "m").mkdir()
        models = pycolmap.incremental_mapping(db, ring / "images", Path(work) / "m", mapping_options(cfg, False))
        best = max(models.values(), key=lambda r: r.num_reg_images())
        rows = {im.name: np.r_[im.cam_from_world().rotation.matrix().ravel(), im.cam_from_world().translation,
                               im.camera.params[0]] for im in best.images.values() if im.has_pose}
        return np.stack([rows[n] for n in names])


def test_extraction_order_no_longer_changes_poses(ring):
    cfg = PosesConfig(intrinsics_prior="none", num_threads=1)
    names = sorted(p.name for p in (ring / "images").iterdir())
    rng = np.random.default_rng(0)
    a = sfm_after_extraction_order(ring, names, names, cfg)
    b = sfm_after_extraction_order(ring, names, list(rng.permutation(names)), cfg)
    assert a.shape == (8, 13)
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("threads", [1, 2])
def test_reruns_at_a_pinned_thread_count_agree(ring, threads):
    cfg = PosesConfig(intrinsics_prior="none", num_threads=threads)
    names = sorted(p.name for p in (ring / "images").iterdir())
    runs = []
    for _ in range(2):
        with tempfile.TemporaryDirectory() as work:
            res = run_sfm(ring / "images", names, work, cfg)
        runs.append(np.stack([np.r_[c.R.ravel(), c.t, c.fx, c.dist] for _, c in sorted(res.cameras.items())]))
    assert runs[0].shape[0] == 8
    if threads == 1:
        np.testing.assert_array_equal(runs[0], runs[1])
    else:
        np.testing.assert_allclose(runs[0], runs[1], rtol=1e-3, atol=1e-6)
