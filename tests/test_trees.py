"""Procedural trees (reconbench.synthetic.trees): determinism, species, pruning, meshes, rendering, ingest."""

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from reconbench.synthetic import trees as T


def lateral_angles(sk: T.Skeleton) -> np.ndarray:
    """Angle (deg) between the first segment of every lateral and its parent segment."""
    out = []
    for i in range(1, len(sk.pos)):
        p = sk.parent[i]
        if sk.order[i] > sk.order[p] and sk.parent[p] >= 0:
            a = sk.pos[i] - sk.pos[p]
            b = sk.pos[p] - sk.pos[sk.parent[p]]
            c = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
            out.append(math.degrees(math.acos(np.clip(c, -1, 1))))
    return np.array(out)


def test_same_seed_same_tree_other_seed_other_tree():
    a = T.make_tree(3, "maple", 5, seed=11)
    b = T.make_tree(3, "maple", 5, seed=11)
    c = T.make_tree(3, "maple", 5, seed=12)
    assert np.array_equal(a.skeleton.pos, b.skeleton.pos) and np.array_equal(a.leaf_vertices, b.leaf_vertices)
    assert a.skeleton.pos.shape != c.skeleton.pos.shape or not np.allclose(a.skeleton.pos, c.skeleton.pos)


def test_species_differ_in_branching_angle():
    # pine's whorls are set near-horizontal (78 deg), maple's upright (40 deg): the measured lateral
    # angles (after tortuosity and tropism bend them) must keep that order clearly apart
    pine = np.concatenate([lateral_angles(T.make_tree(i, "pine", 6, 0).skeleton) for i in range(3)])
    maple = np.concatenate([lateral_angles(T.make_tree(i, "maple", 6, 0).skeleton) for i in range(3)])
    assert np.median(pine) > np.median(maple) + 15


@pytest.mark.parametrize("species", sorted(T.PRESETS))
def test_tree_is_scaled_pruned_and_inside_the_cube(species):
    tree = T.make_tree(1, species, 6, seed=0, scale=0.6, prune_height=0.4)
    sk = tree.skeleton
    height = sk.pos[:, 2].max() - sk.pos[0, 2]
    diameter = 2 * np.hypot(sk.pos[:, 0], sk.pos[:, 1]).max()
    assert max(height, diameter) == pytest.approx(0.6, rel=1e-6)
    assert sk.pos[0, :2] == pytest.approx([0, 0])
    # no lateral branch starts below 0.4 of the height
    for i in range(1, len(sk.pos)):
        p = sk.parent[i]
        if sk.order[i] > sk.order[p]:
            assert sk.pos[p, 2] - sk.pos[0, 2] >= 0.4 * height - 1e-9
    T.check_inside_unit_cube(sk, species)
    assert np.all(sk.parent[1:] < np.arange(1, len(sk.pos)))       # parents come first
    assert sk.radius[0] == sk.radius.max() > 0                     # pipe model: thickest at the base
    assert len(tree.leaf_faces) > 0


def test_leaves_only_on_outer_twigs():
    tree = T.make_tree(2, "linden", 6, seed=0)
    sk = tree.skeleton
    tips = sk.tips_below()
    twig = (tips <= T.PRESETS["linden"].leaf_tips) & (sk.order > 0)
    # every leaf's base vertex sits just off a twig node
    base = tree.leaf_vertices[0::4]
    d = np.linalg.norm(base[:, None] - sk.pos[None, twig], axis=2).min(1)
    assert d.max() < 0.2 * T.PRESETS["linden"].leaf_length * 1.25 + 1e-9


def test_bark_mesh_of_one_segment():
    sk = T.Skeleton(np.array([[0, 0, 0.2], [0, 0, 0.5]]), np.array([-1, 0]), np.array([0.02, 0.01]), np.array([0, 0]))
    v, f = T.bark_mesh(sk, sides=8)
    assert v.shape == (16, 3) and f.shape == (16, 3)
    r = np.hypot(v[:, 0], v[:, 1])
    assert r[:8] == pytest.approx(0.02) and r[8:] == pytest.approx(0.01)
    assert set(np.round(v[:, 2], 6)) == {0.2, 0.5}


