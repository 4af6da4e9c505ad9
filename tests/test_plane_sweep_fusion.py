"""Plane sweep and depth fusion on scenes with known answers (a textured fronto-parallel plane)."""

import doctest

import numpy as np
import pytest
import torch

from reconbench.families.mvs import fusion, plane_sweep
from reconbench.families.mvs.registry import MODELS
from reconbench.scene import read_ply_points

PS = MODELS["plane_sweep"]
from reconbench.families.mvs.evaluate import render_points
from reconbench.config import ConfigError

H, W, F = 48, 64, 60.0
PLANE_Z = 1.5


def K() -> np.ndarray:
    return np.array([[F, 0, (W - 1) / 2], [0, F, (H - 1) / 2], [0, 0, 1]])


def texture(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A rich texture on the plane z = PLANE_Z, as a function of world x, y (metres)."""
    return 0.5 + 0.25 * np.sin(37 * x + 3 * y) + 0.2 * np.sin(23 * y - 11 * x) + 0.05 * np.cos(71 * x * y)


def render_plane(tx: float) -> np.ndarray:
    """(3, H, W) image of the textured plane seen by a camera at (tx, 0, 0) looking along +z."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    x = (u - (W - 1) / 2) / F * PLANE_Z + tx
    y = (v - (H - 1) / 2) / F * PLANE_Z
    g = np.clip(texture(x, y), 0, 1)
    return np.repeat(g[None], 3, axis=0).astype(np.float32)


def plane_sample(baselines=(0.0, 0.1, -0.1)):
    """Tensors of one sample: reference at the origin, sources translated along x."""
    imgs = np.stack([render_plane(b) for b in baselines])[None]
    Ks = np.stack([K()] * len(baselines))[None]
    Es = np.stack([np.eye(4)] * len(baselines))
    for i, b in enumerate(baselines):
        Es[i, 0, 3] = -b  # camera centre at +b: t = -R c
    t = lambda a: torch.tensor(a, dtype=torch.float32)
    return t(imgs), t(Ks), t(Es[None]), torch.tensor([1.0]), torch.tensor([2.0])


def test_doctests():
    assert doctest.testmod(plane_sweep).failed == 0


def test_plane_sweep_recovers_a_fronto_parallel_plane():
    model = PS.create({"num_depth": 41, "window": 5})  # planes every 2.5 cm; 1.5 m is plane 20
    with torch.no_grad():
        out = model(*plane_sample())
    d = out["depth"][0].numpy()
    inner = d[6:-6, 14:-14]  # away from the borders the sources do not cover
    assert np.median(np.abs(inner - PLANE_Z)) < 0.005
    assert (np.abs(inner - PLANE_Z) < 0.0125).mean() > 0.95  # within half a plane step
    c = out["confidence"][0].numpy()
    assert c.shape == (H, W) and np.all((c >= 0) & (c <= 1)) and np.isfinite(d).all()


def test_plane_sweep_subplane_refinement_between_planes():
    # 11 planes from 1.04 m in 0.1 m steps: the plane at 1.5 m falls between hypotheses 1.44 and 1.54
    model = PS.create({"num_depth": 11})
    imgs, Ks, Es, _, _ = plane_sample()
    with torch.no_grad():
        out = model(imgs, Ks, Es, torch.tensor([1.04]), torch.tensor([2.04]))  # planes at 1.44, 1.54
    inner = out["depth"][0].numpy()[6:-6, 14:-14]
    assert np.median(np.abs(inner - PLANE_Z)) < 0.03  # better than the nearest plane's 0.04


def test_textureless_reference_gets_zero_confidence():
    imgs, Ks, Es, dmin, dmax = plane_sample()
    imgs[:] = 0.5  # flat grey everywhere
    with torch.no_grad():
        out = PS.create({})(imgs, Ks, Es, dmin, dmax)
    assert float(out["confidence"].max()) == 0.0
    assert torch.isfinite(out["depth"]).all()


def test_plane_sweep_rejects_bad_options():
    with pytest.raises(ConfigError, match="window"):
        PS.create({"window": 4})
    with pytest.raises(ConfigError, match="valid keys"):
        PS.create({"windw": 5})


def test_box_mean_matches_direct_average():
    x = torch.rand(2, 1, 9, 11)
    r = 1
    padded = torch.nn.functional.pad(x, (r, r, r, r), mode="replicate")
    direct = torch.stack([padded[..., i:i + 9, j:j + 11] for i in range(3) for j in range(3)]).mean(0)
    assert torch.allclose(plane_sweep.box_mean(x, 3), direct, atol=1e-6)


# ----------------------------------------------------------------------------- fusion

def test_backproject_project_roundtrip():
    E = np.eye(4)
    E[:3, :3] = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    E[:3, 3] = [0.1, -0.2, 0.3]
    depth = np.full((H, W), 2.0)
    X = fusion.backproject(depth, K(), E)
    uv, z = fusion.project(X, K(), E)
    v, u = np.mgrid[0:H, 0:W]
    assert np.allclose(uv[..., 0], u) and np.allclose(uv[..., 1], v) and np.allclose(z, 2.0)


def three_views_of_plane():
    """Exact depth maps of the plane z = PLANE_Z in three x-translated cameras (positions 0, 0.1, -0.1)."""
    Es = np.stack([np.eye(4)] * 3)
    for i, b in enumerate((0.0, 0.1, -0.1)):
        Es[i, 0, 3] = -b
    Ks = np.stack([K()] * 3)
    depths = np.full((3, H, W), PLANE_Z)
    images = np.stack([render_plane(b) for b in (0.0, 0.1, -0.1)])
    nb = np.array([[1, 2], [0, 2], [0, 1]])
    return depths, images, Ks, Es, nb


def test_fusion_of_exact_depths_lies_on_the_plane():
    depths, images, Ks, Es, nb = three_views_of_plane()
    cloud = fusion.fuse(depths, np.ones_like(depths), images, Ks, Es, nb, min_consistent=1)
    assert len(cloud.points) > 0.8 * 3 * H * W
    assert np.allclose(cloud.points[:, 2], PLANE_Z, atol=1e-9)
    # with K = 2 a pixel must be seen consistently by both others: only the overlap of all three survives
    strict = fusion.fuse(depths, np.ones_like(depths), images, Ks, Es, nb, min_consistent=2)
    assert 0 < len(strict.points) < len(cloud.points)


def test_fusion_drops_inconsistent_and_unconfident_pixels():
    depths, images, Ks, Es, nb = three_views_of_plane()
    depths = depths.copy()
    depths[0, :, : W // 2] = 1.2  # left half of view 0 is wrong by 30 cm
    cloud = fusion.fuse(depths, np.ones_like(depths), images, Ks, Es, nb, min_consistent=1)
    from_view0 = cloud.points[cloud.view == 0]
    assert len(from_view0) > 0 and np.allclose(from_view0[:, 2], PLANE_Z)
    conf = np.ones_like(depths)
    conf[1] = 0.1
    cloud2 = fusion.fuse(depths, conf, images, Ks, Es, nb, min_consistent=1, min_confidence=0.3)
    assert not np.any(cloud2.view == 1)
    nan_depth = np.full_like(depths, np.nan)
    assert len(fusion.fuse(nan_depth, conf, images, Ks, Es, nb).points) == 0


def test_render_points_nearest_point_wins():
    Kc = K()
    E = np.eye(4)
    far = np.array([[0.0, 0.0, 3.0]])
    near = np.array([[0.0, 0.0, 1.0]])
    img = render_points(np.concatenate([near, far]), np.array([[1.0, 0, 0], [0, 0, 1.0]]), Kc, E, H, W, radius=0)
    assert tuple(img[round((H - 1) / 2), round((W - 1) / 2)]) == (255, 0, 0)
    assert (img == 255).all(axis=-1).sum() == H * W - 1  # everything else is background


# ----------------------------------------------------------------------------- evaluate + report, end to end (tiny)

def test_evaluate_and_report_on_tiny_tabletop(tmp_path):
    import json
    from types import SimpleNamespace

    from reconbench.config import from_dict
    from reconbench.families import StageContext
    from reconbench.families.mvs import dataset, evaluate, report
    from reconbench.families.mvs.config import MVSConfig
    from reconbench.synthetic import tabletop

    tabletop.ingest(SimpleNamespace(name="tt", options={"n_scenes": 3, "views": 8, "width": 64, "height": 48,
                                                        "supersample": 1}),
                    tmp_path / "data" / "scenes", SimpleNamespace(seed=0))
    cfg = from_dict(MVSConfig, {
        "data": {"height": 48, "width": 64, "size_multiple": 16, "real_scenes": [], "stereo_scenes": [],
                 "test_scenes": 1, "val_scenes": 1},
        "models": {"ps": {"model": "plane_sweep", "options": {"num_depth": 24}}},
        "eval": {"gt_points": 40000, "figure_views": 1, "spacing": 0.004, "outlier_cut": 0.04, "fscore_tau": 0.01}},
        "mvs")
    ctx = StageContext(root=tmp_path, family="mvs")
    dataset.build(cfg, ctx)
    m = evaluate.evaluate_all(cfg, ctx, progress=False, bench=False)
    ps = m["ps"]
    for k in ("acc", "comp", "overall", "fscore", "abs_rel"):
        assert np.isfinite(ps[k]), k
    # the scores against an independent computation on what the stage wrote: the fused cloud on disk and the
    # ground-truth points it is scored against; DTU's procedure: the fused cloud radius-thinned, the GT as is,
    # scipy KD-tree distances, those at or beyond the cut dropped
    from scipy.spatial import cKDTree

    from reconbench.families.mvs.data import load_samples
    from reconbench.metrics.points import thin_radius

    ec = cfg.eval
    gt = evaluate.visible_mesh_points(tmp_path / "data" / "scenes" / "tt_02" / "geometry" / "mesh.ply",
                                      evaluate.scene_views(load_samples(ctx.dataset, "test"), "tt_02"), ec.gt_points,
                                      ec.gt_visibility_tol, seed=0)
    pred = thin_radius(read_ply_points(ctx.eval / "fused" / "ps" / "tt_02.ply"), ec.spacing)
    d_acc, d_comp = cKDTree(gt).query(pred)[0], cKDTree(pred).query(gt)[0]
    acc, comp = d_acc[d_acc < ec.outlier_cut].mean(), d_comp[d_comp < ec.outlier_cut].mean()
    assert (ps["acc"], ps["comp"], ps["overall"]) == pytest.approx((acc, comp, (acc + comp) / 2), rel=1e-6)
    precision, recall = (d_acc < ec.fscore_tau).mean(), (d_comp < ec.fscore_tau).mean()
    assert ps["fscore"] == pytest.approx(2 * precision * recall / (precision + recall), rel=1e-6)
    # the plane sweep's fused cloud lies on the surface: nearly every point within the cut (measured 99%),
    # which `acc < outlier_cut` (true by construction, the far points being dropped) could not show
    assert (d_acc < ec.outlier_cut).mean() > 0.9 and 0 < ps["fscore"] <= 1
    assert set(ps["scenes"]) == {"tt_02"} and ps["val"]["mae"] > 0
    assert (ctx.eval / "fused" / "ps" / "tt_02.ply").is_file()
    assert (ctx.eval / "figures" / "fused_ps_tt_02.png").is_file()
    json.dumps(m)  # serialisable
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]  # published.yaml is found from the repo root
    md = report.section(m, SimpleNamespace(eval=ctx.eval, root=repo), tmp_path / "reports" / "figures" / "mvs")
    assert "| **ps** |" in md and "*published, DTU:* CasMVSNet" in md
    assert (tmp_path / "reports" / "figures" / "mvs" / "fused_ps_tt_02.png").is_file()


def test_orbit_keeps_what_the_camera_sees_of_the_pivot():
    from reconbench.families.mvs.evaluate import orbit
    from reconbench.scene import look_at

    R, t = look_at(np.array([0.0, -2.0, 1.0]), np.zeros(3))
    E = np.eye(4)
    E[:3, :3], E[:3, 3] = R, t
    E2 = orbit(E, np.zeros(3), 30.0)
    c1, c2 = -R.T @ t, -E2[:3, :3].T @ E2[:3, 3]
    assert np.linalg.norm(c2) == pytest.approx(np.linalg.norm(c1))                     # same distance to the pivot
    assert np.degrees(np.arccos(c1 @ c2 / np.linalg.norm(c1) ** 2)) == pytest.approx(30.0)
    assert np.allclose(E2[:3, :3] @ np.zeros(3) + E2[:3, 3], R @ np.zeros(3) + t)        # pivot stays put in the image
    assert np.allclose(E2[:3, :3] @ E2[:3, :3].T, np.eye(3))
