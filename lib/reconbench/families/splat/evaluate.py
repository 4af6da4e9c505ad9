"""evaluate@splat: held-out target views of the test scenes, real scenes, the 2D probe, poses from rays.

For every splatnet run, the per-scene baseline and the trivial `mean_context` baseline (the context views'
mean colour, median depth and most frequent class everywhere), and every context-view count of eval.views (the
seed's Table 1), the same episodes (context + target views, drawn with eval.seed) are scored:
PSNR / SSIM / LPIPS-VGG of the rendered targets (metrics/images.py; LPIPS v0.1 with the ImageNet VGG16
installed by scripts/setup.sh, as pixelSplat, MVSplat and DepthSplat report it), depth AbsRel and delta<1.25 of the
rendered target depth where the ground truth is finite (metrics/depth.py), mIoU / mAcc of the
rendered semantics over the whole test split (metrics/segmentation.py), and the relative-pose AUC
at 5/10/20 degrees of the context cameras recovered from the predicted ray maps (metrics/poses.py).
A view count that no test scene can fill (fewer views than context + targets) is skipped with a log line.

The 2D probe (the seed's Table 8, 2D column): a linear 1x1 classifier of the procedural classes on
the frozen backbone's last-layer features (single views), trained on the train split and scored
(mIoU) on the test split; "before" = the teacher, "after" = the run's backbone (LoRA merged).
"""

from __future__ import annotations

import copy
import logging
import resource
import time
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from reconbench.families.base import load_model
from reconbench.families.splat.nets.backbone import ViT, merge_lora
from reconbench.families.splat.data import UNLABELLED, Views, episode_views, load_views
from reconbench.families.splat.nets.model import render_episode
from reconbench.families.splat.models import build_per_scene
from reconbench.families.splat.nets.rays import pose_from_rays
from reconbench.families.splat.predict import NUM_CLASSES, as_numpy, fit_render_per_scene
from reconbench.families.splat.train import dims_for, episode
from reconbench.metrics import depth as D
from reconbench.metrics.images import LPIPS_MIN_SIDE, lpips, psnr, ssim
from reconbench.metrics.poses import pair_errors, pose_auc, relative_pose_errors
from reconbench.metrics.segmentation import confusion_matrix, scores
from reconbench.render import RasterConfig

log = logging.getLogger("reconbench.splat.evaluate")


def episodes(v: Views, n_ctx: int, n_tgt: int, per_scene: int, seed: int) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """(scene, context rows, target rows) for every scene that has enough views; the anchors are a
    function of (seed, scene, draw), the same for every method."""
    out = []
    for s in range(len(v.names)):
        rows = v.scene_views(s)
        if len(rows) < n_ctx + n_tgt:
            log.info("splat eval: scene %s has %d views, fewer than %d context + %d target views; skipped at %d views",
                     v.names[s], len(rows), n_ctx, n_tgt, n_ctx)
            continue
        rng = np.random.default_rng([seed, s])
        for a in rng.choice(len(rows), size=min(per_scene, len(rows)), replace=False):
            c, t = episode_views(v.viewmats[rows], n_ctx, n_tgt, int(a))
            out.append((s, rows[c], rows[t]))
    return out


