"""The splat section of the report: the seed's Tables 1 and 8 in shape, on our small data."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import yaml

PUBLISHED = "gaussian_splatting_scannet"
BENCH = Path("benchmarks") / "results" / "render.json"   # written by benchmarks/bench_render.py


def _f(x: Any, nd: int = 2, scale: float = 1.0) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x * scale:.{nd}f}"


def _published(root: Path) -> list[str]:
    p = root.parent / "shared" / "reference" / "published.yaml"
    if not p.is_file():
        return []
    t = (yaml.safe_load(p.read_text()) or {}).get(PUBLISHED) or {}
    return [f"| *{name} (published, ScanNet, 2 views)* | 2 | {_f(r[0])} | {_f(r[1], 3)} | {_f(r[4] / 100 if r[4] is not None else None, 3)} | "
            f"{_f(r[5] / 100 if r[5] is not None else None, 3)} | {_f(r[2], 3)} | {_f(r[3], 3)} | n/a |"
            for name, r in (t.get("rows") or {}).items()]


def claims(metrics: dict) -> list[str]:
    """The issue's 'must show' statements, each with its numbers, whichever way they fall."""
    runs = {r: m for r, m in metrics.items() if isinstance(m, dict) and m.get("model") == "splatnet"}
    by_mode = {m.get("mode"): (r, m) for r, m in runs.items() if r in ("frozen", "full", "lora") or m.get("mode")}
    out = []
    pso = metrics.get("per_scene_opt", {}).get("views", {}).get("2", {})
    ff = by_mode.get("lora")
    if ff and pso.get("psnr") is not None and ff[1]["views"].get("2", {}).get("psnr") is not None:
        a, b = ff[1]["views"]["2"]["psnr"], pso["psnr"]
        verb = "beats" if a > b else "does not beat"
        out.append(f"- Feed-forward ({ff[0]}) {verb} per-scene optimisation at 2 views: PSNR {a:.2f} vs {b:.2f} dB "
                   f"({a - b:+.2f} dB; the seed: 25.67 vs 24.49 dB).")
    if "full" in by_mode and "lora" in by_mode:
        (rf, mf), (rl, ml) = by_mode["full"], by_mode["lora"]
        before = mf["probe"]["before"]
        df = mf["probe"]["after"] - before
        dl = ml["probe"]["after"] - before
        out.append(f"- Forgetting (2D probe mIoU, teacher {before:.3f}): full fine-tuning {mf['probe']['after']:.3f} "
                   f"({df:+.3f}: {'lowers it' if df < 0 else 'does not lower it'}); LoRA {ml['probe']['after']:.3f} "
                   f"({dl:+.3f}: {'within 1%' if dl >= -0.01 * before else 'more than 1% lower'}).")
    if "frozen" in by_mode and "lora" in by_mode:
        fz, lo = by_mode["frozen"][1]["views"].get("2", {}), by_mode["lora"][1]["views"].get("2", {})
        if fz.get("psnr") is not None and lo.get("psnr") is not None:
            better = lo["psnr"] > fz["psnr"]
            out.append(f"- LoRA vs frozen backbone at 2 views: PSNR {lo['psnr']:.2f} vs {fz['psnr']:.2f} dB, AbsRel "
                       f"{_f(lo.get('abs_rel'), 3)} vs {_f(fz.get('abs_rel'), 3)}, mIoU {_f(lo.get('miou'), 3)} vs "
                       f"{_f(fz.get('miou'), 3)} ({'LoRA improves' if better else 'LoRA does not improve'} PSNR).")
    return out


