"""evaluate@mono_depth -> reports/metrics/mono_depth.json (the issue's shape) and per-frame Parquet.

    {"<depth run>": {abs_rel, sq_rel, rmse, rmse_log, log10, delta1, delta2, delta3,   (room test frames)
                     "median_scaled": {same keys},
                     "real": {"<frame>": {same keys, "median_scaled": {...}}},
                     "tabletop": {same keys, "median_scaled": {...}},
                     ms_per_sample, peak_mem_mb, steps, model, loss, parameters,
                     seed (train.seed), replicate_of (the first run of the same model, options and loss)},
     "digits":   {"<run>": {acc, ms_per_sample, steps, model, options}},
     "addition": {"<run>": {digit_acc, steps, model}},
     "baselines": {"constant_median": {...the depth run's keys}, "layout_prior": {...the same keys}}}

Metrics are `reconbench.metrics.depth` per image, then the mean over images; "median_scaled" scores
pred * median(gt) / median(pred) per image. Two baselines that look at no image: `constant_median`
predicts the training split's median depth everywhere (median-scaled, that is each image's own median
depth); `layout_prior` predicts one fixed depth map, the training frames' per-pixel median layout
(function `layout_prior`): the score the scene layout alone gives (floor near at the bottom, far in
the middle), which a model must beat to show it reads the image.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from reconbench.atomic import atomic_path
from reconbench.families.mono_depth.config import MonoDepthConfig
from reconbench.families.mono_depth.data import (AdditionData, DepthArrays, digit_accuracy, load_digits_split,
                                                 load_split)
from reconbench.families.mono_depth.predict import predict
from reconbench.families.mono_depth.train import median_scale
from reconbench.metrics import depth as dm

log = logging.getLogger("reconbench.families.mono_depth")
KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "delta1", "delta2", "delta3")


def frame_metrics(pred: np.ndarray, gt: np.ndarray, min_depth: float, max_depth: float) -> dict[str, float]:
    """The issue's metrics of one frame, raw and after median scaling: {key: v, "median_scaled": {key: v}}."""
    raw = dm.depth_metrics(pred, gt, (), min_depth, max_depth)
    ms = dm.depth_metrics(median_scale(pred, gt), gt, (), min_depth, max_depth)
    return {**{k: raw[k] for k in KEYS}, "median_scaled": {k: ms[k] for k in KEYS}}


def mean_metrics(rows: list[dict]) -> dict[str, Any]:
    """Mean over frames (NaN frames skipped), raw and median-scaled."""
    return {**dm.mean_over_images([{k: r[k] for k in KEYS} for r in rows]),
            "median_scaled": dm.mean_over_images([r["median_scaled"] for r in rows])}


def score_split(pred: np.ndarray, arrays: DepthArrays, ec) -> list[dict]:
    """Per-frame metric rows of predictions (N, H, W) against a split; frames without valid depth are
    logged and dropped (never a NaN in the means)."""
    rows = []
    for p, g, name in zip(pred, arrays.depth, arrays.names()):
        r = frame_metrics(p, g, ec.min_depth, ec.max_depth)
        if not np.isfinite(r["abs_rel"]):
            log.warning("%s: no valid ground-truth depth in (%g, %g] m; not scored", name, ec.min_depth, ec.max_depth)
            continue
        rows.append({"frame": name, **r})
    return rows


def real_sources(dataset: Path) -> tuple[dict[str, str], dict[str, int]]:
    """(real scene -> the ingest source that made it, source -> its frames in the training split), from the
    dataset manifest ({} when it predates the source column)."""
    p = Path(dataset) / "manifest.parquet"
    if not p.is_file():
        return {}, {}
    m = pd.read_parquet(p)
    if "source" not in m.columns:
        return {}, {}
    real = m[m["split"] == "real"]
    trained = m[(m["split"] == "train") & m["source"].isin(set(real["source"]))]
    return ({str(s): str(src) for s, src in zip(real["scene"], real["source"])},
            {str(k): int(v) for k, v in trained.groupby("source").size().items()})


