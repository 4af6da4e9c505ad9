"""Issue 9.1: no source name can make ingest write outside data/scenes (one validating `scene_dir`)."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from reconbench.config import ConfigError, from_dict
from reconbench.ingest import READERS, IngestConfig, IngestContext, get_reader
from reconbench.scene import SceneError, check_scene_name, scene_dir
from test_ingest import make_colmap, make_photo_folder

HOSTILE = ["../../etc", "../../../x", "..", ".", "a/b", "/abs", "", "-rf", ".hidden", "a\\b", "<img src=x>", "x" * 201]

# A tiny valid input for every source kind (path relative to the test's repo root) and its options.
TINY_OPTIONS = {
    "synthetic_ring": {"n_views": 2, "width": 16, "height": 12, "n_objects": 1},
    "synthetic_trees": {"trees": {"n_trees": 1, "flushes": [2, 2], "max_segments": 200},
                        "render": {"n_views": 1, "image_size": 16}},
    "synthetic_tabletop": {"n_scenes": 1, "views": 2, "width": 16, "height": 12, "supersample": 1},
}


def make_inputs(root: Path, shared: Path) -> dict[str, str]:
    make_photo_folder(root / "photos", 3)
    make_colmap(root / "proj")
    (root / "cloud.xyz").write_text("0 0 0\n1 2 3\n-1 0.5 2\n")
    from test_ingest_video import write_clip

    write_clip(root / "clip.mp4", n=4, blurred=set())
    return {"images": "photos", "colmap": "proj/sparse", "pointcloud": "cloud.xyz", "video": "clip.mp4",
            "strecha": str(shared / "strecha_Herz-Jesus-P8"),
            "middlebury_mvs": str(shared / "middlebury_mvs" / "templeSparseRing"),
            "middlebury_stereo": str(shared / "middlebury_stereo" / "cones"),
            "rgbd": str(shared / "rgbd_real")}


def snapshot(top: Path, skip: Path) -> set[str]:
    out = set()
    for d, dirs, files in os.walk(top):
        if Path(d).resolve() == skip.resolve():
            dirs[:] = []
            continue
        out |= {os.path.join(d, f) for f in files + dirs}
    return out


@pytest.mark.parametrize("name", ["ring", "fountain-P11", "a.b_c-1", "_x", "Lille_2"])
def test_valid_names_give_a_folder_inside_the_root(tmp_path, name):
    assert scene_dir(tmp_path, name) == tmp_path / name and not (tmp_path / name).exists()


@pytest.mark.parametrize("name", HOSTILE)
def test_hostile_names_refused(tmp_path, name):
    with pytest.raises(SceneError, match="not allowed"):
        scene_dir(tmp_path / "scenes", name)
    with pytest.raises(SceneError):
        check_scene_name(name)


def test_a_symlink_out_of_the_root_is_refused(tmp_path):
    (tmp_path / "scenes").mkdir()
    (tmp_path / "outside").mkdir()
    (tmp_path / "scenes" / "evil").symlink_to(tmp_path / "outside")
    with pytest.raises(SceneError, match="outside"):
        scene_dir(tmp_path / "scenes", "evil")


@pytest.mark.parametrize("kind", sorted(READERS))
@pytest.mark.parametrize("name", ["../../etc", "../../../x", "..", "a/b"])
def test_source_names_validated_when_params_load(kind, name):
    src = {"name": name, "kind": kind} | ({} if kind.startswith("synthetic") else {"path": "somewhere"})
    with pytest.raises(ConfigError, match=r"ingest.sources\[0\].*source name .* not allowed"):
        from_dict(IngestConfig, {"sources": [src]}, "ingest")


@pytest.mark.parametrize("kind", sorted(READERS))
@pytest.mark.parametrize("name", ["../../etc", "../../../x"])
def test_no_reader_writes_outside_the_scenes_root(tmp_path, shared_data, kind, name):
    """Every reader and generator, called directly with a hostile name (as if config validation were
    bypassed), refuses it or writes only inside scenes_root; nothing appears anywhere else."""
    root = tmp_path / "repo"
    root.mkdir()
    paths = make_inputs(root, shared_data)
    scenes = root / "data" / "scenes"
    scenes.mkdir(parents=True)
    before = snapshot(tmp_path, scenes)
    src = SimpleNamespace(name=name, kind=kind, path=paths.get(kind, ""), optional=False,
                          options=TINY_OPTIONS.get(kind, {}))
    ctx = IngestContext(seed=0, max_image_size=64, repo_root=root, png_compress_level=0)
    try:
        produced = get_reader(kind)(src, scenes, ctx)
    except (SceneError, ValueError) as e:
        assert "not allowed" in str(e) or "not a valid" in str(e), e
        produced = []
    assert snapshot(tmp_path, scenes) == before, f"{kind}: files created outside {scenes}"
    for n in produced:  # a reader that sanitises file-derived names must still land inside
        assert (scenes / n).resolve().parent == scenes.resolve()
    assert {p.name for p in scenes.iterdir()} == set(produced)