@dataclass
class Scores:
    psnr: list
    ssim: list
    lpips: list
    abs_rel: list
    delta1: list
    conf: np.ndarray
    pose_errors: list
    first: np.ndarray | None = None   # rendered targets of the first episode [T, S, S, 3] (figure)

    @classmethod
    def empty(cls) -> "Scores":
        return cls([], [], [], [], [], np.zeros((NUM_CLASSES, NUM_CLASSES + 1), np.int64), [])

    def rows(self, method: str, views: int) -> list[dict]:
        """Per-target-view rows (the per-sample table)."""
        return [{"method": method, "views": views, "target": i, "psnr": p, "ssim": q, "lpips": l} for i, (p, q, l) in
                enumerate(zip(self.psnr, self.ssim, self.lpips))]

    def add_view(self, rgb: np.ndarray, gt_rgb: np.ndarray, depth: np.ndarray, gt_depth: np.ndarray,
                 sem: np.ndarray | None, gt_cls: np.ndarray) -> None:
        self.psnr.append(psnr(np.clip(rgb, 0, 1), gt_rgb))
        self.ssim.append(ssim(np.clip(rgb, 0, 1), gt_rgb))
        self.lpips.append(lpips(np.clip(rgb, 0, 1), gt_rgb, "vgg") if min(rgb.shape[:2]) >= LPIPS_MIN_SIDE["vgg"]
                          else None)
        if np.isfinite(gt_depth).any():
            self.abs_rel.append(D.abs_rel(np.where(depth > 0, depth, np.nan), gt_depth))
            self.delta1.append(D.delta_k(np.where(depth > 0, depth, np.nan), gt_depth, 1))
        if sem is not None and (gt_cls != UNLABELLED).any():
            self.conf += confusion_matrix(sem, gt_cls, NUM_CLASSES, UNLABELLED)

    def summary(self) -> dict[str, float | None]:
        s = scores(self.conf) if self.conf.sum() else None
        out = {"psnr": _mean(self.psnr), "ssim": _mean(self.ssim), "lpips": _mean(self.lpips),
               "abs_rel": _mean(self.abs_rel),
               "delta1": _mean(self.delta1), "miou": s.miou if s else None, "macc": s.macc if s else None,
               "episodes_views": len(self.psnr)}
        if self.pose_errors:
            out.update(dict(zip(("pose_auc5", "pose_auc10", "pose_auc20"), pose_auc(np.concatenate(self.pose_errors)))))
        return out


def _mean(x: list) -> float | None:
    x = [v for v in x if v is not None and np.isfinite(v)]
    return float(np.mean(x)) if x else None