def section(metrics: dict, ctx, fig_dir: Path) -> str:
    import shutil

    root = Path(ctx.root)
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    src = Path(ctx.eval) / "figures"
    figs = sorted(src.glob("*.png")) if src.is_dir() else []
    for p in figs:
        shutil.copy2(p, fig_dir / p.name)
    lines = ["## Feed-forward Gaussian splatting (seed 004, DINOv3D at small scale)", "",
             "Stand-ins (the weights of DINOv3, VGGT, LSeg, SAM, CLIP and LPIPS cannot be had here): the teacher is a "
             "small ViT (patch 8, 64x64) pretrained in the pipeline on 2D semantic segmentation + depth of single "
             "tabletop views, then frozen; semantics are supervised by the procedural classes (not LSeg), instances "
             "by the procedural instance masks (not SAM); LPIPS is n/a. Views are 64x64, context views are posed "
             "(ground-truth cameras). Rendering uses this project's pure-PyTorch rasterizer (checked against "
             "gsplat's PyTorch reference). Published rows: ScanNet at 256x256 on GPUs, context only.", "",
             "| Method | Views | PSNR | SSIM | AbsRel | δ<1.25 | mIoU | mAcc | pose AUC@5/10/20 |", "|---|---|---|---|---|---|---|---|---|"]
    order = ["per_scene_opt", "frozen", "full", "lora"]
    rows = [r for r in order if r in metrics] + [r for r in metrics if r not in order and isinstance(metrics[r], dict)
                                                  and "views" in metrics[r]]
    for r in rows:
        for n, m in sorted(metrics[r]["views"].items(), key=lambda kv: int(kv[0])):
            auc = "/".join(_f(m.get(k), 2) for k in ("pose_auc5", "pose_auc10", "pose_auc20")) if "pose_auc5" in m else "n/a"
            lines.append(f"| {r} | {n} | {_f(m.get('psnr'))} | {_f(m.get('ssim'), 3)} | {_f(m.get('abs_rel'), 3)} | "
                         f"{_f(m.get('delta1'), 3)} | {_f(m.get('miou'), 3)} | {_f(m.get('macc'), 3)} | {auc} |")
    lines += _published(root)
    lines += ["", "Fine-tuning strategy (the seed's Table 8 in shape; 2D column: linear-probe mIoU of the backbone on "
              "held-out single views, higher is better; the seed's Table 8 itself is not in published.yaml):", "",
              "| Run | Mode | Trainable / student params | PSNR (2 views) | AbsRel | probe before | probe after | steps | ms / scene |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r, m in metrics.items():
        if not isinstance(m, dict) or m.get("model") != "splatnet":
            continue
        v2 = m["views"].get("2", {})
        lines.append(f"| {r} | {m.get('mode')} | {m.get('trainable_params'):,} / {m.get('student_params'):,} "
                     f"({100 * m.get('trainable_share', 0):.1f}%) | {_f(v2.get('psnr'))} | {_f(v2.get('abs_rel'), 3)} | "
                     f"{_f(m['probe']['before'], 3)} | {_f(m['probe']['after'], 3)} | {m.get('steps')} | {_f(m.get('ms_per_scene'), 0)} |")
    if metrics.get("real"):
        lines += ["", "Cross-dataset (never trained on): rendered real target views.", "", "| Scene | Run | Context views | PSNR | SSIM |",
                  "|---|---|---|---|---|"]
        for s, m in metrics["real"].items():
            lines.append(f"| {s} | {m['run']} | {m['context_views']} | {_f(m['psnr'])} | {_f(m['ssim'], 3)} |")
    lines += ["", "Claims:", ""] + (claims(metrics) or ["- (not enough runs to test the claims)"])
    for p in figs:
        lines += ["", f"![{p.stem}](figures/{fig_dir.name}/{p.name})"]
    bench = root / BENCH
    if bench.is_file():
        b = json.loads(bench.read_text())
        lines += ["", f"Rasterizer benchmark (benchmarks/bench_render.py, CPU, {b['threads']} thread(s), one view):", "",
                  "| Image | Gaussians | Pass | ms / view | Peak RSS (MB) |", "|---|---|---|---|---|"]
        lines += [f"| {r['size']}x{r['size']} | {r['n']} | {r['mode']} | {r['ms']:.0f} | {r['peak_rss_mb']:.0f} |" for r in b["rows"]]
    return "\n".join(lines) + "\n"
