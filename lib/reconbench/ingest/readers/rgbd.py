"""`rgbd` source: single RGB-D frames, one scene per frame (e.g. ../shared/data/rgbd_real).

A frame is a pair `<P>_color.<ext>` + `<P>_depth.<ext>`. Depth encodings:

- `nyu` (NYU Depth v2 raw Kinect, a .pgm that is little-endian despite its header):
  metres = 351.3 / (1092.5 - raw); raw 2047 = invalid.
- `sun` (SUN RGB-D .png uint16): rotate the 16 bits right by 3, then metres = value / 1000; 0 = invalid.

By default .pgm means `nyu` and .png means `sun`; option `formats: {<P>: nyu|sun}` overrides.
No intrinsics ship; the standard Kinect values fx = fy = 525, cx = 319.5, cy = 239.5 are used,
with an identity pose (each frame is its own world).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from reconbench.ingest.common import (IMAGE_EXTENSIONS, IngestError, fit_scale, image_rel, license_note, load_rgb,
                                      new_scene_dir, parse_options, resize_nearest, resize_to, save_depth, save_png,
                                      scene_name)
from reconbench.scene import Camera, SceneInfo, write_cameras, write_scene_info

PROVENANCE = "NYU Depth v2 (Silberman et al. 2012) and SUN RGB-D (Song et al. 2015) frames, via Open3D test data"
NYU_INVALID = 2047


@dataclass
class RGBDOptions:
    formats: dict[str, str] = field(default_factory=dict)   # frame prefix -> "nyu" | "sun"
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    provenance: str = ""


def decode_nyu_depth(raw: np.ndarray) -> np.ndarray:
    """NYU Depth v2 raw Kinect disparity (H, W) integers -> (H, W) float32 metres, NaN invalid.

    metres = 351.3 / (1092.5 - raw); raw == 2047 (no return) and raw >= 1092.5 (non-positive
    denominator) are invalid.

    >>> decode_nyu_depth(np.array([[741.2, 2047]])).round(3).tolist()
    [[1.0, nan]]
    """
    raw = np.asarray(raw, dtype=np.float64)
    denom = 1092.5 - raw
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = 351.3 / denom
    depth[(raw == NYU_INVALID) | (denom <= 0)] = np.nan
    return depth.astype(np.float32)


def decode_sun_depth(raw: np.ndarray) -> np.ndarray:
    """SUN RGB-D depth PNG values (H, W) uint16 -> (H, W) float32 metres, NaN invalid.

    d = (raw >> 3) | (raw << 13) as 16 bits (a right rotation by 3), metres = d / 1000; d == 0 invalid.

    >>> decode_sun_depth(np.array([[8000, 0]], dtype=np.uint16)).tolist()
    [[1.0, nan]]
    """
    raw = np.asarray(raw)
    if raw.dtype != np.uint16:
        if raw.min() < 0 or raw.max() > 0xFFFF:
            raise ValueError("SUN depth values must fit in 16 bits")
        raw = raw.astype(np.uint16)
    d = ((raw >> 3) | (raw << 13)).astype(np.uint16)
    depth = d.astype(np.float32) / 1000.0
    depth[d == 0] = np.nan
    return depth


def read_pgm_little_endian(path: Path) -> np.ndarray:
    """(H, W) uint16 from a binary 16-bit PGM whose samples are little-endian (NYU's quirk)."""
    data = path.read_bytes()
    tokens, pos = [], 0
    while len(tokens) < 4:  # magic, width, height, maxval; '#' comments allowed between them
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            pos = data.index(b"\n", pos) + 1
            continue
        end = pos
        while end < len(data) and not data[end:end + 1].isspace():
            end += 1
        tokens.append(data[pos:end])
        pos = end
    pos += 1  # the single whitespace byte after maxval
    if tokens[0] != b"P5":
        raise IngestError(f"{path}: not a binary PGM (magic {tokens[0]!r})")
    w, h, maxval = (int(t) for t in tokens[1:])
    if maxval < 256:
        raise IngestError(f"{path}: 8-bit PGM, expected 16-bit raw Kinect depth")
    n = w * h * 2
    if len(data) - pos < n:
        raise IngestError(f"{path}: truncated, {len(data) - pos} bytes of pixel data for {w}x{h} 16-bit")
    return np.frombuffer(data, dtype="<u2", count=w * h, offset=pos).reshape(h, w)


def _decode_file(path: Path, fmt: str) -> np.ndarray:
    if fmt == "nyu":
        return decode_nyu_depth(read_pgm_little_endian(path))
    if fmt == "sun":
        try:
            with Image.open(path) as im:
                raw = np.asarray(im).astype(np.uint16)
        except OSError as e:
            raise IngestError(f"{path}: cannot read depth PNG ({e})") from e
        return decode_sun_depth(raw)
    raise IngestError(f"{path}: unknown depth format {fmt!r}; use 'nyu' or 'sun'")


def find_frames(folder: Path) -> list[tuple[str, Path, Path]]:
    """[(prefix, color path, depth path)] for every `<P>_depth.*` with a matching `<P>_color.*`."""
    frames = []
    for depth in sorted(folder.glob("*_depth.*")):
        prefix = depth.name[: depth.name.rindex("_depth.")]
        colors = sorted(p for p in folder.glob(f"{prefix}_color.*") if p.suffix.lower() in IMAGE_EXTENSIONS)
        if not colors:
            raise IngestError(f"{depth}: no matching {prefix}_color.<ext> image")
        frames.append((prefix, colors[0], depth))
    return frames


def read_rgbd(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(RGBDOptions, src)
    root = ctx.resolve(src.path)
    frames = find_frames(root)
    if not frames:
        raise IngestError(f"{root}: no RGB-D frames (expected <P>_color.<ext> + <P>_depth.<ext> pairs)")
    names = []
    for prefix, color_path, depth_path in frames:
        fmt = opts.formats.get(prefix) or {".pgm": "nyu", ".png": "sun"}.get(depth_path.suffix.lower())
        if fmt is None:
            raise IngestError(f"{depth_path}: cannot tell the depth encoding from the extension; set option "
                              f"formats: {{{prefix}: nyu|sun}}")
        rgb = load_rgb(color_path, exif_transpose=False)
        depth = _decode_file(depth_path, fmt)
        if depth.shape != (rgb.height, rgb.width):
            raise IngestError(f"{depth_path}: depth is {depth.shape[1]}x{depth.shape[0]}, colour "
                              f"{color_path.name} is {rgb.width}x{rgb.height}")
        cam = Camera(0, rgb.width, rgb.height, opts.fx, opts.fy, opts.cx, opts.cy, np.eye(3), np.zeros(3),
                     image_rel(0), source="gt")
        s = fit_scale(rgb.width, rgb.height, ctx.max_image_size)
        if s != 1.0:
            cam = cam.scaled(s)
            rgb, depth = resize_to(rgb, cam.width, cam.height), resize_nearest(depth, cam.width, cam.height)
        name = scene_name(src.name, prefix.lower())
        scene_dir = new_scene_dir(scenes_root, name)
        save_png(scene_dir / image_rel(0), rgb, ctx.png_compress_level)
        save_depth(scene_dir, 0, depth)
        write_cameras(scene_dir / "cameras.parquet", [cam])
        valid = np.isfinite(depth)
        write_scene_info(scene_dir, SceneInfo(
            name=name, kind="rgbd", up="-y",
            provenance=opts.provenance or PROVENANCE,
            license=license_note(root), has_gt_cameras=True,
            extra={"source_path": src.path, "run_sfm": False, "depth_format": fmt,
                   "files": [color_path.name, depth_path.name], "intrinsics": "nominal Kinect (fx=fy=525 at 640x480)",
                   "valid_depth_fraction": float(valid.mean()),
                   "depth_range_m": [float(np.nanmin(depth)), float(np.nanmax(depth))] if valid.any() else None}))
        names.append(name)
    return names
