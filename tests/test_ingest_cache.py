"""Incremental ingest: a second run re-reads only the sources whose config or input contents changed."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from PIL import Image

from reconbench.config import from_dict
from reconbench.ingest import IngestConfig, run_ingest
from reconbench.ingest.cache import CONTENTS

RING = {"n_views": 3, "width": 48, "height": 36, "n_objects": 2}


def photos(folder: Path, n: int = 3, seed: int = 0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for k in range(n):
        Image.fromarray(rng.integers(0, 255, (30, 40, 3), dtype=np.uint8)).save(folder / f"p{k}.bmp")  # uncompressed: a pixel edit keeps the size
    return folder


def cfg_of(sources: list[dict]) -> IngestConfig:
    return from_dict(IngestConfig, {"sources": sources}, "ingest")


def snapshot(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def counting_readers(monkeypatch) -> list[str]:
    """Patch run_ingest's reader lookup so every real read is recorded by source name."""
    import reconbench.ingest.run as run_mod

    calls, real = [], run_mod.get_reader

    def get(kind):
        reader = real(kind)
        return lambda src, root, ctx: (calls.append(src.name), reader(src, root, ctx))[1]

    monkeypatch.setattr(run_mod, "get_reader", get)
    return calls


def test_second_ingest_reads_only_the_added_or_changed_source(tmp_path, monkeypatch):
    calls = counting_readers(monkeypatch)
    photos(tmp_path / "a")
    photos(tmp_path / "b", seed=1)
    scenes = tmp_path / "scenes"
    base = [{"name": "ring", "kind": "synthetic_ring", "options": RING}, {"name": "a", "kind": "images", "path": "a"}]
    assert run_ingest(cfg_of(base), scenes, 0, tmp_path) == ["ring", "a"]
    assert calls == ["ring", "a"]
    first = snapshot(scenes)

    # one added source: only it is read, the others are reused byte for byte
    calls.clear()
    added = base + [{"name": "b", "kind": "images", "path": "b"}]
    assert run_ingest(cfg_of(added), scenes, 0, tmp_path) == ["ring", "a", "b"]
    assert calls == ["b"]
    second = snapshot(scenes)
    # (the manifest and the digest views, dot files, list the new source too)
    assert {k: v for k, v in second.items() if not k.startswith(("b/", "."))} == \
        {k: v for k, v in first.items() if not k.startswith(".")}

    # nothing changed: nothing read, and the output equals a fresh ingest without the cache
    calls.clear()
    run_ingest(cfg_of(added), scenes, 0, tmp_path)
    assert calls == [] and snapshot(scenes) == second
    fresh = tmp_path / "fresh"
    run_ingest(cfg_of(added), fresh, 0, tmp_path, reuse=False)
    assert snapshot(fresh) == second

    # `benchmark: false` (a capture no family reads) changes no scene: nothing is re-read, and only the
    # benchmark view, which the family stages depend on, loses the source's scene
    calls.clear()
    capture = added[:2] + [dict(added[2], benchmark=False)]
    run_ingest(cfg_of(capture), scenes, 0, tmp_path)
    assert calls == []
    bench = json.loads((scenes / ".benchmark.json").read_text())
    assert sorted(bench) == sorted(set(json.loads((scenes / CONTENTS).read_text())) - {"b"})
    assert json.loads((scenes / ".source.b.json").read_text()) == {"b": json.loads((scenes / CONTENTS).read_text())["b"]}
    run_ingest(cfg_of(added), scenes, 0, tmp_path)

    # a content change with the same size and mtime is seen (contents are hashed, not stat'ed)
    calls.clear()
    img = tmp_path / "a" / "p1.bmp"
    st = img.stat()
    data = bytearray(img.read_bytes())
    data[-1] ^= 0xFF  # one pixel channel
    img.write_bytes(bytes(data))
    os.utime(img, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (img.stat().st_size, img.stat().st_mtime_ns) == (st.st_size, st.st_mtime_ns)
    run_ingest(cfg_of(added), scenes, 0, tmp_path)
    assert calls == ["a"]

    # an option change or another seed re-reads the sources it affects
    calls.clear()
    changed = [{"name": "ring", "kind": "synthetic_ring", "options": dict(RING, n_objects=3)}] + added[1:]
    run_ingest(cfg_of(changed), scenes, 0, tmp_path)
    assert calls == ["ring"]
    calls.clear()
    run_ingest(cfg_of(changed), scenes, 1, tmp_path)
    assert calls == ["ring", "a", "b"]


def test_reuse_keeps_the_previous_output_intact_on_failure(tmp_path, monkeypatch):
    photos(tmp_path / "a")
    scenes = tmp_path / "scenes"
    src = [{"name": "a", "kind": "images", "path": "a"}]
    run_ingest(cfg_of(src), scenes, 0, tmp_path)
    before = snapshot(scenes)
    (tmp_path / "bad").mkdir()
    for k in range(3):
        (tmp_path / "bad" / f"x{k}.jpg").write_bytes(b"not a jpeg")
    try:
        run_ingest(cfg_of(src + [{"name": "bad", "kind": "images", "path": "bad"}]), scenes, 0, tmp_path)
    except Exception as e:
        assert "x0.jpg" in str(e)
    else:
        raise AssertionError("fake .jpg files must fail")
    assert snapshot(scenes) == before  # reused folders were linked, not moved out of the old output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a", "bad", "scenes"]


def test_contents_file_changes_exactly_when_a_scene_file_does(tmp_path):
    """`data/scenes/.contents.json` stands for the whole folder in the later stages' DVC deps: it must
    be rewritten by every ingest, equal for equal scenes and different after any change of a scene file."""
    import json

    from reconbench.ingest.cache import scene_contents

    photos(tmp_path / "a")
    scenes = tmp_path / "scenes"
    src = [{"name": "ring", "kind": "synthetic_ring", "options": RING}, {"name": "a", "kind": "images", "path": "a"}]
    run_ingest(cfg_of(src), scenes, 0, tmp_path)
    written = json.loads((scenes / CONTENTS).read_text())
    assert sorted(written) == ["a", "ring"] and written == scene_contents(scenes)
    run_ingest(cfg_of(src), scenes, 0, tmp_path, reuse=False)  # re-read from scratch: same bytes, same digests
    assert json.loads((scenes / CONTENTS).read_text()) == written

    img = next((scenes / "a" / "images").iterdir())
    data = bytearray(img.read_bytes())
    data[-1] ^= 1
    img.write_bytes(bytes(data))
    edited = scene_contents(scenes)
    assert edited["a"] != written["a"] and edited["ring"] == written["ring"]
    img.rename(img.with_name("renamed" + img.suffix))
    assert scene_contents(scenes)["a"] not in (written["a"], edited["a"])