def layout_prior(train_depth: np.ndarray) -> np.ndarray:
    """The training frames' median depth layout: (N,H,W) metres (NaN or <= 0: no depth) -> (H,W) metres.

    Per pixel, the median over frames of log depth minus the frame's own median log depth; averaged with
    its left-right mirror (training frames are flipped at random); exp of it times the median of all
    valid training depths. A pixel no frame sees gets that median. Each frame is normalised first so
    that far and near rooms weigh the same."""
    d = np.asarray(train_depth, dtype=np.float64)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        raise ValueError("layout_prior: the training split has no valid depth")
    logd = np.where(valid, np.log(np.where(valid, d, 1.0)), np.nan)
    keep = valid.any(axis=(1, 2))
    rel = logd[keep] - np.nanmedian(logd[keep].reshape(int(keep.sum()), -1), axis=1)[:, None, None]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # all-NaN pixels: filled below
        med = np.nanmedian(rel, axis=0)
    med = np.where(np.isfinite(med), med, 0.0)
    return (np.exp(0.5 * (med + med[:, ::-1])) * float(np.median(d[valid]))).astype(np.float32)


SOURCE_KEYS = KEYS + ("si_log",)


def source_metrics(pred: np.ndarray, arrays: DepthArrays, sources: dict[str, str], ec) -> dict[str, Any]:
    """The real frames grouped by the ingest source that made them, each group scored as the field reports:
    per-image means (raw and median-scaled) with a 95% bootstrap interval over frames, and pooled means
    (all valid pixels together); frames matching `ec.nyu_protocol` are scored by NYU's protocol
    (`metrics.depth.nyu_protocol`: the Eigen crop at this resolution, (1e-3, 10] m, clamped predictions).

    pred (N, H, W) metres -> {source: {frames, nyu_protocol_frames, per_image, per_image_median_scaled,
    ci95: {abs_rel, median_scaled_abs_rel}, pooled, pooled_median_scaled, scenes, frame_median_scaled_abs_rel}}."""
    from fnmatch import fnmatch

    from reconbench.metrics.stats import bootstrap_ci

    groups: dict[str, list[int]] = {}
    for i, scene in enumerate(arrays.scene):
        groups.setdefault(sources.get(str(scene), str(scene)), []).append(i)
    out = {}
    for src, idx in sorted(groups.items()):
        raw_rows, ms_rows, pairs, ms_pairs, nyu, scenes = [], [], [], [], 0, []
        for i in idx:
            p, g = np.asarray(pred[i], np.float64), np.asarray(arrays.depth[i], np.float64)
            lo, hi = ec.min_depth, ec.max_depth
            if any(fnmatch(str(arrays.scene[i]), pat) for pat in ec.nyu_protocol):
                p, g = dm.nyu_protocol(p, g)
                lo, hi, nyu = dm.NYU_MIN_DEPTH, dm.NYU_MAX_DEPTH, nyu + 1
            ps = median_scale(p, g)
            r = dm.depth_metrics(p, g, (), lo, hi)
            if not np.isfinite(r["abs_rel"]):
                continue
            raw_rows.append({k: r[k] for k in SOURCE_KEYS})
            scenes.append(str(arrays.scene[i]))
            rs = dm.depth_metrics(ps, g, (), lo, hi)
            ms_rows.append({k: rs[k] for k in SOURCE_KEYS})
            m = dm.valid_mask(p, g, lo, hi)
            pairs.append((p[m], g[m]))
            ms_pairs.append((ps[m], g[m]))
        if not raw_rows:
            continue
        out[src] = {
            "frames": len(raw_rows), "nyu_protocol_frames": nyu, "scenes": scenes,
            "frame_median_scaled_abs_rel": [r["abs_rel"] for r in ms_rows],
            "per_image": dm.mean_over_images(raw_rows), "per_image_median_scaled": dm.mean_over_images(ms_rows),
            "ci95": {"abs_rel": list(bootstrap_ci([r["abs_rel"] for r in raw_rows], n_boot=ec.bootstrap)),
                     "median_scaled_abs_rel": list(bootstrap_ci([r["abs_rel"] for r in ms_rows], n_boot=ec.bootstrap))},
            "pooled": {k: v for k, v in dm.pooled_metrics(*zip(*pairs)).items() if k in SOURCE_KEYS},
            "pooled_median_scaled": {k: v for k, v in dm.pooled_metrics(*zip(*ms_pairs)).items() if k in SOURCE_KEYS},
        }
    return out


