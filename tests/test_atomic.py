import pytest

from reconbench.atomic import atomic_dir, atomic_path, write_json


def test_atomic_path_keeps_old_file_on_crash(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("good")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert target.read_text() == "good"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]  # no temp file left behind


def test_atomic_dir_replaces_only_on_success(tmp_path):
    target = tmp_path / "scenes"
    target.mkdir()
    (target / "a").write_text("old")
    with pytest.raises(ValueError):
        with atomic_dir(target) as tmp:
            (tmp / "b").write_text("new")
            raise ValueError("crash")
    assert sorted(p.name for p in target.iterdir()) == ["a"]
    with atomic_dir(target) as tmp:
        (tmp / "b").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["b"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scenes"]


def test_write_json_nan_becomes_null(tmp_path):
    write_json(tmp_path / "m.json", {"a": float("nan"), "b": 1.5})
    assert (tmp_path / "m.json").read_text().replace(" ", "").replace("\n", "") == '{"a":null,"b":1.5}'
