"""The digest views of data/scenes and data/poses (reconbench.scene_views): what each covers, that an
unchanged view keeps its bytes and mtime, and that a family asking for a `benchmark: false` scene is told
which source to change."""

import json

import pytest

from reconbench import scene_views
from reconbench.poses import write_pose_views


def make_scenes(root, files: dict[str, dict[str, bytes]]):
    for scene, content in files.items():
        for rel, data in content.items():
            (root / scene / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / scene / rel).write_bytes(data)


INDEX = {"tabletop": {"scenes": ["tabletop_00", "tabletop_01"], "benchmark": True},
         "mine": {"scenes": ["mine"], "benchmark": False},
         "fountain_p11": {"scenes": [], "benchmark": False}}      # named by dvc.yaml, not ingested


def test_views_cover_all_the_benchmark_and_each_source(tmp_path):
    make_scenes(tmp_path, {"tabletop_00": {"a.txt": b"1"}, "tabletop_01": {"a.txt": b"2"},
                           "mine": {"images/0.png": b"x"}})
    (tmp_path / ".hidden.tmp").mkdir()                 # a temporary folder is not a scene
    contents = scene_views.folder_contents(tmp_path)
    assert sorted(contents) == ["mine", "tabletop_00", "tabletop_01"]
    assert len(set(contents.values())) == 3            # different files, different digests
    scene_views.write_views(tmp_path, contents, INDEX)
    read = lambda name: json.loads((tmp_path / name).read_text())   # noqa: E731
    assert read(".contents.json") == contents
    assert sorted(read(".benchmark.json")) == ["tabletop_00", "tabletop_01"]
    assert read(".source.mine.json") == {"mine": contents["mine"]}
    assert read(".source.fountain_p11.json") == {}
    assert scene_views.benchmark_names(tmp_path) == {"tabletop_00", "tabletop_01"}


def test_a_change_to_one_source_rewrites_only_its_views(tmp_path):
    make_scenes(tmp_path, {"tabletop_00": {"a.txt": b"1"}, "tabletop_01": {"a.txt": b"2"}, "mine": {"b": b"x"}})
    scene_views.write_views(tmp_path, scene_views.folder_contents(tmp_path), INDEX)
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in tmp_path.glob(".*.json")}
    (tmp_path / "mine" / "b").write_bytes(b"changed")
    scene_views.write_views(tmp_path, scene_views.folder_contents(tmp_path), INDEX)
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in tmp_path.glob(".*.json")}
    changed = {n for n in before if before[n] != after[n]}
    assert changed == {".contents.json", ".source.mine.json"}
    # a source dropped from the index loses its view
    scene_views.write_views(tmp_path, scene_views.folder_contents(tmp_path),
                            {k: v for k, v in INDEX.items() if k != "mine"})
    assert not (tmp_path / ".source.mine.json").exists()


def test_pose_views_follow_the_scenes_index(tmp_path):
    scenes, poses = tmp_path / "scenes", tmp_path / "poses"
    make_scenes(scenes, {"tabletop_00": {"a": b"1"}, "mine": {"b": b"2"}})
    (scenes / scene_views.SOURCES_INDEX).write_text(json.dumps(INDEX))
    make_scenes(poses, {"mine": {"cameras.parquet": b"c"}})
    write_pose_views(scenes, poses)
    assert json.loads((poses / ".benchmark.json").read_text()) == {}        # no benchmark scene was posed
    assert list(json.loads((poses / ".source.mine.json").read_text())) == ["mine"]


def test_only_benchmark_and_require_benchmark(tmp_path):
    assert scene_views.only_benchmark(tmp_path, ["a", "b"]) == ["a", "b"]   # no view: a folder ingest did not write
    scene_views.require_benchmark(tmp_path, "a", "mvs.data.real_scenes")
    make_scenes(tmp_path, {"tabletop_00": {"a": b"1"}, "mine": {"b": b"2"}})
    (tmp_path / scene_views.SOURCES_INDEX).write_text(json.dumps(INDEX))
    scene_views.write_views(tmp_path, scene_views.folder_contents(tmp_path), INDEX)
    assert scene_views.only_benchmark(tmp_path, ["mine", "tabletop_00"]) == ["tabletop_00"]
    scene_views.require_benchmark(tmp_path, "tabletop_00", "mvs.data.real_scenes")
    with pytest.raises(ValueError, match=r"mvs.data.real_scenes names scene 'mine'.*source 'mine'.*benchmark: true"):
        scene_views.require_benchmark(tmp_path, "mine", "mvs.data.real_scenes")