def test_bad_meshes_and_trees_are_clear_errors():
    with pytest.raises(T.TreeError, match="no faces"):
        T.check_mesh(np.zeros((3, 3)), np.zeros((0, 3), np.int32), "x")
    with pytest.raises(T.TreeError, match="NaN"):
        T.check_mesh(np.array([[0, 0, np.nan], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]), "x")
    sk = T.make_tree(0, "olive", 4, 0).skeleton
    moved = T.Skeleton(sk.pos + np.array([0.5, 0, 0]), sk.parent, sk.radius, sk.order)
    with pytest.raises(T.TreeError, match="leaves the unit cube"):
        T.check_inside_unit_cube(moved, "moved")
    with pytest.raises(T.TreeError, match="unknown species"):
        T.make_tree(0, "baobab", 4, 0)
    from reconbench.families.volumetric.config import TreeGenConfig

    with pytest.raises(ValueError, match="scale"):
        TreeGenConfig(scale=1.5)


def test_raycast_depth_is_z_depth_of_a_known_plane():
    # a large square in the plane y = 0 (through the cube centre), facing the view-0 camera on -y
    s = 0.4
    v = np.array([[-s, 0, 0.5 - s], [s, 0, 0.5 - s], [s, 0, 0.5 + s], [-s, 0, 0.5 + s]])
    f = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    cam = T.ring_cameras(1, 15, 1.5, 90, 32)[0]
    r = T.TreeRenderer((v, f), None).cast(cam)
    hit = np.isfinite(r["depth"])
    # the square spans tan = 0.4 / 1.5 of the 90-degree half field on each axis: 0.27^2 of the image
    assert hit.mean() == pytest.approx((0.4 / 1.5) ** 2, abs=0.02)
    assert r["depth"][hit] == pytest.approx(1.5, abs=1e-5)        # z-depth, not ray length
    assert np.all(r["label"][hit] == T.BARK) and np.all(r["label"][~hit] == -1)
    assert r["normal"][hit] @ np.array([0, -1.0, 0]) == pytest.approx(np.ones(hit.sum()), abs=1e-5)  # faces camera (camera is on -y)


def test_ring_cameras_and_view_angles():
    cams = T.ring_cameras(24, 15, 1.5, 90, 64)
    assert len(cams) == 24
    for c in cams:
        assert np.linalg.norm(c.center - T.CUBE_CENTER) == pytest.approx(1.5)
        assert c.fx == pytest.approx(32.0)                    # 90 degrees: f = W / 2
    assert math.degrees(T.view_angle(cams[0])) == pytest.approx(0, abs=1e-9)
    assert math.degrees(T.view_angle(cams[6])) % 360 == pytest.approx(90)


def test_ingest_writes_canonical_scenes(tmp_path: Path):
    from reconbench.scene import Scene

    src = SimpleNamespace(name="trees", options={"trees": {"n_trees": 2, "flushes": [3, 4]},
                                                 "render": {"n_views": 3, "image_size": 96}})
    ctx = SimpleNamespace(seed=5, max_image_size=64)
    names = T.ingest(src, tmp_path, ctx)
    assert names == ["trees_0000", "trees_0001"]
    scene = Scene.open(tmp_path / names[0])
    assert scene.info.kind == "synthetic_trees" and scene.info.extra["species"] == "olive"
    cams = scene.cameras()
    assert [c.view for c in cams] == [0, 1, 2] and cams[0].width == 64     # capped by max_image_size
    assert scene.load_image(2).shape == (64, 64, 3)
    assert np.isfinite(scene.load_depth(0)).any()
    tree = T.read_tree_geometry(scene.root)
    again = T.make_tree(0, "olive", tree.flushes, seed=5)
    assert np.allclose(tree.skeleton.pos, again.skeleton.pos)
    assert len(tree.bark_faces) == len(again.bark_faces) and len(tree.leaf_faces) == len(again.leaf_faces)


def test_ingest_rejects_unknown_options(tmp_path: Path):
    from reconbench.config import ConfigError

    with pytest.raises(ConfigError, match="valid keys"):
        T.ingest(SimpleNamespace(name="t", options={"tress": {}}), tmp_path, SimpleNamespace(seed=0))
    with pytest.raises(ConfigError, match="n_tree"):
        T.ingest(SimpleNamespace(name="t", options={"trees": {"n_tree": 2}}), tmp_path, SimpleNamespace(seed=0))


def test_window_camera_just_sees_the_voxel_cube():
    cam = T.ring_cameras(24, 15, 1.5, 90, 128)[3]
    w = T.window_camera(cam, 0.66, 100)
    h = 0.33
    corners = T.CUBE_CENTER + h * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    pc = corners @ w.R.T + w.t
    uv = pc[:, :2] / pc[:, 2:3] * w.fx + w.cx
    assert uv.min() >= -0.5 - 1e-6 and uv.max() <= 99.5 + 1e-6
    assert min(abs(uv.min() + 0.5), abs(uv.max() - 99.5)) < 1e-6      # one corner touches the border
    assert np.allclose(w.R, cam.R) and w.fx > cam.fx                   # same pose, narrower field