def pose_errors(maps: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> np.ndarray:
    """Relative-pose errors (max of rotation / translation angle) of the context cameras from the rays."""
    est, gt = [], []
    for i in range(len(b["ctx_vm"])):
        vm = pose_from_rays(maps["origin"][i].double(), maps["direction"][i].double(), b["ctx_K"][i].double(),
                            maps["conf"][i, 0].double())
        est.append(SimpleNamespace(R=as_numpy(vm[:3, :3]), t=as_numpy(vm[:3, 3])))
        g = b["ctx_vm"][i].double()
        gt.append(SimpleNamespace(R=as_numpy(g[:3, :3]), t=as_numpy(g[:3, 3])))
    return pair_errors(relative_pose_errors(gt, est))


def eval_splatnet(net, v: Views, eps, tile_size: int, scale: dict[int, float] | None = None) -> tuple[Scores, float]:
    """Scores over the episodes and mean ms per episode (context -> Gaussians -> targets, no grad)."""
    sc, times = Scores.empty(), []
    raster = RasterConfig(tile_size=tile_size)
    with torch.no_grad():
        for s, c, t in eps:
            b = episode(v, c, t)
            if scale:
                for k in ("ctx_vm", "tgt_vm"):
                    b[k] = b[k].clone()
                    b[k][:, :3, 3] *= scale[s]
            t0 = time.perf_counter()
            maps, out = render_episode(net, b, raster)
            times.append(time.perf_counter() - t0)
            sem = out["sem_logits"].argmax(1)
            if sc.first is None:
                sc.first = as_numpy(out["rgb"].clamp(0, 1).permute(0, 2, 3, 1))
            depth = out["depth"] / (scale[s] if scale else 1.0)
            for i in range(len(t)):
                sc.add_view(as_numpy(out["rgb"][i].permute(1, 2, 0)), as_numpy(b["tgt_img"][i].permute(1, 2, 0)),
                            as_numpy(depth[i, 0]), as_numpy(b["tgt_depth"][i, 0]), as_numpy(sem[i]), as_numpy(b["tgt_cls"][i]))
            if len(c) >= 2:
                sc.pose_errors.append(pose_errors(maps, b))
    return sc, 1000 * float(np.mean(times)) if times else float("nan")


def eval_per_scene(model, v: Views, eps, seed: int, curves: list | None = None) -> tuple[Scores, float]:
    """Scores and mean ms per scene (fit + render; the curve's scoring excluded). curves: when a list, gets
    per episode the [(step, seconds, PSNR)] of the options' `curve`. Semantics are scored only when the fit
    had labels (`labels: true`)."""
    sc, times = Scores.empty(), []
    S = v.images.shape[1]
    for s, c, t in eps:
        b = episode(v, c, t)
        curve = {} if curves is not None and model.options.curve else None
        t0 = time.perf_counter()
        out = fit_render_per_scene(model, b, S, seed, curve)
        times.append(time.perf_counter() - t0 - (curve["pause"] if curve else 0.0))
        if curve is not None:
            curves.append(curve["points"])
        sem = out["sem_logits"].argmax(1) if out["sem_logits"].shape[1] else None
        if sc.first is None:
            sc.first = as_numpy(out["rgb"].clamp(0, 1).permute(0, 2, 3, 1))
        for i in range(len(t)):
            sc.add_view(as_numpy(out["rgb"][i].permute(1, 2, 0)), as_numpy(b["tgt_img"][i].permute(1, 2, 0)),
                        as_numpy(out["depth"][i, 0]), as_numpy(b["tgt_depth"][i, 0]), None if sem is None else as_numpy(sem[i]),
                        as_numpy(b["tgt_cls"][i]))
    return sc, 1000 * float(np.mean(times)) if times else float("nan")


def eval_mean_context(v: Views, eps) -> Scores:
    """The trivial baseline: every target pixel gets the context views' mean colour, their median finite
    depth and their most frequent labelled class (what a model that ignores geometry can do)."""
    sc = Scores.empty()
    for s, c, t in eps:
        b = episode(v, c, t)
        ctx_img, ctx_depth, ctx_cls = as_numpy(b["ctx_img"]), as_numpy(b["ctx_depth"]), as_numpy(b["ctx_cls"])
        colour = ctx_img.mean(axis=(0, 2, 3))                                     # (3,)
        finite = ctx_depth[np.isfinite(ctx_depth) & (ctx_depth > 0)]
        depth = float(np.median(finite)) if finite.size else np.nan
        labelled = ctx_cls[ctx_cls != UNLABELLED]
        cls = int(np.bincount(labelled.ravel()).argmax()) if labelled.size else 0
        H, W = b["tgt_img"].shape[-2:]
        for i in range(len(t)):
            sc.add_view(np.broadcast_to(colour, (H, W, 3)).copy(), as_numpy(b["tgt_img"][i].permute(1, 2, 0)),
                        np.full((H, W), depth), as_numpy(b["tgt_depth"][i, 0]), np.full((H, W), cls),
                        as_numpy(b["tgt_cls"][i]))
    return sc


# ----------------------------------------------------------------------------- 2D probe


def backbone_features(vit: ViT, v: Views, idx: np.ndarray) -> torch.Tensor:
    with torch.no_grad():
        img = torch.as_tensor(v.images[idx]).permute(0, 3, 1, 2).float().div(255)
        return torch.cat([vit.features(img[i : i + 16]) for i in range(0, len(img), 16)])


def linear_probe(vit: ViT, train: Views, test: Views, steps: int, lr: float, seed: int, max_views: int = 256) -> float:
    """mIoU on `test` of a 1x1 linear classifier trained on `train`, on the frozen features (bilinear to S)."""
    rng = np.random.default_rng(seed)
    tr = np.sort(rng.choice(len(train.view), size=min(max_views, len(train.view)), replace=False))
    te = np.arange(len(test.view))
    f_tr, f_te = backbone_features(vit, train, tr), backbone_features(vit, test, te)
    S = train.images.shape[1]
    y_tr = torch.as_tensor(train.cls[tr]).long()
    torch.manual_seed(seed)
    head = torch.nn.Conv2d(f_tr.shape[1], NUM_CLASSES, 1)
    opt = torch.optim.Adam(head.parameters(), lr=lr)
    mu, sd = f_tr.mean((0, 2, 3), keepdim=True), f_tr.std((0, 2, 3), keepdim=True) + 1e-6
    for step in range(steps):
        i = torch.as_tensor(np.random.default_rng([seed, step]).choice(len(tr), size=min(32, len(tr)), replace=False))
        logits = F.interpolate(head((f_tr[i] - mu) / sd), size=(S, S), mode="bilinear", align_corners=False)
        loss = F.cross_entropy(logits, y_tr[i], ignore_index=UNLABELLED)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        pred = F.interpolate(head((f_te - mu) / sd), size=(S, S), mode="bilinear", align_corners=False).argmax(1)
    return scores(confusion_matrix(pred.numpy(), test.cls[te], NUM_CLASSES, UNLABELLED)).miou


def student_vit(net) -> ViT:
    """The run's backbone as a single-view ViT (LoRA merged into its weights)."""
    return merge_lora(copy.deepcopy(net.backbone.vit)).eval()


# ----------------------------------------------------------------------------- all runs


def real_scales(real: Views, train: Views, n_ctx: int) -> dict[int, float]:
    """Per real scene, the factor that brings its camera spacing to the training scenes' (the scale
    of the world is not observable from images; the heads predict depth in tabletop metres)."""
    def spacing(v: Views, s: int) -> float:
        rows = v.scene_views(s)
        c = -np.einsum("nji,nj->ni", v.viewmats[rows, :3, :3], v.viewmats[rows, :3, 3])
        d = np.linalg.norm(c[:, None] - c[None], axis=-1)
        d[d == 0] = np.inf
        return float(np.median(d.min(1)))
    ref = float(np.median([spacing(train, s) for s in range(len(train.names))]))
    return {s: ref / spacing(real, s) for s in range(len(real.names))}


# The seed's values (004, Sec. 3.1 and 4.2, Eq. 8) that our config departs from, for the report's departures table.
SEED_VALUES = {
    "sh_degree": "3 (48 SH coefficients)", "gaussian_stride": "1 (pixel-aligned)", "sem_dim": 64, "ins_dim": 8,
    "reg_dim": 64, "rank": 16, "lr": "1e-4 (AdamW, wd 0.05, cosine)", "loss_weights": "all 1 (Eq. 8)",
    "image_size": 256, "window": 16, "context": "128 (Table 7: 8-144)", "backbone": "DINOv3 ViT-L (0.4B)",
    "budget": "100 epochs, batch 1", "per_scene_steps": "Feature-3DGS (~30k steps)",
}


def departures(cfg) -> list[dict]:
    """Rows (what, ours, seed) of the main student (`lora`, else the first splatnet run), every 'ours' read
    from the config (the colour's SH degree from the rasterizer call: plain RGB channels, degree 0)."""
    runs = {n: r for n, r in cfg.models.items() if r.model == "splatnet"}
    if not runs:
        return []
    name = next((n for n, r in runs.items() if r.options.mode == "lora"), next(iter(runs)))
    o, t = runs[name].options, runs[name].train
    teacher = next((r for r in cfg.models.values() if r.model == "teacher2d"), None)
    ps = next((r for r in cfg.models.values() if r.model == "per_scene"), None)
    weights = ", ".join(f"{k} {getattr(o, 'w_' + k):g}" for k in ("rgb", "dssim", "depth", "ray", "sem", "ins", "align", "reg"))
    rows = [("SH degree of the colour", "0 (plain RGB channels)", SEED_VALUES["sh_degree"]),
            ("Gaussian stride (px)", o.gaussian_stride, SEED_VALUES["gaussian_stride"]),
            ("f_sem / f_ins / f_reg sizes", f"{o.sem_dim} / {o.ins_dim} / {o.reg_dim}",
             f"{SEED_VALUES['sem_dim']} / {SEED_VALUES['ins_dim']} / {SEED_VALUES['reg_dim']}"),
            ("LoRA rank", o.rank, SEED_VALUES["rank"]),
            ("learning rate", f"{t.lr:g} (Adam, {t.lr_schedule}, wd {t.weight_decay:g})", SEED_VALUES["lr"]),
            ("loss weights", weights, SEED_VALUES["loss_weights"]),
            ("image size", f"{cfg.data.image_size}x{cfg.data.image_size}", f"{SEED_VALUES['image_size']}x{SEED_VALUES['image_size']}"),
            ("window (views)", o.window, SEED_VALUES["window"]),
            ("context views in training", f"{o.context}-{o.longest} per step", SEED_VALUES["context"]),
            ("backbone / teacher", f"ViT dim {teacher.options.dim}, {teacher.options.depth} blocks (pretrained in the "
             "pipeline)" if teacher else "-", SEED_VALUES["backbone"]),
            ("training budget", f"{t.steps} episode steps, batch {t.batch_size}", SEED_VALUES["budget"])]
    if ps is not None:
        rows.append(("per-scene baseline steps", ps.options.steps, SEED_VALUES["per_scene_steps"]))
    return [{"what": w, "ours": str(a), "seed": str(b), "run": name} for w, a, b in rows]


def evaluate_all(cfg, ctx) -> dict[str, Any]:
    ec = cfg.eval
    test = load_views(ctx.dataset, "test")
    train = load_views(ctx.dataset, "train")
    real = load_views(ctx.dataset, "real")
    dims = dims_for(cfg, NUM_CLASSES)
    out: dict[str, Any] = {}
    view_eps = {}
    for n in ec.views:
        eps = episodes(test, n, ec.targets, ec.episodes, ec.seed)
        if not eps:
            log.warning("splat eval: no test scene has %d context + %d target views; %d views skipped", n, ec.targets, n)
            continue
        view_eps[n] = eps
    teacher_run = next(name for name, r in cfg.models.items() if r.model == "teacher2d")
    teacher = load_model(Path(ctx.models) / teacher_run, cfg.models[teacher_run])
    probe_before = linear_probe(teacher.vit, train, test, ec.probe_steps, ec.probe_lr, ec.seed)
    main_run = None
    table, firsts, student_vits = [], {}, {}
    for name, run in cfg.models.items():
        if run.model == "teacher2d":
            out[name] = {"model": run.model, "probe": {"before": probe_before, "after": probe_before},
                         "steps": run.train.steps}
            continue
        if run.model == "per_scene":
            continue
        net = load_model(Path(ctx.models) / name, run)
        row: dict[str, Any] = {"model": run.model, "mode": run.options.mode, "views": {}}
        for n, eps in view_eps.items():
            sc, ms = eval_splatnet(net, test, eps, run.options.tile_size)
            row["views"][str(n)] = {**sc.summary(), "ms_per_scene": ms}
            table += sc.rows(name, n)
            firsts.setdefault(n, {})[name] = sc.first
            if n == min(view_eps):
                row["ms_per_scene"] = ms
        row["probe"] = {"before": probe_before,
                        "after": linear_probe(student_vit(net), train, test, ec.probe_steps, ec.probe_lr, ec.seed)}
        student_vits[name] = student_vit(net)
        trainable, total = net.trainable_share()
        row.update({"trainable_params": trainable, "student_params": total, "trainable_share": trainable / total,
                    "steps": run.train.steps, "peak_mem_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
        out[name] = row
        if run.options.mode == "lora" or main_run is None:
            main_run = (name, net)
    for name, run in cfg.models.items():
        if run.model != "per_scene":
            continue
        model = build_per_scene(run.options, dims)
        row = {"model": run.model, "views": {}, "steps": run.options.steps, "fair": run.options.fair,
               "init": run.options.init, "labels": run.options.labels}
        for n, eps in view_eps.items():
            curves: list = []
            sc, ms = eval_per_scene(model, test, eps, ec.seed, curves)
            row["views"][str(n)] = {**sc.summary(), "ms_per_scene": ms}
            if curves:   # mean over episodes at each curve step: (step, ms, PSNR)
                row["views"][str(n)]["curve"] = [
                    {"step": int(pts[0][0]), "ms": 1000 * float(np.mean([p[1] for p in pts])),
                     "psnr": float(np.mean([p[2] for p in pts]))} for pts in zip(*curves)]
            table += sc.rows(name, n)
            firsts.setdefault(n, {})[name] = sc.first
            if n == min(view_eps):
                row["ms_per_scene"] = ms
        out["per_scene_opt" if "per_scene_opt" not in out else name] = row
    out["forgetting_real"] = None
    if ec.probe_frames:
        from reconbench.families.splat.probe_real import forgetting, read_frames

        vcfg = teacher.vit.cfg
        frames = read_frames(Path(ctx.root) / ec.probe_frames, vcfg.image_size, vcfg.grid)
        if frames is not None:
            out["forgetting_real"] = {"source": ec.probe_frames,
                                      **forgetting(teacher.vit, student_vits, frames, ec.probe_bootstrap, ec.seed)}
    out["departures"] = departures(cfg)
    out["mean_context"] = {"model": "constant", "views": {str(n): eval_mean_context(test, eps).summary()
                                                          for n, eps in view_eps.items()}}
    out["real"] = {}
    if main_run is not None and len(real.names):
        name, net = main_run
        n_ctx = min(view_eps) if view_eps else 2
        scale = real_scales(real, train, n_ctx)
        for s, scene in enumerate(real.names):
            eps = [e for e in episodes(real, n_ctx, ec.targets, ec.episodes, ec.seed) if e[0] == s]
            if not eps:
                log.warning("splat eval: real scene %s has fewer than %d views; skipped", scene, n_ctx + ec.targets)
                continue
            sc, _ = eval_splatnet(net, real, eps, cfg.models[name].options.tile_size, scale)
            out["real"][scene] = {"psnr": _mean(sc.psnr), "ssim": _mean(sc.ssim), "lpips": _mean(sc.lpips), "run": name,
                                  "context_views": n_ctx}
    write_outputs(Path(ctx.eval), table, firsts, test, view_eps)
    return out


def write_outputs(eval_dir: Path, table: list[dict], firsts: dict, test: Views, view_eps: dict) -> None:
    """data/eval/splat/targets.parquet (one row per rendered target view) and figures/renders_<V>views.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from reconbench.atomic import atomic_path

    eval_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(eval_dir / "targets.parquet") as tmp:
        pd.DataFrame(table, columns=["method", "views", "target", "psnr", "ssim", "lpips"]).to_parquet(tmp, index=False)
    fig_dir = eval_dir / "figures"
    fig_dir.mkdir(exist_ok=True)
    for n, renders in firsts.items():
        _, c, t = view_eps[n][0]
        cols = [("context", test.images[c[0]]), ("target (GT)", test.images[t[0]])] + \
               [(name, r[0]) for name, r in renders.items() if r is not None]
        fig, axes = plt.subplots(1, len(cols), figsize=(2 * len(cols), 2.3))
        for ax, (title, img) in zip(np.atleast_1d(axes), cols):
            ax.imshow(img)
            ax.set_title(title, fontsize=8)
            ax.axis("off")
        fig.tight_layout()
        with atomic_path(fig_dir / f"renders_{n}views.png") as tmp:
            fig.savefig(tmp, dpi=100)
        plt.close(fig)
