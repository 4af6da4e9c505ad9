"""train@splat: hooks of the teacher pretraining (2D) and of the feed-forward runs for the shared loop.

Run order matters and is checked: the `teacher2d` run trains first (2D segmentation + depth on
single training views), then the splatnet runs, each loading the teacher's weights (and, with
`init_from`, another splatnet run's decoder and heads) before its first step. Both are part of
the run's fingerprint, so a retrained teacher retrains its students.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from reconbench.config import ConfigError
from reconbench.digest import file_digest
from reconbench.families.base import FamilyTraining, RunHooks, TrainData
from reconbench.families.splat import losses as L
from reconbench.families.splat.data import UNLABELLED, Views, episode_views, load_views
from reconbench.families.splat.models import SplatDims, load_init, load_teacher
from reconbench.families.splat.nets.model import render_episode
from reconbench.families.splat.nets.rays import camera_rays
from reconbench.families.splat.registry import MODELS, SplatRunConfig
from reconbench.render import RasterConfig

log = logging.getLogger("reconbench.splat.train")
VAL_EPISODES = 4


@dataclass
class Splits:
    train: Views
    val: Views | None
    models_dir: Path


def dims_for(cfg: Any, num_classes: int) -> SplatDims:
    """SplatDims from the data config and the (first) teacher2d run's options."""
    teachers = [r for r in cfg.models.values() if r.model == "teacher2d"]
    if not teachers:
        raise ConfigError("splat.models: no teacher2d run; the splatnet runs start from its weights")
    t = teachers[0].options
    return SplatDims(cfg.data.image_size, num_classes, t.dim, t.depth, t.heads)


def check_views(cfg: Any, train: Views) -> None:
    """Bad input, before anything trains (one line each): a splatnet run asking for more context views than
    a training scene has (`context_max` larger than the scene), or a scene with fewer views than its
    context + targets. (A view count of 0 and a window larger than the sequence fail when params load:
    `SplatNetOptions`.)"""
    for name, run in cfg.models.items():
        if run.model != "splatnet":
            continue
        o = run.options
        for s, scene in enumerate(train.names):
            n = len(train.scene_views(s))
            if o.longest > n:
                raise ConfigError(f"splat.models.{name}.options: {o.longest} context views is larger than training "
                                  f"scene {scene!r} ({n} views); lower context_max")
            if o.longest + o.targets > n:
                raise ConfigError(f"splat.models.{name}.options: training scene {scene!r} has {n} views, fewer than "
                                  f"the {o.longest} context + {o.targets} target views asked; lower context_max or targets")


def load_data(cfg: Any, ctx: Any) -> TrainData:
    train = load_views(ctx.dataset, "train")
    if len(train.view) == 0:
        raise ValueError(f"{ctx.dataset}: the splat train split is empty; check dataset@splat")
    check_views(cfg, train)
    val = load_views(ctx.dataset, "val")
    files = [Path(ctx.dataset) / f for f in ("manifest.json", "train.npz", "val.npz")]
    return TrainData(Splits(train, val if len(val.view) else None, Path(ctx.models)), None,
                     dims_for(cfg, 5), file_digest(*files))


def image_batch(v: Views, idx: np.ndarray, device) -> dict[str, torch.Tensor]:
    return {"img": torch.as_tensor(v.images[idx]).permute(0, 3, 1, 2).float().div(255).to(device),
            "cls": torch.as_tensor(v.cls[idx]).long().to(device),
            "depth": torch.as_tensor(v.depth[idx])[:, None].to(device)}


def episode(v: Views, ctx_idx: np.ndarray, tgt_idx: np.ndarray, device="cpu") -> dict[str, torch.Tensor]:
    """Context / target tensors of one episode (rows of `v`)."""
    def part(idx, pre):
        b = image_batch(v, idx, device)
        return {f"{pre}_img": b["img"], f"{pre}_cls": b["cls"], f"{pre}_depth": b["depth"],
                f"{pre}_inst": torch.as_tensor(v.inst[idx]).long().to(device),
                f"{pre}_vm": torch.as_tensor(v.viewmats[idx]).to(device), f"{pre}_K": torch.as_tensor(v.Ks[idx]).to(device)}
    return {**part(ctx_idx, "ctx"), **part(tgt_idx, "tgt")}


