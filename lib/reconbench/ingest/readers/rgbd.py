"""`rgbd` source: single RGB-D frames, one scene per frame (e.g. ../shared/data/rgbd_real).

A frame is a pair `<P>_color.<ext>` + `<P>_depth.<ext>`. Depth encodings (`DEPTH_FORMATS`):

- `tum` (TUM RGB-D benchmark, uint16 PNG): metres = value / 5000; 0 = invalid.
- `nyu` (NYU Depth v2 raw Kinect, a .pgm that is little-endian despite its header):
  metres = 351.3 / (1092.5 - raw); raw 2047 = invalid.
- `sun` (SUN RGB-D .png uint16): rotate the 16 bits right by 3, then metres = value / 1000; 0 = invalid.
- `mm` (uint16 millimetres: ScanNet, Redwood, 7-Scenes, RealSense/Azure Kinect exports): metres = value / 1000.
- `float` (float32 metres: .npy, 32-bit float TIFF, .pfm): taken as is; 0, negative or non-finite = invalid.

The format of a frame is, in this order: option `formats: {<P>: fmt}`, option `depth_format` (all
frames), else detected from the dataset's conventions (`detect_depth_format`): a `.pgm` is NYU raw,
`.npy`/float TIFF/`.pfm` float metres; a uint16 PNG is TUM when its name or folder says so (`tum`,
`freiburg`, TUM's `depth.txt`/`rgb.txt`/`associations.txt` beside it), SUN when its name says so
(`sun`) or every valid value has the SUN rotation's three zero low bits, else millimetres.
Every decoded frame is sanity-checked (`check_depth`: share of valid pixels, median inside the
format's plausible range) and a warning names the file and the option to set.
No intrinsics ship; the standard Kinect values fx = fy = 525, cx = 319.5, cy = 239.5 are used,
with an identity pose (each frame is its own world).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

from reconbench.ingest.common import (IMAGE_EXTENSIONS, IngestError, fit_scale, image_rel, license_note, load_rgb,
                                      log, new_scene_dir, parse_options, resize_nearest, resize_to, save_depth,
                                      save_png, scene_name)
from reconbench.scene import Camera, SceneInfo, write_cameras, write_scene_info

PROVENANCE = "NYU Depth v2 (Silberman et al. 2012) and SUN RGB-D (Song et al. 2015) frames, via Open3D test data"
NYU_INVALID = 2047
DEPTH_FORMATS = ("tum", "nyu", "sun", "mm", "float")
# Plausible median depth in metres per format (the sensors' working ranges, indoor and outdoor); a
# median outside it almost always means a wrong encoding (SUN's rule on a TUM frame reads ~8x too far).
PLAUSIBLE_MEDIAN_M = {"tum": (0.3, 8.0), "nyu": (0.3, 10.0), "sun": (0.3, 10.0), "mm": (0.1, 20.0),
                      "float": (0.05, 200.0)}
MIN_VALID_SHARE = 0.2
FLOAT_EXTENSIONS = (".npy", ".pfm", ".tif", ".tiff")
TUM_MARKERS = ("depth.txt", "rgb.txt", "associations.txt", "groundtruth.txt")


@dataclass
class RGBDOptions:
    formats: dict[str, str] = field(default_factory=dict)   # frame prefix -> one of DEPTH_FORMATS
    depth_format: str = ""                                   # one format for every frame ("" = detect)
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    provenance: str = ""

    def __post_init__(self) -> None:
        for key, fmt in [("depth_format", self.depth_format)] + [(f"formats.{p}", f) for p, f in self.formats.items()]:
            if fmt and str(fmt).lower() not in DEPTH_FORMATS:
                raise IngestError(f"rgbd option {key}: unknown depth format {fmt!r}; use one of {list(DEPTH_FORMATS)}")
        self.formats = {p: str(f).lower() for p, f in self.formats.items()}
        self.depth_format = self.depth_format.lower()


def decode_tum_depth(raw: np.ndarray) -> np.ndarray:
    """TUM RGB-D depth PNG values (H, W) uint16 -> (H, W) float32 metres (value / 5000), NaN invalid (0).

    >>> decode_tum_depth(np.array([[12000, 0]], dtype=np.uint16)).tolist()
    [[2.4000000953674316, nan]]
    """
    return _scaled(raw, 5000.0)


def decode_mm_depth(raw: np.ndarray) -> np.ndarray:
    """uint16 millimetres (H, W) -> (H, W) float32 metres, NaN invalid (0).

    >>> decode_mm_depth(np.array([[2400, 0]], dtype=np.uint16)).tolist()
    [[2.4000000953674316, nan]]
    """
    return _scaled(raw, 1000.0)


def _scaled(raw: np.ndarray, units_per_m: float) -> np.ndarray:
    raw = np.asarray(raw)
    depth = raw.astype(np.float32) / np.float32(units_per_m)
    depth[raw == 0] = np.nan
    return depth


def decode_float_depth(raw: np.ndarray) -> np.ndarray:
    """Float metres (H, W) -> (H, W) float32, NaN where not finite or <= 0 (sensors write 0 for no return).

    >>> decode_float_depth(np.array([[2.5, 0.0, -1.0]])).tolist()
    [[2.5, nan, nan]]
    """
    depth = np.asarray(raw, dtype=np.float32).copy()
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth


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


def read_pfm(path: Path) -> np.ndarray:
    """(H, W) float32 from a greyscale PFM (`Pf`; the scale's sign gives the byte order, rows bottom-up)."""
    data = path.read_bytes()
    parts = data.split(maxsplit=4)
    if len(parts) < 5 or parts[0] != b"Pf":
        raise IngestError(f"{path}: not a greyscale PFM (expected magic 'Pf'); convert it or use .npy")
    w, h, scale = int(parts[1]), int(parts[2]), float(parts[3])
    header_len = len(data) - len(parts[4])
    pixels = data[header_len:]
    if len(pixels) < w * h * 4:
        raise IngestError(f"{path}: truncated, {len(pixels)} bytes of pixel data for {w}x{h} float")
    arr = np.frombuffer(pixels, dtype="<f4" if scale < 0 else ">f4", count=w * h).reshape(h, w)
    return arr[::-1].astype(np.float32)


def read_raw_depth(path: Path) -> np.ndarray:
    """The stored depth samples of a file, undecoded: (H, W) uint16 for .pgm/.png, float for float files."""
    suffix = path.suffix.lower()
    if suffix == ".pgm":
        return read_pgm_little_endian(path)
    if suffix == ".npy":
        try:
            arr = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise IngestError(f"{path}: cannot read depth array ({e})") from e
    elif suffix == ".pfm":
        arr = read_pfm(path)
    else:
        try:
            with Image.open(path) as im:
                arr = np.asarray(im)
        except OSError as e:
            raise IngestError(f"{path}: cannot read depth image ({e})") from e
    arr = np.squeeze(arr)
    if arr.ndim != 2:
        raise IngestError(f"{path}: depth must be one channel, got shape {arr.shape}; save a single-channel "
                          f"16-bit PNG or a float32 (H, W) array")
    if arr.dtype == bool or (np.issubdtype(arr.dtype, np.integer) and arr.dtype.itemsize == 1):
        raise IngestError(f"{path}: 8-bit depth (at most 256 levels: a visualisation, not a measurement); save "
                          f"the sensor's 16-bit PNG (millimetres, TUM or SUN) or float32 metres (.npy, .tif, .pfm)")
    if np.issubdtype(arr.dtype, np.integer) and arr.size and (int(arr.min()) < 0 or int(arr.max()) > 0xFFFF):
        raise IngestError(f"{path}: integer depth outside 0-65535 (values {int(arr.min())}..{int(arr.max())}); "
                          f"save a 16-bit PNG or float32 metres")
    if np.issubdtype(arr.dtype, np.integer) and arr.dtype != np.uint16:
        arr = arr.astype(np.uint16)
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise IngestError(f"{path}: depth samples of type {arr.dtype} are neither 16-bit integers nor floats")
    return arr


def detect_depth_format(path: Path, raw: np.ndarray) -> tuple[str, str]:
    """(format, why) of a depth file from the dataset's conventions and the stored values.

    `raw`: (H, W) samples as stored (`read_raw_depth`). Float samples are metres; a .pgm is NYU raw
    Kinect; a 16-bit PNG is TUM (name or folder says TUM/freiburg, or TUM's index files lie beside
    it), SUN (name says SUN, or all valid samples are multiples of 8: SUN stores d rotated left by 3
    bits, so depths below 8.19 m leave the low 3 bits zero; chance 8^-n for other data), else mm.
    """
    if np.issubdtype(raw.dtype, np.floating):
        return "float", "floating-point samples"
    if path.suffix.lower() == ".pgm":
        return "nyu", ".pgm (NYU Depth v2 raw Kinect)"
    def words(name: str) -> set[str]:
        return {w for w in re.split(r"[^a-z0-9]+", name.lower()) if w}

    for where, ws in (("file", words(path.stem)), ("folder", words(path.parent.name))):
        if "tum" in ws or any("freiburg" in w for w in ws):
            return "tum", f"TUM in the {where} name"
        if ws & {"sun", "sunrgbd"}:
            return "sun", f"SUN in the {where} name"
    for d in (path.parent, path.parent.parent):
        marker = next((m for m in TUM_MARKERS if (d / m).is_file()), None)
        if marker:
            return "tum", f"TUM's {marker} in {d}"
    valid = raw[raw != 0]
    if valid.size >= 100 and not np.any(valid & 7):
        return "sun", "every sample has SUN's rotated zero low bits"
    return "mm", "16-bit samples without a TUM or SUN convention (millimetres)"


def decode_depth(raw: np.ndarray, fmt: str) -> np.ndarray:
    """Stored samples (H, W) -> float32 metres (H, W), NaN invalid, by format `fmt` of DEPTH_FORMATS."""
    if fmt == "float":
        return decode_float_depth(raw)
    if np.issubdtype(raw.dtype, np.floating):
        raise IngestError(f"depth format {fmt!r} needs integer samples, the file holds floats; use 'float'")
    return {"tum": decode_tum_depth, "nyu": decode_nyu_depth, "sun": decode_sun_depth,
            "mm": decode_mm_depth}[fmt](raw)


def check_depth(depth: np.ndarray, fmt: str) -> str | None:
    """None if the decoded frame looks right for `fmt`, else what is wrong (valid share, median range)."""
    valid = np.isfinite(depth)
    share = float(valid.mean()) if depth.size else 0.0
    if share < MIN_VALID_SHARE:
        return f"only {share:.0%} of pixels have a valid depth (expected at least {MIN_VALID_SHARE:.0%})"
    med = float(np.median(depth[valid]))
    lo, hi = PLAUSIBLE_MEDIAN_M[fmt]
    if not lo <= med <= hi:
        return f"median depth {med:.3g} m is outside {lo:g}-{hi:g} m, plausible for '{fmt}'"
    return None


def plausible_formats(raw: np.ndarray) -> list[str]:
    """The formats under which `raw` decodes to a frame that passes `check_depth` (for the warning)."""
    out = []
    for fmt in DEPTH_FORMATS:
        try:
            if check_depth(decode_depth(raw, fmt), fmt) is None:
                out.append(fmt)
        except (IngestError, ValueError):
            continue
    return out


def _image_files(folder: Path) -> dict[str, Path]:
    return {p.stem: p for p in sorted(folder.iterdir()) if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS}


def frame_layout(folder: Path) -> str:
    """Which RGB-D layout `folder` holds: "pairs" (`<P>_color.*` + `<P>_depth.*`), "subfolders" (`rgb/NAME`
    + `depth/NAME`, as TUM-style exports and mOSD), "nyu" (`rgb_N.*` + `sync_depth_N.png`, NYU Depth v2 as
    BTS and Metric3D ship it), or "" for none."""
    if not folder.is_dir():
        return ""
    if any(folder.glob("*_depth.*")):
        return "pairs"
    if (folder / "rgb").is_dir() and (folder / "depth").is_dir():
        return "subfolders"
    if any(folder.glob("sync_depth_*")) and any(folder.glob("rgb_*")):
        return "nyu"
    return ""


def _natural(name: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def find_frames(folder: Path) -> list[tuple[str, Path, Path]]:
    """[(prefix, color path, depth path)] of every frame of the folder's layout (`frame_layout`), in
    natural name order; a depth map without its colour image is an error naming both."""
    layout = frame_layout(folder)
    if layout == "subfolders":
        colors, frames = _image_files(folder / "rgb"), []
        for stem, depth in sorted(_image_files(folder / "depth").items(), key=lambda kv: _natural(kv[0])):
            if stem not in colors:
                raise IngestError(f"{depth}: no matching {folder / 'rgb'}/{stem}.<ext> colour image")
            frames.append((stem, colors[stem], depth))
        return frames
    if layout == "nyu":
        colors, frames = _image_files(folder), []
        for depth in sorted(folder.glob("sync_depth_*.png"), key=lambda p: _natural(p.name)):
            num = depth.stem[len("sync_depth_"):]
            color = colors.get(f"rgb_{num}")
            if color is None:
                raise IngestError(f"{depth}: no matching rgb_{num}.<ext> colour image")
            frames.append((num, color, depth))
        return frames
    frames = []
    for depth in sorted(folder.glob("*_depth.*")):
        prefix = depth.name[: depth.name.rindex("_depth.")]
        colors = sorted(p for p in folder.glob(f"{prefix}_color.*") if p.suffix.lower() in IMAGE_EXTENSIONS)
        if not colors:
            raise IngestError(f"{depth}: no matching {prefix}_color.<ext> image")
        frames.append((prefix, colors[0], depth))
    return frames


def frame_format(prefix: str, depth_path: Path, raw: np.ndarray, opts: RGBDOptions) -> tuple[str, str]:
    """(format, why) of one frame: option formats[prefix], then option depth_format, then detection."""
    if prefix in opts.formats:
        return opts.formats[prefix], f"option formats.{prefix}"
    if opts.depth_format:
        return opts.depth_format, "option depth_format"
    return detect_depth_format(depth_path, raw)


def decode_frame(src_name: str, prefix: str, depth_path: Path, opts: RGBDOptions) -> tuple[np.ndarray, str, str]:
    """(depth (H, W) float32 metres, format, why) of one frame, with the sanity check's warning logged."""
    raw = read_raw_depth(depth_path)
    fmt, why = frame_format(prefix, depth_path, raw, opts)
    try:
        depth = decode_depth(raw, fmt)
    except IngestError as e:
        raise IngestError(f"{depth_path}: {e}; set option formats: {{{prefix}: <format>}} of source "
                          f"{src_name!r}") from e
    problem = check_depth(depth, fmt)
    if problem:
        alt = [f for f in plausible_formats(raw) if f != fmt]
        hint = f"it looks like {' or '.join(repr(a) for a in alt)}" if alt else "no format decodes it plausibly"
        forced = why.startswith("option")
        if not np.isfinite(depth).any() or not forced:
            # detected formats must decode plausibly; a frame without one valid depth is never usable
            raise IngestError(f"{depth_path}: decoded as {fmt!r} ({why}): {problem}; {hint}; "
                              + (f"set option formats: {{{prefix}: {alt[0]}}} of source {src_name!r} if that is "
                                 f"its encoding" if alt else "check the depth file (wrong units, or not depth?)"))
        log.warning("rgbd source %r: %s decoded as %r (%s): %s; %s; if wrong, set option formats: {%s: %s} "
                    "(one of %s)", src_name, depth_path, fmt, why, problem, hint, prefix,
                    alt[0] if alt else "<format>", "|".join(DEPTH_FORMATS))
    return depth, fmt, why


def shipped_intrinsics(folder: Path) -> tuple[tuple[float, float, float, float], str] | None:
    """((fx, fy, cx, cy), where) from an annotations file beside the frames (Metric3D / BTS-style
    `*annotations*.json` with `files[].cam_in`, one camera for all frames), else None."""
    import json

    for p in sorted(folder.glob("*annotations*.json")):
        try:
            cams = {tuple(float(v) for v in f["cam_in"]) for f in json.loads(p.read_text())["files"]}
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if len(cams) == 1:
            cam = next(iter(cams))
            if len(cam) == 4 and all(np.isfinite(cam)) and cam[0] > 0 and cam[1] > 0:
                return cam, p.name
    return None


def read_rgbd(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(RGBDOptions, src)
    root = ctx.resolve(src.path)
    frames = find_frames(root)
    if not frames:
        raise IngestError(f"{root}: no RGB-D frames (expected <P>_color.<ext> + <P>_depth.<ext> pairs, rgb/ + "
                          f"depth/ subfolders, or NYU's rgb_N + sync_depth_N)")
    intr, intr_from = (opts.fx, opts.fy, opts.cx, opts.cy), "nominal Kinect (fx=fy=525 at 640x480)"
    shipped = shipped_intrinsics(root)
    explicit = any(k in (src.options or {}) for k in ("fx", "fy", "cx", "cy"))
    if shipped and not explicit:
        intr, intr_from = shipped[0], f"{shipped[1]} (cam_in)"
    elif explicit:
        intr_from = "source options fx/fy/cx/cy"
    unknown = sorted(set(opts.formats) - {p for p, _, _ in frames})
    if unknown:
        raise IngestError(f"rgbd source {src.name!r}: option formats names frame(s) {unknown} not in {root}; "
                          f"frames are {[p for p, _, _ in frames]}")
    names = []
    for prefix, color_path, depth_path in frames:
        rgb = load_rgb(color_path, exif_transpose=False)
        depth, fmt, why = decode_frame(src.name, prefix, depth_path, opts)
        if depth.shape != (rgb.height, rgb.width):
            raise IngestError(f"{depth_path}: depth is {depth.shape[1]}x{depth.shape[0]}, colour "
                              f"{color_path.name} is {rgb.width}x{rgb.height}")
        cam = Camera(0, rgb.width, rgb.height, *intr, np.eye(3), np.zeros(3), image_rel(0), source="gt")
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
            extra={"source_path": src.path, "source": src.name, "run_sfm": False, "depth_format": fmt,
                   "depth_format_from": why, "files": [color_path.name, depth_path.name], "intrinsics": intr_from,
                   "valid_depth_fraction": float(valid.mean()),
                   "depth_median_m": float(np.median(depth[valid])) if valid.any() else None,
                   "depth_range_m": [float(np.nanmin(depth)), float(np.nanmax(depth))] if valid.any() else None}))
        names.append(name)
    return names
