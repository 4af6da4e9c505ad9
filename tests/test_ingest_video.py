"""`video` sources: a clip (or a folder of clips and photos) becomes a photo scene of sharp, spread frames."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from reconbench import cli
from reconbench.config import from_dict
from reconbench.ingest import IngestConfig, IngestContext, IngestError, SourceConfig, detect_format, run_ingest
from reconbench.ingest.readers.video import best_per_bin, read_video
from test_cli import make_repo, run_cli

W, H, FPS = 128, 96, 30
BLURRED = {7, 22, 40, 10, 11, 13, 14}   # bin 2 of 12 (frames 10-14) keeps only frame 12 sharp


def write_clip(path: Path, n: int = 60, blurred: set[int] = BLURRED) -> Path:
    """An H.264 clip of `n` frames of a blocky noise texture sliding 2 px per frame; frames in `blurred`
    get a Gaussian blur (sigma 2.5 px)."""
    import imageio_ffmpeg

    rng = np.random.default_rng(0)
    texture = np.kron(rng.integers(0, 255, (H // 4, (W + 2 * n) // 4 + 1)), np.ones((4, 4)))
    gen = imageio_ffmpeg.write_frames(str(path), (W, H), fps=FPS, codec="libx264", quality=9, macro_block_size=16,
                                      ffmpeg_log_level="error")
    gen.send(None)
    for k in range(n):
        f = texture[:H, 2 * k:2 * k + W]
        if k in blurred:
            f = ndimage.gaussian_filter(f, 2.5)
        gen.send(np.ascontiguousarray(np.repeat(f[:, :, None], 3, axis=2).clip(0, 255).astype(np.uint8)))
    gen.close()
    return path


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return write_clip(tmp_path_factory.mktemp("clips") / "walk.mp4")


def ingest(tmp_path: Path, sources: list[dict], **ingest) -> tuple[list[str], Path]:
    cfg = from_dict(IngestConfig, {"sources": sources, **ingest}, "ingest")
    scenes = tmp_path / "data" / "scenes"
    return run_ingest(cfg, scenes, 0, tmp_path), scenes


def test_a_clip_keeps_the_sharpest_frame_of_each_equal_bin(tmp_path, clip):
    names, scenes = ingest(tmp_path, [{"name": "walk", "kind": "video", "path": str(clip)}], video_frames=12)
    info = json.loads((scenes / "walk" / "scene.json").read_text())
    assert names == ["walk"] and info["kind"] == "images" and info["extra"]["run_sfm"]
    views = info["extra"]["views"]
    frames = [v["frame"] for v in views]
    assert len(frames) == 12 and len(sorted((scenes / "walk" / "images").glob("*.png"))) == 12
    assert [f // 5 for f in frames] == list(range(12))        # one per bin of 5 frames: spread over the clip
    assert not set(frames) & BLURRED and frames[2] == 12       # a sharp frame wins its bin
    assert all(v["time_s"] == pytest.approx(v["frame"] / FPS, abs=1e-3) and v["file"] == "walk.mp4" for v in views)
    assert info["extra"]["video"]["clips"][0]["frames_decoded"] == 60
    with Image.open(scenes / "walk" / "images" / "0000.png") as im:
        assert im.size == (W, H) and im.mode == "RGB"


def test_frames_are_capped_by_the_clip_and_by_max_image_size(tmp_path):
    short = write_clip(tmp_path / "short.mov", n=8, blurred=set())
    src = SourceConfig("short", "video", str(short), options={"frames": 24})
    read_video(src, tmp_path / "s", IngestContext(max_image_size=64, repo_root=tmp_path))
    views = json.loads((tmp_path / "s" / "short" / "scene.json").read_text())["extra"]["views"]
    assert [v["frame"] for v in views] == list(range(8)) and views[0]["size"] == [64, 48]


def test_a_folder_of_clips_and_photos_is_one_scene(tmp_path, clip):
    folder = tmp_path / "desk"
    folder.mkdir()
    (folder / "b_walk.mp4").write_bytes(clip.read_bytes())
    rng = np.random.default_rng(1)
    for name in ("a.png", "c.jpg"):
        Image.fromarray(rng.integers(0, 255, (40, 50, 3), dtype=np.uint8)).save(folder / name)
    assert detect_format(folder) == "video" and detect_format(clip) == "video"
    _, scenes = ingest(tmp_path, [{"name": "desk", "kind": "video", "path": "desk", "options": {"frames": 4}}],
                       video_frames=6)   # the source's own option wins
    views = json.loads((scenes / "desk" / "scene.json").read_text())["extra"]["views"]
    assert [v["file"] for v in views] == ["a.png"] + ["b_walk.mp4"] * 4 + ["c.jpg"]
    assert "frame" not in views[0] and views[0]["size"] == [50, 40]


def test_bins_and_config_validation():
    assert best_per_bin(np.array([3.0, 1.0, 2.0]), 24) == [0, 1, 2]
    with pytest.raises(ValueError, match="video_frames must be 3-2000"):
        IngestConfig(video_frames=1)
    cfg = IngestConfig(sources=[SourceConfig("v", "video", "v.mp4")], video_frames=9)
    assert cfg.sources[0].options == {"frames": 9}   # so the ingest cache key sees it


def test_a_corrupt_clip_is_one_line_naming_it_and_changes_nothing(tmp_path, capsys):
    root = make_repo(tmp_path)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    before = (root / "params.yaml").read_bytes()
    rc, _, err = run_cli(["--root", str(root), "ingest", str(bad), "--no-run"], capsys)
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "bad.mp4: cannot decode video" in err and "re-encode" in err, err
    assert (root / "params.yaml").read_bytes() == before and not (root / "data").exists()

    # through the stage: the previous data/scenes stays byte-identical
    write_clip(tmp_path / "ok.mp4", n=6, blurred=set())
    _, scenes = ingest(tmp_path, [{"name": "ok", "kind": "video", "path": "ok.mp4"}])
    snapshot = {p: p.read_bytes() for p in scenes.rglob("*") if p.is_file()}
    with pytest.raises(IngestError, match="bad.mp4: cannot decode video"):
        ingest(tmp_path, [{"name": "ok", "kind": "video", "path": "ok.mp4"},
                          {"name": "bad", "kind": "video", "path": "bad.mp4"}])
    assert {p: p.read_bytes() for p in scenes.rglob("*") if p.is_file()} == snapshot
    assert sorted(p.name for p in scenes.parent.iterdir()) == ["scenes"]   # no temp folder left


def test_too_few_frames_and_unsupported_containers_are_clear(tmp_path):
    ctx = IngestContext(repo_root=tmp_path)
    two = write_clip(tmp_path / "two.mp4", n=2, blurred=set())
    with pytest.raises(IngestError, match="two.mp4: only 2 decodable frame.*record a longer clip"):
        read_video(SourceConfig("two", "video", str(two)), tmp_path / "s", ctx)
    gif = tmp_path / "anim.gif"
    gif.write_bytes(b"GIF89a")
    with pytest.raises(IngestError, match=r"anim.gif: .gif is not a supported video container.*ffmpeg -i anim.gif"):
        read_video(SourceConfig("gif", "video", str(gif)), tmp_path / "s2", ctx)
    with pytest.raises(IngestError, match="video clip"):
        detect_format(gif)


def test_cli_ingest_adds_a_clip_as_a_video_source(tmp_path, capsys, clip):
    root = make_repo(tmp_path)
    rc, out, err = run_cli(["--root", str(root), "ingest", str(clip), "--no-run"], capsys)
    assert rc == 0, err
    assert "added source 'walk' (kind video, 1 scene(s))" in out
    assert "- {name: walk, kind: video, path: " in (root / "params.yaml").read_text()
