"""Mono-depth data: the bundled digits split, shift augmentation, 15-digit addition, procedural rooms."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from reconbench.families.mono_depth.data import (BLANK, EQUALS, IGNORE, PLUS, AdditionData, addition_sequences,
                                                 digit_accuracy, load_digits_split, paper_shift, shift_images)
from reconbench.synthetic.room import RoomConfig, make_room, write_room


def test_digits_split_is_fixed_stratified_and_disjoint():
    a, b = load_digits_split(0.2, seed=0), load_digits_split(0.2, seed=0)
    assert a.x_train.shape == (1437, 1, 8, 8) and a.x_test.shape == (360, 1, 8, 8)
    assert np.array_equal(a.x_test, b.x_test) and np.array_equal(a.y_train, b.y_train)
    assert 0.0 <= a.x_train.min() and a.x_train.max() == 1.0
    assert set(np.bincount(a.y_test)) <= {35, 36, 37}  # stratified: ~36 of each class
    train_rows = {r.tobytes() for r in a.x_train.reshape(len(a.x_train), -1)}
    test_rows = [r.tobytes() for r in a.x_test.reshape(len(a.x_test), -1)]
    # the bundled set has a few pixel-identical images; all but a handful of test images are unseen
    assert sum(r in train_rows for r in test_rows) <= 5
    assert not np.array_equal(load_digits_split(0.2, seed=1).y_test, a.y_test)


def test_seed_shift_scales_with_image_size():
    assert paper_shift(28) == 4 and paper_shift(8) == 1


def test_shift_moves_pixels_by_at_most_max_shift():
    x = np.zeros((200, 1, 8, 8), np.float32)
    x[:, 0, 4, 3] = 1.0
    out = shift_images(x, np.random.default_rng(0), 1)
    ys, xs = np.nonzero(out[:, 0].reshape(200, -1))[1] // 8, np.nonzero(out[:, 0].reshape(200, -1))[1] % 8
    assert out.sum() == 200  # nothing falls off an interior pixel
    assert set(ys - 4) == {-1, 0, 1} and set(xs - 3) == {-1, 0, 1}
    assert np.array_equal(shift_images(x, np.random.default_rng(0), 0), x)


def test_addition_sequence_layout_known_sum():
    a, b = 1, 10**15 - 1  # 1 + 999...9 = 10^15: sum digits (LSB first) fifteen 0s then 1
    tok, tgt = addition_sequences(np.array([a], dtype=object), np.array([b], dtype=object))
    assert tok.shape == (1, 48) and tgt.shape == (1, 48)
    assert tok[0, :15].tolist() == [1] + [0] * 14 and tok[0, 15] == PLUS
    assert tok[0, 16:31].tolist() == [9] * 15 and tok[0, 31] == EQUALS
    assert (tok[0, 32:] == BLANK).all() and (tgt[0, :32] == IGNORE).all()
    assert tgt[0, 32:].tolist() == [0] * 15 + [1]


def test_addition_held_out_sums_are_fixed_and_scored():
    d1, d2 = AdditionData(seed=3), AdditionData(seed=3)
    assert np.array_equal(d1.test_tokens, d2.test_tokens) and d1.test_tokens.shape == (100, 48)
    tok, tgt = d1.batch(np.random.default_rng(0), 4)
    assert tok.shape == (4, 48) and (tgt[:, 32:] >= 0).all()
    # a perfect predictor scores 1, a predictor wrong everywhere 0
    targets = torch.from_numpy(d1.test_targets)
    perfect = torch.nn.functional.one_hot(targets.clamp(min=0), 13).float()
    assert digit_accuracy(perfect, targets) == 1.0
    wrong = torch.nn.functional.one_hot((targets.clamp(min=0) + 1) % 10, 13).float()
    assert digit_accuracy(wrong, targets) == 0.0


@pytest.fixture(scope="module")
def tiny_room():
    cfg = RoomConfig(n_scenes=1, views=2, width=24, height=16, supersample=1, seed=5)
    return cfg, make_room(cfg, 0)


def test_room_depth_is_z_depth_on_the_mesh(tiny_room):
    """Back-projecting every pixel with its depth lands on the room's surfaces, inside the room."""
    import open3d as o3d

    cfg, sc = tiny_room
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor(sc["vertices"].astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor(sc["faces"].astype(np.int32))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    lx, ly, lz = sc["size"]
    for cam in sc["cameras"]:
        d = sc["renderer"].depth(cam)
        assert d.shape == (16, 24) and np.isfinite(d).all() and (d > 0.05).all()  # a closed room: no holes
        v, u = np.mgrid[0:16, 0:24]
        pc = np.stack([(u - cam.cx) / cam.fx * d, (v - cam.cy) / cam.fy * d, d], -1).reshape(-1, 3)
        pw = (pc - cam.t) @ cam.R  # x_world = R^T (x_cam - t)
        dist = scene.compute_distance(o3d.core.Tensor(pw.astype(np.float32))).numpy()
        assert dist.max() < 2e-3
        assert (pw > -1e-3).all() and (pw < np.array([lx, ly, lz]) + 1e-3).all()
        # the camera stands inside the room at eye height
        c = cam.center
        assert 0 < c[0] < lx and 0 < c[1] < ly and 1.0 <= c[2] <= 1.8


def test_rooms_vary_and_are_deterministic(tiny_room):
    cfg, sc = tiny_room
    again = make_room(cfg, 0)
    cam = sc["cameras"][0]
    assert np.array_equal(sc["renderer"].color(cam, 1), again["renderer"].color(again["cameras"][0], 1))
    other = make_room(cfg, 1)
    assert other["size"] != sc["size"] and sc["kinds"][:2] == ["floor", "ceiling"]
    img = sc["renderer"].color(cam, 1)
    assert img.dtype == np.uint8 and img.std() > 3  # lit and textured, not a flat image


def test_room_writes_a_canonical_scene(tmp_path, tiny_room):
    from reconbench.scene import Scene

    cfg, sc = tiny_room
    d = tmp_path / "room_00"
    d.mkdir()
    write_room(cfg, 0, d, "room_00")
    scene = Scene.open(d)
    assert scene.info.kind == "synthetic_room" and len(scene.cameras()) == 2
    assert scene.load_image(1).shape == (16, 24, 3)
    depth = scene.load_depth(1)
    assert depth.dtype == np.float32
    np.testing.assert_array_equal(depth, sc["renderer"].depth(sc["cameras"][1]))
    assert (d / "geometry" / "mesh.ply").is_file()


def test_rooms_come_through_ingest(tmp_path, tiny_room):
    """Kind `synthetic_room` is a registered procedural source: run_ingest writes `<name>_NN` rooms that
    equal write_room's (no path needed; the run seed 0 leaves the options' seed as is)."""
    from reconbench.ingest import IngestConfig, SourceConfig, run_ingest
    from reconbench.ingest.registry import PROCEDURAL_KINDS
    from reconbench.scene import Scene

    cfg, sc = tiny_room
    assert "synthetic_room" in PROCEDURAL_KINDS
    src = SourceConfig(name="rooms", kind="synthetic_room",
                       options={"n_scenes": 2, "views": 2, "width": 24, "height": 16, "supersample": 1, "seed": 5})
    names = run_ingest(IngestConfig(sources=[src]), tmp_path / "scenes", seed=0, reuse=False)
    assert names == ["rooms_00", "rooms_01"]
    scene = Scene.open(tmp_path / "scenes" / "rooms_00")
    assert scene.info.kind == "synthetic_room" and len(scene.cameras()) == 2
    np.testing.assert_array_equal(scene.load_depth(1), sc["renderer"].depth(sc["cameras"][1]))


def test_room_config_rejects_bad_values():
    with pytest.raises(ValueError, match="room_size"):
        RoomConfig(room_size=(1.0, 3.0))
    with pytest.raises(ValueError, match="too small"):
        RoomConfig(width=4)


def test_depth_batch_color_jitter():
    """color_jitter 0 gives the frames as they are (up to the flip); j > 0 scales each frame by a gain
    within exp(+-1.25 j) per channel (brightness +-j, channel +-j/4), clipped to [0, 1]; depth untouched."""
    from reconbench.families.mono_depth.data import DepthArrays
    from reconbench.families.mono_depth.data import rgb_tensor
    from reconbench.families.mono_depth.train import depth_batch

    rng = np.random.default_rng(0)
    rgb = rng.integers(20, 120, (3, 8, 8, 3)).astype(np.uint8)
    arrays = DepthArrays(rgb, rng.uniform(1, 3, (3, 8, 8)).astype(np.float32), np.array(["a", "b", "c"]),
                         np.arange(3))
    x0, d0 = depth_batch(arrays, np.random.default_rng(1), 6)
    x1, d1 = depth_batch(arrays, np.random.default_rng(1), 6, color_jitter=0.4)
    torch.testing.assert_close(d0, d1)
    ref = rgb_tensor(rgb)
    for img in x0:   # each is one of the frames, maybe flipped
        assert any(torch.equal(img, f) or torch.equal(img, f.flip(-1)) for f in ref)
    gain = (x1 / x0).reshape(6, 3, -1)
    assert torch.allclose(gain, gain[..., :1], atol=1e-5)               # one gain per frame and channel
    assert (gain > np.exp(-0.5) - 1e-6).all() and (gain < np.exp(0.5) + 1e-6).all()
    assert not torch.allclose(gain, torch.ones_like(gain))
    assert float(x1.min()) >= 0.0 and float(x1.max()) <= 1.0
    with pytest.raises(ValueError, match="color_jitter"):
        from reconbench.families.mono_depth.config import DataConfig
        DataConfig(color_jitter=2.0)
