"""`video` source: a clip (.mp4 .mov .m4v .avi .mkv .webm), or a folder of clips with or without photos,
becomes one unposed photo scene (scene.json kind `images`, so the poses stage runs SfM as for photos).

Each clip is decoded twice with imageio-ffmpeg: a first pass scores every frame by the variance of the
Laplacian of its grey image, block-averaged to at most SHARPNESS_SIDE pixels on the long side (motion blur
and defocus lower it); the clip is then split into `frames` equal bins of consecutive frames (capped by
the frame count) and the sharpest frame of each bin is kept, so the views are sharp and spread over the
whole clip. A second pass writes the kept frames as `images/NNNN.png`, downscaled to `max_image_size` on
the long side like photos. Each view's record in scene.json extra["views"] names its clip, frame index,
timestamp (index / fps) and sharpness. Photos beside the clips are ingested as an `images` source would
(EXIF orientation, EXIF focal prior); views follow the file names, a clip's frames in time order.

The reader writes only into the temporary scenes folder that `run_ingest` swaps into place, so an
unreadable clip or a crash mid-decode leaves the previous data/scenes unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np
from scipy import ndimage
from tqdm import tqdm

from reconbench.ingest.common import (IMAGE_EXTENSIONS, IngestError, fit_scale, image_rel, license_note, list_images,
                                      load_rgb, new_scene_dir, parse_options, resize_to, save_png)
from reconbench.ingest.readers.images import MIN_IMAGES, exif_focal, focal_px_from_35mm
from reconbench.scene import SceneInfo, write_scene_info

VIDEO_EXTENSIONS = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm")
DEFAULT_FRAMES = 24     # frames kept per clip unless ingest.video_frames or the source's `frames` says otherwise
MAX_FRAMES = 2000       # an SfM of more views than this from one clip is hours of matching for little gain
MIN_CLIP_FRAMES = 3     # fewer decodable frames cannot give spread views
SHARPNESS_SIDE = 256    # px, long side of the grey image the sharpness is measured on
_REENCODE = "re-encode it (ffmpeg -i {name} -c:v libx264 -pix_fmt yuv420p fixed.mp4) or remove it"


@dataclass
class VideoOptions:
    frames: int = DEFAULT_FRAMES  # frames kept per clip (one per equal time bin), capped by the clip's frame count
    provenance: str = ""          # free text for scene.json (where the clips come from)

    def __post_init__(self) -> None:
        if not MIN_CLIP_FRAMES <= self.frames <= MAX_FRAMES:
            raise ValueError(f"frames must be {MIN_CLIP_FRAMES}-{MAX_FRAMES} (kept per clip), got {self.frames}")


def list_clips(folder: Path) -> list[Path]:
    """Video files directly in `folder`, sorted by name (hidden files ignored)."""
    return sorted(p for p in Path(folder).iterdir()
                  if p.is_file() and p.suffix.lower() in VIDEO_EXTENSIONS and not p.name.startswith("."))


def sharpness(grey: np.ndarray) -> float:
    """Variance of the Laplacian of `grey` ((H, W) uint8 or float) after block-averaging it to at most
    SHARPNESS_SIDE pixels on the long side: high for crisp texture, low for blurred frames.

    The downscale makes the score independent of the clip's resolution and of sensor noise, which a
    full-resolution Laplacian would mostly measure.
    """
    g = np.asarray(grey, dtype=np.float32)
    f = max(1, -(-max(g.shape) // SHARPNESS_SIDE))   # ceil: the block size
    h, w = (g.shape[0] // f) * f, (g.shape[1] // f) * f
    if f > 1:
        g = g[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3))
    return float(ndimage.laplace(g).var())


def best_per_bin(scores: np.ndarray, n_bins: int) -> list[int]:
    """Frame index of the highest score in each of `n_bins` equal bins of consecutive frames.

    scores: (F,) sharpness per frame; n_bins is capped at F. Bin b holds frames [b*F//n, (b+1)*F//n),
    never empty; ties go to the earliest frame.

    >>> best_per_bin(np.array([1., 5., 2., 2., 9., 0.]), 3)
    [1, 2, 4]
    """
    n_frames = len(scores)
    n = min(n_bins, n_frames)
    edges = (np.arange(n + 1) * n_frames) // n
    return [int(lo + np.argmax(scores[lo:hi])) for lo, hi in zip(edges[:-1], edges[1:])]


def _frames(path: Path, pix_fmt: str) -> tuple[dict, Iterator[bytes]]:
    """(meta, frame generator) of imageio-ffmpeg's reader; IngestError naming `path` when the file has no
    readable video stream."""
    import imageio_ffmpeg

    bits = {"gray": 8, "rgb24": 24}[pix_fmt]  # imageio-ffmpeg assumes 24 unless told
    gen = imageio_ffmpeg.read_frames(str(path), pix_fmt=pix_fmt, bits_per_pixel=bits)
    try:
        meta = next(gen)
    except (OSError, RuntimeError, ValueError, IndexError, KeyError, StopIteration) as e:
        gen.close()
        raise IngestError(f"{path}: cannot decode video ({_ffmpeg_reason(e)}); the file is corrupt, truncated or not "
                          f"a video: copy it again from the camera, {_REENCODE.format(name=path.name)}") from None
    return meta, gen


def _ffmpeg_reason(e: BaseException) -> str:
    """The telling line of an imageio-ffmpeg error (its ffmpeg stderr dump ends with the cause)."""
    lines = [ln.strip() for ln in str(e).splitlines() if ln.strip() and not ln.startswith("===")]
    words = ("invalid", "error", "not found", "moov", "could not")
    causes = [ln for ln in lines if any(w in ln.lower() for w in words)]
    return (causes[-1] if causes else lines[0] if lines else type(e).__name__)[:200]


def _decode(path: Path, pix_fmt: str, channels: int, desc: str, stop: int | None = None
            ) -> Iterator[tuple[int, np.ndarray, dict]]:
    """(frame index, (H, W) or (H, W, 3) uint8 frame, meta) for each frame of clip `path` up to `stop`
    (exclusive), with a progress bar. A clip that fails mid-stream raises IngestError naming the frame."""
    meta, gen = _frames(path, pix_fmt)
    w, h = meta["size"]
    shape = (h, w) if channels == 1 else (h, w, channels)
    total = int(round(meta.get("fps", 0) * meta.get("duration", 0))) or None
    if stop is not None:
        total = stop
    k = -1
    try:
        with tqdm(total=total, desc=desc, unit="frame", leave=False) as bar:
            for k, raw in enumerate(gen):
                yield k, np.frombuffer(raw, np.uint8).reshape(shape), meta
                bar.update(1)
                if stop is not None and k + 1 >= stop:
                    break
    except RuntimeError as e:
        raise IngestError(f"{path}: video is damaged after frame {k + 1} ({_ffmpeg_reason(e)}); "
                          + _REENCODE.format(name=path.name)) from None
    finally:
        gen.close()


def score_clip(path: Path) -> tuple[np.ndarray, dict]:
    """(scores (F,) float64: `sharpness` of every decodable frame, meta: imageio-ffmpeg's fps, duration,
    size). IngestError naming the file when it has fewer than MIN_CLIP_FRAMES frames."""
    scores, meta = [], {}
    for _, grey, meta in _decode(path, "gray", 1, f"score {path.name}"):
        scores.append(sharpness(grey))
    if len(scores) < MIN_CLIP_FRAMES:
        raise IngestError(f"{path}: only {len(scores)} decodable frame(s), need at least {MIN_CLIP_FRAMES}; "
                          f"record a longer clip, or {_REENCODE.format(name=path.name)}")
    return np.asarray(scores), meta


def read_video(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(VideoOptions, src)
    path = ctx.resolve(src.path)
    if path.is_file():
        if path.suffix.lower() not in VIDEO_EXTENSIONS:
            raise IngestError(f"{path}: {path.suffix or 'no suffix'} is not a supported video container "
                              f"({', '.join(VIDEO_EXTENSIONS)}); convert it (ffmpeg -i {path.name} clip.mp4)")
        clips, photos, folder = [path], [], path.parent
    elif path.is_dir():
        clips, photos, folder = list_clips(path), list_images(path), path
        if not clips:
            raise IngestError(f"{path}: no video clips ({', '.join(VIDEO_EXTENSIONS)}) in the folder; use kind "
                              f"`images` for a folder of photos")
    else:
        raise IngestError(f"source {src.name!r}: {path} is neither a video file nor a folder of clips")
    scene_dir = new_scene_dir(scenes_root, src.name)
    records: list[dict] = []
    clip_info: list[dict] = []
    for item in sorted(clips + photos, key=lambda p: p.name):
        if item.suffix.lower() in IMAGE_EXTENSIONS:
            records.append(_write_photo(item, scene_dir, len(records), ctx))
            continue
        scores, meta = score_clip(item)
        keep = best_per_bin(scores, opts.frames)
        fps = float(meta.get("fps") or 0.0)
        chosen = iter(keep)
        want = next(chosen)
        for k, rgb, _ in _decode(item, "rgb24", 3, f"frames {item.name}", stop=keep[-1] + 1):
            if k != want:
                continue
            records.append(_write_frame(rgb, scene_dir, len(records), ctx) | {
                "file": item.name, "frame": k, "time_s": round(k / fps, 4) if fps > 0 else None,
                "sharpness": round(float(scores[k]), 3)})
            want = next(chosen, -1)
        if want != -1:  # the second decode ended early: the file changed or ffmpeg disagrees with itself
            raise IngestError(f"{item}: frame {want} decoded in the first pass but not in the second; "
                              + _REENCODE.format(name=item.name))
        clip_info.append({"file": item.name, "frames_decoded": int(len(scores)), "kept": len(keep), "fps": fps,
                          "duration_s": float(meta.get("duration") or 0.0), "size": list(meta["size"])})
    if len(records) < MIN_IMAGES:
        raise IngestError(f"{path}: {len(records)} view(s) in all, need at least {MIN_IMAGES}; add clips or photos")
    names = ", ".join(c["file"] for c in clip_info)
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="images", up="unknown",
        provenance=opts.provenance or f"video {names} ({opts.frames} sharpest frames per clip, one per equal time bin)"
        + (f" and {len(photos)} photo(s)" if photos else "") + f" from {src.path}",
        license=license_note(folder), has_gt_cameras=False,
        extra={"source_path": src.path, "views": records, "skipped": [], "run_sfm": True,
               "video": {"clips": clip_info, "frames_per_clip": opts.frames,
                         "selection": "max variance of the Laplacian per equal bin of consecutive frames"},
               "scale": "arbitrary: SfM of unposed photos fixes no metric scale (units are not metres)"}))
    return [src.name]


def _write_frame(rgb: np.ndarray, scene_dir: Path, i: int, ctx) -> dict:
    """Write frame `rgb` ((H, W, 3) uint8) as view i, downscaled to ctx.max_image_size; its size record."""
    from PIL import Image

    img = Image.fromarray(rgb, "RGB")
    s = fit_scale(img.width, img.height, ctx.max_image_size)
    w, h = int(round(img.width * s)), int(round(img.height * s))
    save_png(scene_dir / image_rel(i), resize_to(img, w, h), ctx.png_compress_level)
    return {"image": image_rel(i), "original_size": [img.width, img.height], "size": [w, h]}


def _write_photo(path: Path, scene_dir: Path, i: int, ctx) -> dict:
    """Write the photo at `path` as view i, as the `images` reader does; its record (with any EXIF focal)."""
    rec = _write_frame(np.asarray(load_rgb(path)), scene_dir, i, ctx) | {"file": path.name, **exif_focal(path)}
    if "focal_35mm" in rec:
        rec["focal_px_prior"] = focal_px_from_35mm(rec["focal_35mm"], *rec["size"])
    return rec