def draw_episode(v: Views, rng: np.random.Generator, n_ctx: int, n_tgt: int, scene: int | None = None):
    """(context rows, target rows) of a random scene / anchor, or None if no scene has enough views."""
    scenes = [s for s in range(len(v.names)) if len(v.scene_views(s)) >= n_ctx + n_tgt]
    if not scenes:
        return None
    s = scenes[int(rng.integers(len(scenes)))] if scene is None else scene
    rows = v.scene_views(s)
    ep = episode_views(v.viewmats[rows], n_ctx, n_tgt, int(rng.integers(len(rows))))
    return None if ep is None else (rows[ep[0]], rows[ep[1]])


def teacher_loss(opts):
    def loss_fn(m, b):
        out = m(b["img"])
        ce = torch.nn.functional.cross_entropy(out["logits"], b["cls"], ignore_index=UNLABELLED)
        valid = torch.isfinite(b["depth"])
        d = (out["depth"] - torch.nan_to_num(b["depth"])).abs()[valid].mean() if valid.any() else out["depth"].sum() * 0
        return ce + opts.depth_weight * d, {"ce": float(ce.detach()), "depth_l1": float(d.detach())}
    return loss_fn


def splat_terms(net, b: dict[str, torch.Tensor], o, raster: RasterConfig) -> dict[str, torch.Tensor]:
    """The Eq. 8 terms of one episode (unweighted)."""
    S = b["ctx_img"].shape[-1]
    maps, out = render_episode(net, b, raster)
    ctx_valid = torch.isfinite(b["ctx_depth"])
    ro, rd = camera_rays(b["ctx_vm"], b["ctx_K"], S, S)
    t = {"rgb": L.photometric(out["rgb"], b["tgt_img"], o.w_dssim / max(o.w_rgb, 1e-9)),
         "depth": L.depth_confidence(maps["depth"], maps["conf"], b["ctx_depth"], ctx_valid),
         "ray": L.ray_loss(maps["origin"], maps["direction"], maps["depth"], ro, rd, b["ctx_depth"], ctx_valid),
         "sem": L.semantic(out["sem_logits"], b["tgt_cls"]),
         "ins": L.instance_contrastive(out["f_ins"], b["tgt_inst"],
                                       generator=torch.Generator().manual_seed(int(b.get("seed", 0)))),
         "reg": L.feature_regularisation(out["f_reg"], net.teacher_features(b["tgt_img"]), out["alpha"].detach() > 0.5)}
    if o.w_align > 0 and len(b["ctx_img"]) > 1:
        pts = maps["origin"] + maps["depth"] * maps["direction"]
        feats = torch.cat([maps["f_sem"], maps["f_ins"]], 1)
        t["align"] = L.cross_view_alignment(pts, maps["conf"].detach(), feats, b["ctx_vm"], b["ctx_K"], ctx_valid)
    return t


def splat_loss(opts):
    weights = {"rgb": opts.w_rgb, "depth": opts.w_depth, "ray": opts.w_ray, "sem": opts.w_sem, "ins": opts.w_ins,
               "align": opts.w_align, "reg": opts.w_reg}
    raster = RasterConfig(tile_size=opts.tile_size)

    def loss_fn(m, b):
        terms = splat_terms(m, b, opts, raster)
        total = sum(weights[k] * v for k, v in terms.items())
        return total, {k: float(v.detach()) for k, v in terms.items()}
    return loss_fn


def _weights(models_dir: Path, run_name: str, needed_by: str) -> tuple[dict, Path]:
    p = models_dir / run_name / "model.pt"
    if not p.is_file():
        raise ValueError(f"run {needed_by!r} starts from run {run_name!r}, whose {p} does not exist: list "
                         f"{run_name!r} before {needed_by!r} in splat.models (it trains first)")
    return torch.load(p, map_location="cpu", weights_only=True), p


