"""Novel views of a posed capture from the splat family's own trained feed-forward model.

The run is the trained splatnet run with the highest final validation PSNR (train.json `val_history`, written by
train@splat). For each frame of the camera path (the same path as `novel_views/`, `gaussians.path_for`) the
model takes the `splat_context` input views nearest to the frame, ranked as the family ranks context views
(optical axis first, then centre distance: `splat.data.episode_views`), each resized to its S x S input,
predicts per-pixel Gaussians and renders the frame over the context's mean colour, as evaluate@splat renders
its target views.

Scale: the world is scaled so that the input cameras' median nearest-neighbour spacing equals the training
scenes' (the heads predict depth in tabletop units and the scale of a capture is not observable from its images;
evaluate@splat scales its real scenes the same way). The frames are images, so the scale does not show in them.

Held-out check, in the manifest: each input view (at most `splat_held_out`, spread) rendered from its nearest
`splat_context` *other* views at S x S, scored by PSNR and SSIM against the view itself, beside two references
at the same size: a flat image of the context's mean colour, and the fused-cloud Gaussians (`gaussians.ply`,
made from every view, this one included, so not held out).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from reconbench.atomic import write_json


class SplatModels(NamedTuple):
    """The splat family's config, trained runs and training views (their camera spacing sets the scale)."""

    cfg: Any = None
    models_root: Path = Path("data/models/splat")
    train_views: Path = Path("data/datasets/splat/train.npz")


NO_SPLAT = SplatModels()


def best_splat_run(splat_cfg, models_root: Path) -> tuple[str | None, dict]:
    """(name, info) of the trained splatnet run with the highest final validation PSNR; (None, {"reason"})."""
    from reconbench.reconstruct.run import final_val_scores

    names = [n for n, r in splat_cfg.models.items() if r.model == "splatnet"]
    scores = final_val_scores(models_root, names, "psnr", need=("model.pt",))
    if not scores:
        return None, {"reason": f"no trained splatnet run with a validation PSNR under {models_root}"}
    best = max(scores, key=scores.get)
    return best, {"val_psnr": scores[best], "candidates": scores,
                  "trained_on": "procedural tabletop scenes (splat.data), 2 to context_max views per step"}


def camera_spacing(centres: np.ndarray) -> float:
    """Median distance from each camera centre (V, 3), V >= 2, to its nearest other one."""
    c = np.asarray(centres, np.float64).reshape(-1, 3)
    d = np.linalg.norm(c[:, None] - c[None], axis=-1)
    d[d == 0] = np.inf
    return float(np.median(d.min(1)))


def training_spacing(train_views: Path) -> float:
    """Median over the training scenes of their camera spacing (dataset@splat's train.npz: viewmats, scene)."""
    with np.load(train_views) as z:
        vm, scene = z["viewmats"].astype(np.float64), z["scene"]
    centres = -np.einsum("nji,nj->ni", vm[:, :3, :3], vm[:, :3, 3])
    per_scene = [camera_spacing(centres[scene == s]) for s in np.unique(scene) if (scene == s).sum() >= 2]
    if not per_scene:
        raise ValueError(f"{train_views}: no training scene with two views")
    return float(np.median(per_scene))


def nearest_views(axis: np.ndarray, centre: np.ndarray, axes: np.ndarray, centres: np.ndarray, n: int,
                  exclude: int | None = None) -> np.ndarray:
    """Indices (n,) of the cameras (axes, centres (V, 3)) nearest to a pose: the highest cosine between optical
    axes first, ties (to 6 decimals) by centre distance, as `splat.data.episode_views` ranks context views."""
    cos = np.asarray(axes, np.float64) @ np.asarray(axis, np.float64)
    dist = np.linalg.norm(np.asarray(centres, np.float64) - centre, axis=1)
    order = np.lexsort((dist, -np.round(cos, 6)))
    if exclude is not None:
        order = order[order != exclude]
    return order[:n]