def evaluate_depth(pred_of, splits: dict[str, DepthArrays], ec, sources: dict[str, str] | None = None
                   ) -> tuple[dict[str, Any], list[dict]]:
    """pred_of(split name, arrays) -> (N,H,W) metres; -> (metrics of one run, per-frame rows).
    sources: real scene -> ingest source (the dataset manifest's), for the per-source table."""
    out: dict[str, Any] = {}
    flat = []
    for sp in ("test", "tabletop", "real"):
        arr = splits[sp]
        pred = pred_of(sp, arr) if len(arr) else None
        rows = score_split(pred, arr, ec) if len(arr) else []
        flat += [{"split": sp, **{k: v for k, v in r.items() if k != "median_scaled"},
                  **{f"ms_{k}": v for k, v in r["median_scaled"].items()}} for r in rows]
        if sp == "test":
            out.update(mean_metrics(rows) if rows else {})
        elif sp == "tabletop":
            out["tabletop"] = mean_metrics(rows) if rows else {}
        else:
            out["real"] = {r["frame"].split("/")[0]: {k: v for k, v in r.items() if k != "frame"} for r in rows}
            out["sources"] = source_metrics(pred, arr, sources or {}, ec) if len(arr) else {}
    return out, flat


def depth_figure(path: Path, arrays: DepthArrays, preds: dict[str, np.ndarray], n: int) -> None:
    """Rows of frames: RGB, ground truth, each run's median-scaled prediction (one colour scale per row)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = np.unique(np.linspace(0, len(arrays) - 1, min(n, len(arrays))).round().astype(int))
    cols = 2 + len(preds)
    fig, axes = plt.subplots(len(idx), cols, figsize=(2.2 * cols, 1.8 * len(idx)), squeeze=False)
    for r, i in enumerate(idx):
        g = arrays.depth[i]
        lo, hi = np.nanpercentile(g, 2), np.nanpercentile(g, 98)
        axes[r, 0].imshow(arrays.rgb[i])
        axes[r, 1].imshow(g, vmin=lo, vmax=hi, cmap="viridis")
        for c, (name, p) in enumerate(preds.items()):
            axes[r, 2 + c].imshow(median_scale(p[i], g), vmin=lo, vmax=hi, cmap="viridis")
            if r == 0:
                axes[r, 2 + c].set_title(name, fontsize=7)
        if r == 0:
            axes[r, 0].set_title("RGB", fontsize=7)
            axes[r, 1].set_title("ground truth", fontsize=7)
        axes[r, 0].set_ylabel(arrays.names()[i], fontsize=6)
    for a in axes.ravel():
        a.set_xticks([])
        a.set_yticks([])
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)


def _broadcast_prior(prior: np.ndarray, shape: tuple) -> np.ndarray:
    if tuple(shape[-2:]) != prior.shape:
        raise ValueError(f"layout_prior is {prior.shape[1]}x{prior.shape[0]}, a split's frames are "
                         f"{shape[-1]}x{shape[-2]}: dataset@mono_depth stores every split at data.width x data.height")
    return np.broadcast_to(prior, shape).astype(np.float32)


def evaluate_all(cfg: MonoDepthConfig, ctx) -> dict[str, Any]:
    from reconbench.families.base import count_parameters, model_for_eval
    from reconbench.families.mono_depth.bench import measure_in_subprocess
    from reconbench.families.mono_depth.sanity import digits_accuracy, ms_per_sample

    ec = cfg.eval
    splits = {sp: load_split(ctx.dataset, sp) for sp in ("train", "test", "tabletop", "real")}
    sources, trained_frames = real_sources(Path(ctx.dataset))
    finite = splits["train"].depth[np.isfinite(splits["train"].depth)]
    train_median = float(np.median(finite))
    metrics: dict[str, Any] = {"digits": {}, "addition": {}, "baselines": {},
                               "real_sources_trained_frames": trained_frames}
    per_frame = []
    base, rows = evaluate_depth(lambda sp, a: np.full(a.depth.shape, train_median, np.float32), splits, ec,
                                sources)
    metrics["baselines"]["constant_median"] = {**base, "depth_m": train_median}
    per_frame += [{"run": "constant_median", **r} for r in rows]
    prior = layout_prior(splits["train"].depth)
    base, rows = evaluate_depth(lambda sp, a: _broadcast_prior(prior, a.depth.shape), splits, ec, sources)
    metrics["baselines"]["layout_prior"] = base
    per_frame += [{"run": "layout_prior", **r} for r in rows]
    digits = load_digits_split(cfg.digits.test_fraction, cfg.digits.seed)
    addition = AdditionData(cfg.addition.digits, cfg.addition.n_test, cfg.addition.seed)
    import torch

    preds: dict[str, dict[str, np.ndarray]] = {"test": {}, "real": {}}
    # replicates (same model, options and loss; another train.seed) share one bench and the first one's name
    benches: dict[str, tuple[str, dict]] = {}
    for name, run in cfg.models.items():
        model = model_for_eval(run, Path(ctx.models) / name).cpu()
        common = {"model": run.model, "steps": run.train.steps,
                  "parameters": count_parameters(model)}
        if hasattr(model, "encode"):      # a frozen pretrained encoder, not trained and not in `parameters`
            common.update({"encoder": "vgg16 (ImageNet, frozen)", "context": run.options.context,
                           "feature_cache": bool(run.options.feature_cache),
                           "encoder_params": count_parameters(model._encoder[0])})
        if run.task == "digits":
            metrics["digits"][name] = {**common, "acc": digits_accuracy(model, digits.x_test, digits.y_test),
                                       "ms_per_sample": ms_per_sample(model, torch.from_numpy(digits.x_test[:128]))}
        elif run.task == "tokens":
            with torch.no_grad():
                logits = model(torch.from_numpy(addition.test_tokens))
            metrics["addition"][name] = {**common, "seed": run.train.seed, "digits": cfg.addition.digits,
                                         "digit_acc": digit_accuracy(logits, torch.from_numpy(addition.test_targets))}
        else:
            from reconbench.families.base import jsonable

            from reconbench.families.mono_depth.models import DEPTH_MODELS

            short = next(k for k, v in DEPTH_MODELS.items() if v == run.model)
            arch = json.dumps([short, jsonable(run.options), run.loss], sort_keys=True)
            first = arch not in benches    # only the first run of an architecture goes into the figures

            def pred_of(sp, a, model=model, name=name, first=first):
                p = predict(model, a.rgb, flip_average=ec.flip_average)
                if sp in preds and first:
                    preds[sp][name] = p
                return p

            res, rows = evaluate_depth(pred_of, splits, ec, sources)
            if first:
                benches[arch] = (name, measure_in_subprocess(short, jsonable(run.options), cfg.data.height,
                                                             cfg.data.width, ec.bench_batch, False, ec.bench_runs,
                                                             ec.bench_threads))
            group, b = benches[arch]
            metrics[name] = {**common, "loss": run.loss, "seed": run.train.seed, "replicate_of": group,
                             "flip_average": ec.flip_average, **res,
                             "ms_per_sample": b["cpu_ms_per_sample_best"],
                             "ms_per_sample_wall": b["ms_per_sample"],
                             "peak_mem_mb": b["peak_mem_mb"],
                             "bench": {k: b[k] for k in ("height", "width", "batch", "threads")}}
            per_frame += [{"run": name, **r} for r in rows]
    eval_dir = Path(ctx.eval)
    eval_dir.mkdir(parents=True, exist_ok=True)
    (eval_dir / "figures").mkdir(exist_ok=True)
    for sp in ("test", "real"):
        if preds[sp] and len(splits[sp]):
            depth_figure(eval_dir / "figures" / f"depth_{sp}.png", splits[sp], preds[sp], ec.figure_views)
    with atomic_path(eval_dir / "per_frame.parquet") as p:
        pd.DataFrame(per_frame).to_parquet(p, index=False)
    return metrics
