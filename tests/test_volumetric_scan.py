"""Scan-like synthetic inputs (simulated laser scans) and the sim-to-real plumbing: known-geometry
answers for the scanner, the data option's validation, the `input: scan` runs and the verdict line."""

import dataclasses
import math

import numpy as np
import pytest

from reconbench import config
from reconbench.families.volumetric import data as Dt
from reconbench.families.volumetric import dataset as D
from reconbench.families.volumetric.config import VolumetricConfig
from reconbench.families.volumetric.report import real_trees_lines
from reconbench.synthetic import trees as T


def quad(x: float, half: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """A square in the plane x = `x`, |y|, |z - 0.5| <= half, as two triangles."""
    v = np.array([[x, -half, 0.5 - half], [x, half, 0.5 - half], [x, half, 0.5 + half], [x, -half, 0.5 + half]])
    return v, np.array([[0, 1, 2], [0, 2, 3]], np.int32)


def scanner_facing_quads(leaf_keep: float, noise: float = 0.0, n_keep: int = 100000) -> np.ndarray:
    """Scan of a 'leaf' quad at x = -0.1 in front of a larger 'bark' quad at x = +0.1 by a scanner at x = -1.5."""
    leaf, bark = quad(-0.1, 0.2), quad(0.1, 0.4)
    leafy, leafless = T.TreeRenderer(bark, leaf), T.TreeRenderer(bark, None)
    return T.scan_points(leafy, leafless, np.array([[-1.5, 0.0, 0.5]]), np.array([-0.1, -0.4, 0.1]),
                         np.array([0.1, 0.4, 0.9]), math.radians(0.5), leaf_keep, noise, n_keep,
                         np.random.default_rng(0))


def test_scanner_rays_cover_the_box_on_a_regular_grid():
    eye = np.array([0.0, -2.0, 0.5])
    rays = T.scanner_rays(eye, np.array([-0.2, -0.2, 0.2]), np.array([0.2, 0.2, 0.8]), math.radians(1.0))
    d = rays[:, 3:]
    assert np.allclose(np.linalg.norm(d, axis=1), 1, atol=1e-6) and np.allclose(rays[:, :3], eye)
    # the box's nearest corners are at atan(0.2 / 1.8) ~ 6.3 deg azimuth and atan(0.3 / 1.8) ~ 9.5 deg elevation
    az = np.degrees(np.arctan2(d[:, 0], d[:, 1]))
    el = np.degrees(np.arcsin(d[:, 2]))
    assert az.min() <= -6.3 and az.max() >= 6.3 and el.min() <= -9.4 and el.max() >= 9.4
    assert az.max() - az.min() < 2 * 6.4 + 1.01 and el.max() - el.min() < 2 * 9.5 + 1.01


def test_scan_of_a_wall_lies_on_the_wall_and_leaf_keep_chooses_the_surface():
    all_leaf = scanner_facing_quads(leaf_keep=1.0)
    on_leaf = np.isclose(all_leaf[:, 0], -0.1, atol=1e-5)
    on_bark = np.isclose(all_leaf[:, 0], 0.1, atol=1e-5)
    assert (on_leaf | on_bark).all()                          # no noise: every return lies on a surface
    # the leaf quad (|y|, |z-0.5| <= 0.2) hides the bark behind it; bark returns only around it
    assert on_leaf.any() and not (on_bark & (np.abs(all_leaf[:, 1]) < 0.15) & (np.abs(all_leaf[:, 2] - 0.5) < 0.15)).any()
    leaf_off = scanner_facing_quads(leaf_keep=0.0)
    assert np.isclose(leaf_off[:, 0], 0.1, atol=1e-5).all()  # every beam passes the foliage
    noisy = scanner_facing_quads(leaf_keep=0.0, noise=0.01)
    # range noise along rays nearly parallel to x: the x spread is the noise's standard deviation
    assert np.std(noisy[:, 0]) == pytest.approx(0.01, rel=0.15)


def test_scan_is_subsampled_to_the_drawn_point_count():
    full = scanner_facing_quads(leaf_keep=1.0)
    few = scanner_facing_quads(leaf_keep=1.0, n_keep=300)
    assert len(full) > 300 and len(few) == 300


def test_simulated_scan_of_a_tree_is_like_the_real_scans():
    """A drawn scan of a generated tree: its point count in the drawn range, inside the tree's box (plus noise)."""
    tree = T.make_tree(0, "maple", 4, 0)
    leafy = T.TreeRenderer((tree.bark_vertices, tree.bark_faces), (tree.leaf_vertices, tree.leaf_faces))
    leafless = T.TreeRenderer((tree.bark_vertices, tree.bark_faces), None)
    v = np.concatenate([tree.bark_vertices, tree.leaf_vertices])
    cfg = T.ScanSimConfig(enabled=True, points=[3000, 4000], angular_step_deg=0.2)
    p = T.simulate_scan(leafy, leafless, v.min(0), v.max(0), cfg, np.random.default_rng(1))
    assert 3000 <= len(p) <= 4000
    assert (p >= v.min(0) - 0.01).all() and (p <= v.max(0) + 0.01).all()
    again = T.simulate_scan(leafy, leafless, v.min(0), v.max(0), cfg, np.random.default_rng(1))
    assert np.array_equal(p, again)                             # deterministic for the same seed


def test_scan_config_is_validated():
    with pytest.raises(ValueError, match=r"data.scan.points must be \[min, max\]"):
        T.ScanSimConfig(points=[5000, 100])
    with pytest.raises(ValueError, match="leaf_keep"):
        T.ScanSimConfig(leaf_keep=[0.0, 1.5])


def test_scan_runs_need_the_scan_inputs_and_a_partial_grid_model():
    base = {"data": {"scan": {"enabled": False}}, "eval": {"real_trees": {"runs": ["m3d_s_wbce"]}}}
    with pytest.raises(ValueError, match="data.scan.enabled is false"):
        config.from_dict(VolumetricConfig, {**base, "models": {
            "s": {"model": "m3d_s", "loss": "wbce", "input": "scan"}},
            "eval": {"real_trees": {"runs": ["s"]}}}, "volumetric")
    with pytest.raises(ValueError, match="partial-grid input"):
        config.from_dict(VolumetricConfig, {**base, "models": {
            "m3d_s_wbce": {"model": "m3d_s", "loss": "wbce"},
            "v": {"model": "m2d_voxel", "loss": "wbce", "input": "scan"}}}, "volumetric")
    with pytest.raises(ValueError, match="image model"):
        config.from_dict(VolumetricConfig, {"models": {"v": {"model": "m2d_voxel", "loss": "wbce"}},
                                            "eval": {"real_trees": {"runs": ["v"]}}}, "volumetric")


def test_for_input_swaps_the_scan_grids_and_says_when_they_are_missing():
    n, G = 2, 8
    z = np.zeros((n, G, G, G), np.float32)
    s = Dt.VoxelSplit(partial=z, unknown_mask=z > 0, target=z.astype(np.uint8), image_leafy=np.zeros((n, 3, 4, 4)),
                      image_leafless=np.zeros((n, 3, 4, 4)), points=np.zeros((n, 5, 3)), tree_id=np.arange(n),
                      species=np.array(["a", "b"]), view=np.zeros(n), sample=np.array(["x", "y"]))
    assert s.for_input("render") is s
    with pytest.raises(Dt.DataError, match="data.scan.enabled: true"):
        s.for_input("scan")
    s2 = dataclasses.replace(s, partial_scan=z + 1, unknown_mask_scan=z == 0, target_scan=np.ones_like(s.target))
    sc = s2.for_input("scan")
    assert (sc.partial == 1).all() and sc.unknown_mask.all() and (sc.target == 1).all()
    assert s2.subset([1]).partial_scan.shape == (1, G, G, G) and s.subset([0]).partial_scan is None


def test_scan_view_marks_the_visible_points_occupied_and_keeps_the_full_scan_as_target():
    cams = T.ring_cameras(24, 15, 1.5, 90, 128)
    extent, G = 0.66, 16
    ref = T.window_camera(cams[0], extent, 96)
    rng = np.random.default_rng(0)
    # a vertical cylinder shell of points (radius 0.15) around the cube centre: the far half is hidden
    a, zz = rng.uniform(0, 2 * np.pi, 20000), rng.uniform(0.3, 0.7, 20000)
    pts = np.c_[0.15 * np.cos(a), 0.15 * np.sin(a), zz]
    code, target, n_vis = D.scan_view(pts, ref, D.grid_origin(extent), extent / G, G, 150.0)
    assert 0.3 * len(pts) < n_vis < 0.7 * len(pts)           # about the near half is visible
    occ = code == D.OCCUPIED
    assert (occ & (target > 0)).sum() == occ.sum()             # every occupied voxel is a scan voxel
    # the camera is on -y: occupied voxels are on the near (low y) side of the shell, the far side unknown
    zi, yi, xi = np.nonzero(occ)
    assert yi.mean() < G / 2
    assert (code[target > 0] != D.FREE).mean() > 0.97         # carving keeps the scan


def test_real_trees_verdict_is_computed_from_the_numbers():
    rt = {"runs": {"a": {"input": "render", "f1@calibrated": 0.21}, "b": {"input": "scan", "f1@calibrated": 0.45}},
          "baselines": {"copy": {"f1@calibrated": 0.37}, "copy_dilated": {"f1@calibrated": 0.35}}}
    lines = real_trees_lines(rt)
    assert "`b`" in lines[0] and "0.450 vs 0.370" in lines[0] and "above it (+0.080)" in lines[0]
    assert "transfer better" in lines[1]
    rt["runs"]["b"]["f1@calibrated"] = 0.30
    lines = real_trees_lines(rt)
    assert "NOT above" in lines[0] and "`b`" in lines[0] and "(-0.070)" in lines[0]


def _voxel_run(model, loss, f1s, image="leafy", **extra):
    return {"model": model, "loss": loss, "image": image, "input": "render", "output": "voxel",
            **{f"f1@{t:g}": v for t, v in zip((0.3, 0.4, 0.5, 0.55), f1s)}, "f1@calibrated": f1s[0], **extra}


def test_seed_claim_verdicts_follow_the_numbers():
    from reconbench.families.volumetric.report import f1_range, seed_claims

    curve = lambda tr, va: [{"step": 50, "train_f1_best": 0.5, "val_f1_best": 0.5},  # noqa: E731
                            {"step": 100, "train_f1_best": tr, "val_f1_best": va}]
    metrics = {"runs": {
        "s_wbce": _voxel_run("m3d_s", "wbce", [0.80, 0.70, 0.40, 0.02], train_vs_val=curve(0.80, 0.70)),
        "s_f1": _voxel_run("m3d_s", "f1", [0.70, 0.70, 0.69, 0.68]),
        "s_bce": _voxel_run("m3d_s", "bce", [0.60, 0.50, 0.40, 0.30]),
        "d_wbce": _voxel_run("m3d_d", "wbce", [0.60, 0.50, 0.40, 0.30], train_vs_val=curve(0.90, 0.50)),
        "v_wbce": _voxel_run("m2d_voxel", "wbce", [0.50, 0.30, 0.10, 0.00]),
        "v_bce": _voxel_run("m2d_voxel", "bce", [0.45, 0.44, 0.43, 0.42]),
        "scan": {**_voxel_run("m3d_s", "f1", [0.99] * 4), "input": "scan"},     # never in the studies
    }, "occlusion": {"edges": [0, 0.3, 0.6, 1], "n": [3, 3, 3], "runs": {
        "s_wbce": [0.8, 0.7, 0.5], "s_f1": [0.7, 0.7, 0.65], "s_bce": [0.6, 0.5, 0.2], "v_wbce": [0.6, 0.4, 0.1]}}}
    assert f1_range(metrics["runs"]["s_wbce"]) == pytest.approx(0.78)
    text = "\n".join(seed_claims(metrics))
    assert "M3D-S BCE 0.600 vs M2D voxel BCE 0.450" in text and "holds." in text
    assert "F1 loss 0.020" in text and "most stable: F1 loss: holds" in text
    assert "WBCE F1@0.55 0.020 vs F1@0.3 0.800: holds" in text
    assert "(WBCE) F1 range over t = 0.3-0.55: M2D 0.500 vs M3D-S 0.780: does not hold" in text
    assert "(BCE) F1 range over t = 0.3-0.55: M2D 0.030 vs M3D-S 0.300: does not hold" in text
    assert "F1 loss +0.050" in text and "most stable: F1 loss: holds" in text
    assert "M3D-S +0.300" in text and "M2D +0.500" in text
    assert "M3D-D 0.900 vs 0.500 (gap +0.400), M3D-S 0.800 vs 0.700 (gap +0.100): holds" in text
    metrics["runs"]["d_wbce"]["train_vs_val"] = curve(0.6, 0.6)
    assert "does not hold (no larger gap" in "\n".join(seed_claims(metrics))
    for name in ("s_wbce", "s_f1", "s_bce"):                     # equal ranges: a tie is not "most stable"
        metrics["runs"][name].update({f"f1@{t:g}": 0.5 for t in (0.3, 0.4, 0.5, 0.55)})
    assert "F1 loss ties for the most stable (0.000): does not hold strictly" in "\n".join(seed_claims(metrics))


# measured (seed 0, session 9's machine): the training loss from the initial weights to the mean of the last 5
# of 30 steps, DCD at alpha 10 0.900 -> 0.638 (x0.71), EMD 0.0188 -> 0.0020 (x0.10). DCD is bounded by 1 and
# starts near it, so its bar is the looser one. The loss of eval-mode predictions is not the bar: with one
# batch of 2 samples, BatchNorm's running statistics lag the weights, and that value moved from x0.35 (EMD)
# on one machine to x5.5 on another.
RATIO = {"dcd": 0.85, "emd": 0.5}


@pytest.mark.parametrize("loss", ["dcd", "emd"])
def test_point_losses_of_the_section_5_1_study_train(tmp_path, loss):
    """The M2D point decoder trained with DCD (at params' training alpha 10) and with EMD on the every-model
    harness's tiny data: the training loss (the loss's own value on the training batch) falls below RATIO
    of the initial weights' (30 steps, one batch), and the trained model's predictions are finite."""
    import numpy as np
    import torch

    from family_fixtures import _train, _vol_data, VOL_OPTIONS
    from reconbench.families.base import load_model
    from reconbench.families.volumetric.registry import ModelRunConfig
    from reconbench.families.volumetric.predict import predict
    from reconbench.families.volumetric.train import train_run

    torch.manual_seed(0)
    data = _vol_data()
    run = config.from_dict(ModelRunConfig, {"model": "m2d_points", "loss": loss, "image": "leafy",
                                            "options": VOL_OPTIONS["M2DOptions"], "device": "cpu",
                                            "loss_options": {"dcd_alpha": 10.0},
                                            "train": _train(30, 2, 1e-2)}, "run")
    torch.manual_seed(0)
    rec = train_run("p", run, data.train, None, tmp_path / "p", progress=False)
    losses = [h["loss"] for h in rec["history"]]
    assert len(losses) == 30 and rec["history"][0]["step"] == 1
    before, after = losses[0], float(np.mean(losses[-5:]))
    assert after < RATIO[loss] * before, (loss, before, after)
    assert np.isfinite(predict(load_model(tmp_path / "p", run), data.train, batch_size=2, run=run)).all()


# The eval-mode check at the default profile's batch (8) and schedule (cosine): the study reports the loss of
# eval-mode predictions, which use BatchNorm's running statistics, not the batch's. Measured (seeds 0-3, 40
# steps, lr 1e-2, one thread): eval-mode loss / training loss at the initial weights EMD 0.07-0.17, DCD
# 0.81-0.86; eval-mode loss / mean of the last 5 training losses EMD 0.71-0.88, DCD 0.99-1.02.
# The BatchNorm finding (the x0.35 -> x5.5 of the batch-of-2 test above): the running statistics lag the
# weights while the weights still move at the end of training. At batch 8 with a *constant* lr 1e-2 for 60
# steps (seed 1) the EMD of eval-mode predictions was 0.0195 against 0.0050 with the batch's statistics, and
# 0.0057 after one pass that recomputed the running statistics: 3.9x from BatchNorm alone. A schedule that
# ends at a small lr (cosine, every default run) lets them catch up, which EVAL_LAG bounds.
EVAL_RATIO = {"dcd": 0.92, "emd": 0.3}
EVAL_LAG = 1.25


@pytest.mark.parametrize("loss", ["dcd", "emd"])
def test_point_losses_eval_mode_predictions_at_a_realistic_batch(tmp_path, loss):
    import numpy as np
    import torch

    from family_fixtures import VOL_OPTIONS, _train, sphere_points
    from reconbench.families.base import load_model
    from reconbench.families.volumetric import losses as L
    from reconbench.families.volumetric.registry import ModelRunConfig
    from reconbench.families.volumetric.predict import predict
    from reconbench.families.volumetric.train import train_run, training_data
    from test_volumetric_models import toy_split

    n = 8
    split = toy_split(n, g=8, s=32, p=48, seed=21)
    split.points[:] = sphere_points(n, 48, seed=21)
    data = training_data(split, None)
    run = config.from_dict(ModelRunConfig, {"model": "m2d_points", "loss": loss, "image": "leafy",
                                            "options": VOL_OPTIONS["M2DOptions"], "device": "cpu",
                                            "loss_options": {"dcd_alpha": 10.0},
                                            "train": {**_train(40, n, 1e-2), "lr_schedule": "cosine"}}, "run")
    torch.manual_seed(0)
    rec = train_run("p", run, data.train, None, tmp_path / "p", progress=False)
    losses = [h["loss"] for h in rec["history"]]
    model = load_model(tmp_path / "p", run)
    assert not model.training
    pred = predict(model, data.train, batch_size=n, run=run)
    value = float(L.LOSSES[loss](torch.from_numpy(pred), torch.from_numpy(data.train.points), None,
                                 run.loss_options, 1.0))
    assert value < EVAL_RATIO[loss] * losses[0], (loss, losses[0], value)
    assert value < EVAL_LAG * float(np.mean(losses[-5:])), (loss, "eval-mode lags training", losses[-5:], value)
