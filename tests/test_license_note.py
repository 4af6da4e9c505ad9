"""Issue 14.6: scene.json `license` holds license text or the reader's citation note, never a README's description."""

from __future__ import annotations

import numpy as np
from PIL import Image

from reconbench.ingest import IngestContext, SourceConfig
from reconbench.ingest.common import license_note
from reconbench.ingest.readers.middlebury import read_middlebury_mvs
from reconbench.ingest.readers.strecha import read_strecha
from reconbench.scene import read_scene_info

TEMPLE_README_START = "templeSparseRing data set -- 16 views sampled on a ring"


def test_middlebury_readme_description_stays_out_of_license(shared_data, tmp_path):
    src = SourceConfig("temple", "middlebury_mvs", str(shared_data / "middlebury_mvs" / "templeSparseRing"))
    [name] = read_middlebury_mvs(src, tmp_path, IngestContext(repo_root=tmp_path, max_image_size=64))
    info = read_scene_info(tmp_path / name)
    assert info.license == "Middlebury multi-view stereo; cite Seitz et al. 2006"
    assert "README" not in info.license and "16 views" not in info.license and "bounding box" not in info.license
    assert info.extra["bbox"][0] == [-0.073568, 0.021728, -0.012445]  # the README still gives the bbox


def test_strecha_usage_readme_is_not_a_license(shared_data, tmp_path):
    src = SourceConfig("hj", "strecha", str(shared_data / "strecha_Herz-Jesus-P8"))
    [name] = read_strecha(src, tmp_path, IngestContext(repo_root=tmp_path, max_image_size=64))
    assert read_scene_info(tmp_path / name).license == "research use; cite Strecha et al. 2008"


def test_license_files_and_license_lines_are_used(tmp_path):
    d = tmp_path / "set"
    d.mkdir()
    (d / "README.md").write_text("# My set\n\nTwenty photos of a desk, taken in 2020.\n\nLicense: CC-BY 4.0\n")
    assert license_note(d, "fb") == "README.md: License: CC-BY 4.0 | fb"
    (d / "LICENSE").write_text("MIT License\n\nCopyright (c) 2024 Someone\n")
    assert license_note(d) == "LICENSE: MIT License Copyright (c) 2024 Someone"
    e = tmp_path / "plain"
    e.mkdir()
    (e / "README.txt").write_text("A ring of 16 views of a plaster temple.\nThe bounding box is (0 0 0) (1 1 1).\n")
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(e / "a.png")
    assert license_note(e, "cite X") == "cite X"
    assert license_note(e / "a.png") == ""
