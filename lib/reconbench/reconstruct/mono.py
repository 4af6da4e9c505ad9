"""The monocular fallback of a capture: per-image depth from the best trained mono_depth run, for a single
image or photos SfM could not pose (fewer than `reconstruct.min_views` registered views).

The depth is what the model predicts: metres as learned on its training domain (synthetic rooms and
tabletops, real tabletop frames), at the family's input size; on other domains its scale, and often its
shape, are not reliable, and the manifest says so next to the run's validation score.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np



def training_domain(mono_cfg) -> str:
    """What the family's depth runs train on, in words (mono_depth.dataset's training split)."""
    d = mono_cfg.data
    parts = ["synthetic rooms", f"{d.tabletop_kind} scenes", *(f"{k} scenes" for k in d.train_kinds)]
    real = f" and the real RGB-D frames of {', '.join(d.real_train_sources)}" if d.real_train_sources else ""
    return ", ".join(parts) + real


def best_depth_run(mono_cfg, models_root: Path) -> tuple[str | None, dict]:
    """(name, info) of the trained depth run (task "rgb") with the lowest final validation AbsRel after median
    scaling (train.json `val_history`, written by train@mono_depth); (None, {"reason"}) when none is trained."""
    from reconbench.reconstruct.run import final_val_scores

    scores = final_val_scores(models_root, [n for n, r in mono_cfg.models.items() if r.learned and r.task == "rgb"],
                              "abs_rel_median_scaled", need=("model.pt",))
    if not scores:
        return None, {"reason": f"no trained mono_depth depth run with a validation score under {models_root}"}
    best = min(scores, key=scores.get)
    return best, {"val_abs_rel_median_scaled": scores[best], "candidates": scores,
                  "trained_on": training_domain(mono_cfg)}


def resize_rgb(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (height, width, 3) uint8, area-averaged (the whole frame, aspect not kept)."""
    from PIL import Image

    return np.asarray(Image.fromarray(img).resize((width, height), Image.Resampling.BOX))


def depth_preview(depth: np.ndarray, long_side: int, aspect_hw: tuple[int, int]) -> np.ndarray:
    """(h, w) depth -> (H, W, 3) uint8 turbo colour map (near = red), resized to the photo's aspect with
    `long_side` px on its long side; non-finite depth is black."""
    from matplotlib import colormaps
    from PIL import Image

    H, W = aspect_hw
    s = long_side / max(H, W)
    size = (max(1, round(W * s)), max(1, round(H * s)))
    ok = np.isfinite(depth)
    lo, hi = (np.percentile(depth[ok], [2, 98]) if ok.any() else (0.0, 1.0))
    t = np.clip((np.where(ok, depth, hi) - lo) / max(hi - lo, 1e-9), 0, 1)
    rgb = (colormaps["turbo"](1.0 - t)[..., :3] * 255).astype(np.uint8)
    rgb[~ok] = 0
    return np.asarray(Image.fromarray(rgb).resize(size, Image.Resampling.BILINEAR))


def monocular_depth(scene, out, mono_cfg, models_root: Path, preview_long_side: int) -> None:
    """Write `mono_depth/<view>.npz` (key `depth`, (h, w) float32 metres as trained) and a colour preview
    `mono_depth/<view>.png` for every image of `scene`, with the run, its score and its domain in the
    manifest; say what is missing and why when no run is trained."""
    import torch
    from PIL import Image

    from reconbench.families.base import model_for_eval
    from reconbench.families.mono_depth.predict import predict

    if mono_cfg is None:
        out.miss("monocular depth", "no mono_depth config given (the mono_depth family is not in params `families`)")
        return
    name, info = best_depth_run(mono_cfg, models_root)
    if name is None:
        out.miss("monocular depth", info["reason"])
        return
    h, w = mono_cfg.data.height, mono_cfg.data.width
    model = model_for_eval(mono_cfg.models[name], Path(models_root) / name)
    views = range(len(scene.image_paths()))
    images = [scene.load_image(v) for v in views]
    with torch.inference_mode():
        depth = predict(model, np.stack([resize_rgb(im, w, h) for im in images]))
    for v, im, d in zip(views, images, depth):
        np.savez_compressed(out.path(f"mono_depth/{v:04d}.npz"), depth=d.astype(np.float32))
        Image.fromarray(depth_preview(d, preview_long_side, im.shape[:2])).save(out.path(f"mono_depth/{v:04d}.png"))
    note = (f"the whole image resized to {w}x{h} (the family's input size); metres as learned on "
            f"{info['trained_on']}: elsewhere scale and shape are not reliable")
    out.add("mono_depth/", f"monocular depth per image from {name} (validation AbsRel after median scaling "
            f"{info['val_abs_rel_median_scaled']:.3f}); {note}", f"NPZ (key depth, {h}x{w} float32) + PNG preview",
            "metres (as trained; not metric on other domains)", images=len(images))
    out.info["monocular_depth"] = {"run": name, **info, "input_size": [w, h]}
    print(f"reconstruct {scene.name}: monocular depth of {len(images)} image(s) from {name}", flush=True)
