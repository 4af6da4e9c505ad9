"""`images` source: a plain folder of photos, unposed (no cameras.parquet; the poses stage runs SfM).

EXIF orientation is applied, large images are downscaled to `max_image_size` on the long side,
and the EXIF focal length (35 mm equivalent where present) is kept in scene.json `extra` as a
prior for SfM.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from PIL import Image
from tqdm import tqdm

from reconbench.ingest.common import (IngestError, fit_scale, image_rel, license_note, list_images, load_rgb, log,
                                      new_scene_dir, parse_options, resize_to, save_png)
from reconbench.scene import SceneInfo, write_scene_info

MIN_IMAGES = 3
_EXIF_IFD = 0x8769
_FOCAL_LENGTH = 0x920A
_FOCAL_35MM = 0xA405


@dataclass
class ImagesOptions:
    skip_bad: bool = False      # skip unreadable images (each logged with its reason) instead of failing
    provenance: str = ""        # free text for scene.json (where the photos come from)


def exif_focal(path: Path) -> dict:
    """EXIF focal lengths of an image file: {"focal_mm": float?, "focal_35mm": float?} (keys only if present)."""
    out: dict = {}
    try:
        with Image.open(path) as im:
            exif = im.getexif().get_ifd(_EXIF_IFD)
    except OSError:
        return out
    for key, tag in (("focal_mm", _FOCAL_LENGTH), ("focal_35mm", _FOCAL_35MM)):
        value = exif.get(tag)
        try:
            value = float(value)
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if value > 0:
            out[key] = value
    return out


def focal_px_from_35mm(focal_35mm: float, width: int, height: int) -> float:
    """Focal length in pixels from a 35 mm-equivalent focal: the long side maps to the 36 mm film width.

    >>> focal_px_from_35mm(36.0, 1000, 750)
    1000.0
    """
    return focal_35mm / 36.0 * max(width, height)


def read_images(src, scenes_root: Path, ctx) -> list[str]:
    opts = parse_options(ImagesOptions, src)
    folder = ctx.resolve(src.path)
    if not folder.is_dir():
        raise IngestError(f"source {src.name!r}: {folder} is not a folder of images")
    files = list_images(folder)
    if len(files) < MIN_IMAGES:
        raise IngestError(f"{folder}: found {len(files)} image(s), need at least {MIN_IMAGES} for an `images` source")
    scene_dir = new_scene_dir(scenes_root, src.name)
    records, skipped = [], []
    for path in tqdm(files, desc=f"ingest {src.name}", unit="img", leave=False):
        try:
            img = load_rgb(path)
        except IngestError as e:
            if not opts.skip_bad:
                raise
            log.warning("source %r: skipping %s: %s", src.name, path.name, e.__cause__ or e)
            skipped.append({"file": path.name, "reason": str(e.__cause__ or e)})
            continue
        s = fit_scale(img.width, img.height, ctx.max_image_size)
        w, h = int(round(img.width * s)), int(round(img.height * s))
        i = len(records)
        save_png(scene_dir / image_rel(i), resize_to(img, w, h), ctx.png_compress_level)
        rec = {"image": image_rel(i), "file": path.name, "original_size": [img.width, img.height],
               "size": [w, h], **exif_focal(path)}
        if "focal_35mm" in rec:
            rec["focal_px_prior"] = focal_px_from_35mm(rec["focal_35mm"], w, h)
        records.append(rec)
    if len(records) < MIN_IMAGES:
        raise IngestError(f"{folder}: only {len(records)} readable image(s) after skipping {len(skipped)}; "
                          f"need at least {MIN_IMAGES}")
    write_scene_info(scene_dir, SceneInfo(
        name=src.name, kind="images", up="unknown",
        provenance=opts.provenance or f"photo folder {src.path}",
        license=license_note(folder), has_gt_cameras=False,
        extra={"source_path": src.path, "views": records, "skipped": skipped, "run_sfm": True}))
    return [src.name]