def family_views(out, name: str, cams: list, images: list[np.ndarray], cfg, splat: SplatModels,
                 fused_gaussians: dict | None = None) -> None:
    """`splat_views/NNN.png`, `splat_views/frames.json` and `splat_views.mp4` of one posed scene into `out`
    (reconstruct.run.Products), and the held-out scores in `out.info["splat_family"]`; or the reason they are
    missing. cams: the scene's cameras (reconbench.scene.Camera) with their images (H, W, 3) uint8;
    fused_gaussians: `gaussians.init_gaussians` of the fused cloud, for the held-out comparison (or None)."""
    import torch
    from PIL import Image

    from reconbench.families.base import load_model
    from reconbench.families.splat.dataset import raster_K, resize_rgb
    from reconbench.families.splat.nets.model import context_background
    from reconbench.geometry import scale_intrinsics
    from reconbench.metrics.images import psnr, ssim
    from reconbench.reconstruct.gaussians import path_for, render_path, write_mp4
    from reconbench.render import RasterConfig

    product = "splat-family novel views"
    if splat.cfg is None:
        out.miss(product, "the splat family is not in params `families`")
        return
    n_ctx = cfg.splat_context
    if len(cams) < n_ctx + 1:
        out.miss(product, f"{len(cams)} camera(s): the model takes {n_ctx} context views and the held-out check "
                 "one more")
        return
    if not Path(splat.train_views).is_file():
        out.miss(product, f"{splat.train_views} is missing (its camera spacing sets the scale); run "
                 "`dvc repro dataset@splat`")
        return
    best, info = best_splat_run(splat.cfg, splat.models_root)
    if best is None:
        out.miss(product, info["reason"])
        return
    centres = np.stack([c.center for c in cams])
    spacing = camera_spacing(centres)
    if not np.isfinite(spacing) or spacing <= 1e-9 * max(float(np.ptp(centres)), 1.0):
        out.miss(product, "the cameras share one centre (a rotation-only capture): the model needs a baseline "
                 "between its context views")
        return
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        net = load_model(Path(splat.models_root) / best, splat.cfg.models[best])
    except Exception as e:   # a corrupt or mismatched checkpoint: say so, keep the other products
        out.miss(product, f"{best}: could not load ({e})")
        return
    S, tile = net.image_size, splat.cfg.models[best].options.tile_size
    raster = RasterConfig(tile_size=tile, transmittance_min=1e-2)
    axes = np.stack([c.R[2] for c in cams])
    scale = training_spacing(Path(splat.train_views)) / spacing

    def viewmat(R: np.ndarray, C: np.ndarray) -> np.ndarray:
        vm = np.eye(4)
        vm[:3, :3], vm[:3, 3] = R, -scale * (R @ C)      # the world scaled by `scale` about its origin
        return vm

    ctx_img = torch.from_numpy(np.stack([resize_rgb(im, S) for im in images])).permute(0, 3, 1, 2).float() / 255
    ctx_K = torch.from_numpy(np.stack([raster_K(c, S) for c in cams])).float()
    ctx_vm = torch.from_numpy(np.stack([viewmat(c.R, c.center) for c in cams])).float()
    cache: dict[tuple[int, ...], tuple[dict, torch.Tensor]] = {}

    def gaussians(idx: np.ndarray) -> tuple[dict, torch.Tensor]:
        key = tuple(sorted(int(i) for i in idx))
        if key not in cache:
            k = list(key)
            with torch.no_grad():
                cache[key] = (net(ctx_img[k], ctx_vm[k], ctx_K[k])[1], context_background(ctx_img[k]))
        return cache[key]

    def render(idx: np.ndarray, vm: np.ndarray, K_raster: np.ndarray, width: int, height: int) -> np.ndarray:
        g, bg = gaussians(idx)
        with torch.no_grad():
            r = net.render(g, torch.from_numpy(vm[None]).float(), torch.from_numpy(K_raster[None]).float(), width,
                           height, raster, background=bg)["rgb"][0]
        return r.clamp(0, 1).permute(1, 2, 0).numpy()

    # held-out views
    pick = sorted({int(round(i)) for i in np.linspace(0, len(cams) - 1, min(cfg.splat_held_out, len(cams)))})
    scores = {"psnr": [], "ssim": [], "mean_colour_psnr": [], "fused_gaussians_psnr": []}
    for i in pick:
        idx = nearest_views(axes[i], centres[i], axes, centres, n_ctx, exclude=i)
        target = ctx_img[i].permute(1, 2, 0).numpy()
        pred = render(idx, viewmat(cams[i].R, cams[i].center), raster_K(cams[i], S), S, S)
        scores["psnr"].append(psnr(pred, target))
        scores["ssim"].append(ssim(pred, target))
        flat = np.broadcast_to(context_background(ctx_img[list(idx)]).numpy(), target.shape)
        scores["mean_colour_psnr"].append(psnr(flat, target))
        if fused_gaussians is not None:
            K_cv = scale_intrinsics(cams[i].K, S / cams[i].width, S / cams[i].height)
            fg = render_path(fused_gaussians, cams[i].R[None], cams[i].center[None], K_cv, S, S)[0]
            scores["fused_gaussians_psnr"].append(psnr(fg.astype(np.float64) / 255, target))
    held_out = {k: float(np.mean(v)) for k, v in scores.items() if v}
    held_out["views"] = [int(cams[i].view) for i in pick]
    # the path
    order, R, Cp, closed, W, H, K = path_for(cams, cfg)
    K_raster = K.copy()
    K_raster[:2, 2] += 0.5
    frames, contexts = [], []
    for Rf, Cf in zip(R, Cp):
        idx = nearest_views(Rf[2], Cf, axes, centres, n_ctx)
        contexts.append([int(cams[j].view) for j in sorted(idx)])
        frames.append((render(idx, viewmat(Rf, Cf), K_raster, W, H) * 255 + 0.5).astype(np.uint8))
    frames = np.stack(frames)
    for i, f in enumerate(frames):
        Image.fromarray(f).save(out.path(f"splat_views/{i:03d}.png"), optimize=False)
    write_json(out.path("splat_views/frames.json"), {
        "run": best, "context_views_per_frame": contexts, "cameras": "novel_views/cameras.json (the same path)",
        "scale_factor": scale, "model_input_size": S, "width": W, "height": H})
    write_mp4(out.path("splat_views.mp4"), frames, cfg.novel_fps)
    what = (f"{len(frames)} novel views from the splat family's run {best} (feed-forward: per frame, Gaussians "
            f"predicted from the {n_ctx} nearest input views at {S}x{S}; the world scaled by {scale:.4g} to the "
            f"training scenes' camera spacing), on the context's mean colour")
    out.add("splat_views/", what + "; PNG NNN.png and frames.json (context views per frame)", "PNG + JSON", "pixels",
            frames=len(frames), width=W, height=H)
    out.add("splat_views.mp4", f"the {len(frames)} splat-family novel views as a video, {cfg.novel_fps} fps",
            "MP4 H.264 (libx264, yuv420p)", "pixels", frames=len(frames), width=W, height=H)
    sec, cpu = time.perf_counter() - t0, time.process_time() - c0
    out.info["splat_family"] = {"run": best, **info, "context_views": n_ctx, "model_input_size": S,
                                "scale_factor": scale, "predictions": len(cache), "held_out": held_out,
                                "held_out_note": f"each listed view rendered at {S}x{S} from its {n_ctx} nearest "
                                "other views; mean_colour_psnr: a flat image of their mean colour; "
                                "fused_gaussians_psnr: gaussians.ply (made from every view, this one included)",
                                "seconds": {"wall": round(sec, 2), "cpu": round(cpu, 2)}}
    print(f"reconstruct {name}: splat family {best}: {len(frames)} views {W}x{H}, held-out PSNR "
          f"{held_out['psnr']:.2f} dB (mean colour {held_out['mean_colour_psnr']:.2f}) over {len(pick)} views "
          f"({sec:.1f} s, {cpu:.1f} s CPU)", flush=True)