def hooks(name: str, run: SplatRunConfig, model, data: TrainData, device) -> RunHooks:
    sp: Splits = data.train
    o = run.options
    if run.model == "teacher2d":
        n = len(sp.train.view)

        def sample(rng, bs):
            return image_batch(sp.train, np.sort(rng.choice(n, size=bs, replace=bs > n)), device)

        validate = None
        if sp.val is not None:
            vb = image_batch(sp.val, np.arange(min(32, len(sp.val.view))), device)

            def validate(m):
                pred = m(vb["img"])["logits"].argmax(1)
                ok = vb["cls"] != UNLABELLED
                return {"pixel_acc": float((pred == vb["cls"])[ok].float().mean())}
        return RunHooks(teacher_loss(o), sample, validate)

    state, tpath = _weights(sp.models_dir, o.teacher, name)
    load_teacher(model, {k[len("vit."):]: v for k, v in state.items() if k.startswith("vit.")})
    fp = {"teacher": file_digest(tpath)}
    if o.init_from:
        init, ipath = _weights(sp.models_dir, o.init_from, name)
        load_init(model, init)
        fp["init_from"] = file_digest(ipath)
    if o.freeze_reg_head:
        model.heads.reg.requires_grad_(False)
    model.to(device)
    lo, hi = o.context, o.longest
    if draw_episode(sp.train, np.random.default_rng(0), hi, o.targets) is None:
        raise ValueError(f"run {name!r}: no train scene has {hi} context + {o.targets} target views")
    if o.window >= hi:
        log.warning("run %s: window %d >= the longest context (%d views): its cross-view attention is global in "
                    "every step (no shifted windows)", name, o.window, hi)

    def sample(rng, bs):
        if bs != 1:
            raise ValueError(f"run {name!r}: splatnet trains one scene episode per step; set train.batch_size: 1")
        # the step's context-view count, drawn from the step's generator (seeded by (seed, step)): a resumed
        # run sees the same counts
        n_ctx = int(rng.integers(lo, hi + 1))
        ctx_rows, tgt_rows = draw_episode(sp.train, rng, n_ctx, o.targets)
        # the pixels L_ins samples: drawn from the step's generator, so a resumed run sees the same ones
        return {**episode(sp.train, ctx_rows, tgt_rows, device), "seed": int(rng.integers(1 << 31))}

    validate = None
    if sp.val is not None and draw_episode(sp.val, np.random.default_rng(0), hi, o.targets) is not None:
        # the fewest and the most context views of training, VAL_EPISODES / 2 draws each
        eps = [draw_episode(sp.val, np.random.default_rng([7, i]), lo if i % 2 == 0 else hi, o.targets)
               for i in range(VAL_EPISODES)]
        raster = RasterConfig(tile_size=o.tile_size)

        def validate(m):
            from reconbench.metrics.images import psnr

            vals = []
            for c, t in eps:
                b = episode(sp.val, c, t, device)
                _, out = render_episode(m, b, raster)
                vals += [psnr(out["rgb"][i].clamp(0, 1).permute(1, 2, 0).cpu().numpy(),
                              b["tgt_img"][i].permute(1, 2, 0).cpu().numpy()) for i in range(len(t))]
            return {"psnr": float(np.mean(vals))}
    trainable, total = model.trainable_share()
    return RunHooks(splat_loss(o), sample, validate, summary={"trainable_params": trainable, "student_params": total},
                    fingerprint=fp)


TRAINING = FamilyTraining("splat", {k: v for k, v in MODELS.items()}, load_data, hooks,
                          code=("reconbench.families.splat.losses", "reconbench.families.splat.nets.rays",
                                "reconbench.families.splat.data", "reconbench.render.raster",
                                "reconbench.render.projection", "reconbench.render.rasterize", __name__))
