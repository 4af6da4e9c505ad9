"""RGB-D depth encodings: synthetic depth files of known metres in every format, explicit and detected."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from reconbench.config import ConfigError
from reconbench.ingest import IngestContext, SourceConfig
from reconbench.ingest.readers.rgbd import (check_depth, decode_depth, detect_depth_format, read_raw_depth,
                                            read_rgbd)
from reconbench.scene import Scene

H, W = 48, 64


def known_depth(seed: int = 0) -> np.ndarray:
    """(H, W) metres: a tilted plane 1.2-3.6 m with noise (median ~2.4 m), a 10% hole of unknowns."""
    rng = np.random.default_rng(seed)
    d = np.linspace(1.2, 3.6, W)[None].repeat(H, 0) + rng.normal(0, 0.01, (H, W))
    d[:5, :30] = np.nan
    return d


def encode(depth: np.ndarray, fmt: str) -> np.ndarray:
    """The stored samples of `depth` (metres, NaN unknown) in format `fmt` (the inverse of each decoder)."""
    valid = np.isfinite(depth)
    if fmt == "tum":
        return np.where(valid, np.rint(np.nan_to_num(depth) * 5000), 0).astype(np.uint16)
    if fmt == "mm":
        return np.where(valid, np.rint(np.nan_to_num(depth) * 1000), 0).astype(np.uint16)
    if fmt == "sun":
        d = np.where(valid, np.rint(np.nan_to_num(depth) * 1000), 0).astype(np.uint16)
        return ((d << 3) | (d >> 13)).astype(np.uint16)
    if fmt == "nyu":  # metres = 351.3 / (1092.5 - raw)
        return np.where(valid, np.rint(1092.5 - 351.3 / np.nan_to_num(depth, nan=1.0)), 2047).astype("<u2")
    return np.where(valid, depth, 0.0).astype(np.float32)


def write_frame(folder: Path, prefix: str, raw: np.ndarray, ext: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((H, W, 3), 90, np.uint8)).save(folder / f"{prefix}_color.png")
    p = folder / f"{prefix}_depth{ext}"
    if ext == ".png":
        Image.fromarray(raw).save(p)  # uint16 -> 16-bit greyscale PNG
    elif ext == ".pgm":
        p.write_bytes(f"P5\n{W} {H}\n65535\n".encode() + raw.astype("<u2").tobytes())
    elif ext == ".npy":
        np.save(p, raw)
    elif ext == ".tiff":
        Image.fromarray(raw.astype(np.float32), mode="F").save(p)
    elif ext == ".pfm":
        p.write_bytes(f"Pf\n{W} {H}\n-1.0\n".encode() + raw[::-1].astype("<f4").tobytes())
    return p


def tol(fmt: str) -> float:
    return {"tum": 1e-4, "mm": 6e-4, "sun": 6e-4, "nyu": 0.05, "float": 1e-6}[fmt]


@pytest.mark.parametrize("fmt,ext", [("tum", ".png"), ("mm", ".png"), ("sun", ".png"), ("nyu", ".pgm"),
                                     ("float", ".npy"), ("float", ".tiff"), ("float", ".pfm")])
def test_each_format_decodes_known_depth(tmp_path, fmt, ext):
    truth = known_depth()
    p = write_frame(tmp_path, "f", encode(truth, fmt), ext)
    depth = decode_depth(read_raw_depth(p), fmt)
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    np.testing.assert_array_equal(np.isnan(depth), np.isnan(truth))
    assert np.nanmax(np.abs(depth - truth)) < tol(fmt) * 3.6 ** 2 / (1 if fmt != "nyu" else 3.6)
    assert check_depth(depth, fmt) is None


def test_detection_from_file_conventions(tmp_path):
    truth = known_depth()
    cases = {  # (folder, prefix, ext, stored format) -> expected detection
        ("a", "TUM", ".png", "tum"): "tum",                 # name says TUM
        ("rgbd_dataset_freiburg1_desk", "f1", ".png", "tum"): "tum",   # TUM's folder naming
        ("b", "SUN", ".png", "sun"): "sun",                 # name says SUN
        ("c", "kitchen", ".png", "sun"): "sun",             # SUN's rotated low bits
        ("d", "scan", ".png", "mm"): "mm",                  # plain uint16: millimetres
        ("e", "NYU", ".pgm", "nyu"): "nyu",
        ("f", "x", ".npy", "float"): "float",
        ("g", "x", ".tiff", "float"): "float",
    }
    for (folder, prefix, ext, stored), expected in cases.items():
        p = write_frame(tmp_path / folder, prefix, encode(truth, stored), ext)
        assert detect_depth_format(p, read_raw_depth(p))[0] == expected, (folder, prefix)
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "depth.txt").write_text("# timestamp filename\n")  # TUM's index file beside the frame
    p = write_frame(tmp_path / "t", "frame", encode(truth, "tum"), ".png")
    fmt, why = detect_depth_format(p, read_raw_depth(p))
    assert fmt == "tum" and "depth.txt" in why


def ctx(root: Path) -> IngestContext:
    return IngestContext(seed=0, repo_root=root)


def test_tum_frame_read_right_and_options(tmp_path, caplog):
    truth = known_depth()
    write_frame(tmp_path / "cap", "TUM", encode(truth, "tum"), ".png")
    write_frame(tmp_path / "cap", "room", encode(truth, "mm"), ".png")
    with caplog.at_level(logging.WARNING, "reconbench.ingest"):
        names = read_rgbd(SourceConfig("r", "rgbd", "cap"), tmp_path / "s1", ctx(tmp_path))
    assert names == ["r_tum", "r_room"] and not caplog.records
    for name in names:
        scene = Scene.open(tmp_path / "s1" / name)
        assert np.nanmedian(scene.load_depth(0)) == pytest.approx(np.nanmedian(truth), abs=1e-3)
    assert Scene.open(tmp_path / "s1" / "r_tum").info.extra["depth_format"] == "tum"
    # the case, forced: the SUN rule on a TUM frame reads ~18 m; warned, naming the file and option
    caplog.clear()
    with caplog.at_level(logging.WARNING, "reconbench.ingest"):
        read_rgbd(SourceConfig("r", "rgbd", "cap", options={"formats": {"TUM": "sun"}}), tmp_path / "s2",
                  ctx(tmp_path))
    [rec] = caplog.records
    msg = rec.getMessage()
    assert "TUM_depth.png" in msg and "'sun'" in msg and "formats: {TUM: tum}" in msg and "outside" in msg
    # explicit `tum` (the spelling the issue saw refused) and depth_format for all frames
    read_rgbd(SourceConfig("r", "rgbd", "cap", options={"formats": {"TUM": "tum"}}), tmp_path / "s3", ctx(tmp_path))
    read_rgbd(SourceConfig("r", "rgbd", "cap", options={"depth_format": "TUM"}), tmp_path / "s4", ctx(tmp_path))
    assert np.nanmedian(Scene.open(tmp_path / "s4" / "r_room").load_depth(0)) == pytest.approx(0.2 * np.nanmedian(truth), abs=1e-3)
    with pytest.raises(ConfigError, match="unknown depth format 'kinect'.*'tum'"):
        read_rgbd(SourceConfig("r", "rgbd", "cap", options={"formats": {"TUM": "kinect"}}), tmp_path / "s5",
                  ctx(tmp_path))
    with pytest.raises(ValueError, match=r"\['nope'\] not in"):
        read_rgbd(SourceConfig("r", "rgbd", "cap", options={"formats": {"nope": "tum"}}), tmp_path / "s6",
                  ctx(tmp_path))


def test_sanity_check_flags_sparse_frames_and_wrong_ranges():
    d = known_depth()
    assert "median depth 18" in check_depth(d * 7.6, "tum")
    sparse = d.copy()
    sparse[: int(H * 0.9)] = np.nan
    assert "only 10% of pixels" in check_depth(sparse, "mm")
    assert check_depth(d, "float") is None
