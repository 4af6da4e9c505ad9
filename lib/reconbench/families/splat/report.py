"""The splat section of the report: the seed's Tables 1 and 8 in shape, on our small data."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from reconbench.tables import Markup, bold_if_unequal, esc, fmt, md_table, published

PUBLISHED = "gaussian_splatting_scannet"
BENCH = Path("benchmarks") / "results" / "render.json"   # written by benchmarks/bench_render.py
ORDER = ("mean_context", "per_scene_opt", "frozen", "full", "lora")


def _splatnets(metrics: dict) -> dict[str, dict]:
    return {r: m for r, m in metrics.items() if isinstance(m, dict) and m.get("model") == "splatnet"}


def claims(metrics: dict) -> list[str]:
    """The issue's 'must show' statements, each with its numbers, whichever way they fall."""
    by_mode: dict[str, tuple[str, dict]] = {}
    for r, m in _splatnets(metrics).items():
        if r != "teacher_branch":
            by_mode.setdefault(m.get("mode"), (r, m))
    out = []
    triv = metrics.get("mean_context", {}).get("views", {}).get("2", {})
    for r, m in _splatnets(metrics).items():
        a = m["views"].get("2", {}).get("psnr")
        if a is not None and triv.get("psnr") is not None:
            out.append(f"- {esc(r)} beats the trivial baseline (the context's mean colour everywhere) at 2 views: "
                       f"**{'holds' if a > triv['psnr'] else 'does not hold'}** (PSNR {a:.2f} vs {triv['psnr']:.2f} dB).")
    pso = metrics.get("per_scene_opt", {}).get("views", {}).get("2", {})
    if "lora" in by_mode and pso.get("psnr") is not None and by_mode["lora"][1]["views"].get("2", {}).get("psnr") is not None:
        r, m = by_mode["lora"]
        a, b = m["views"]["2"]["psnr"], pso["psnr"]
        po = metrics["per_scene_opt"]
        inputs = "the same inputs (context RGB + cameras)" if po.get("fair") else "more inputs than it (" + \
            ", ".join(w for w, on in (("GT depth", po.get("init") == "depth"), ("class masks", po.get("labels"))) if on) + ")"
        out.append(f"- Feed-forward ({esc(r)}) {'beats' if round(a - b, 2) > 0 else 'does not beat'} per-scene optimisation "
                   f"with {inputs} at 2 views: PSNR {a:.2f} vs {b:.2f} dB ({a - b:+.2f} dB; the seed: 25.67 vs 24.49 dB on "
                   f"ScanNet), in {fmt(m['views']['2'].get('ms_per_scene'), nd=0)} vs {fmt(pso.get('ms_per_scene'), nd=0)} "
                   "ms per scene.")
    if "full" in by_mode and "lora" in by_mode:
        mf, ml = by_mode["full"][1], by_mode["lora"][1]
        before = mf["probe"]["before"]
        df, dl = mf["probe"]["after"] - before, ml["probe"]["after"] - before
        out.append(f"- Forgetting (2D probe mIoU; teacher {before:.3f}): full fine-tuning {mf['probe']['after']:.3f} "
                   f"({df:+.3f}: {'lowers it' if round(df, 3) < 0 else 'does not lower it'}); LoRA {ml['probe']['after']:.3f} "
                   f"({dl:+.3f}: {'within 1% or better' if dl >= -0.01 * before else 'more than 1% lower'}).")
    if "frozen" in by_mode and "lora" in by_mode:
        fz, lo = by_mode["frozen"][1]["views"].get("2", {}), by_mode["lora"][1]["views"].get("2", {})
        if fz.get("psnr") is not None and lo.get("psnr") is not None:
            out.append(f"- LoRA vs frozen backbone at 2 views: PSNR {lo['psnr']:.2f} vs {fz['psnr']:.2f} dB, AbsRel "
                       f"{fmt(lo.get('abs_rel'))} vs {fmt(fz.get('abs_rel'))}, mIoU {fmt(lo.get('miou'))} vs "
                       f"{fmt(fz.get('miou'))} ({'LoRA improves' if round(lo['psnr'] - fz['psnr'], 2) > 0 else 'LoRA does not improve'} PSNR).")
    return out


def _label(run: str, m: dict) -> str:
    """Run name, with the per-scene baseline's inputs said (fair = the feed-forward model's: RGB + cameras)."""
    if m.get("model") != "per_scene":
        return run
    extra = [w for w, on in (("GT depth init", m.get("init") == "depth"), ("class masks", m.get("labels"))) if on]
    return f"{run} (RGB + cameras{', ' + ', '.join(extra) if extra else ''})"


def equal_time(metrics: dict) -> list[str]:
    """Feed-forward vs per-scene at equal time: each splatnet student's ms / scene and PSNR next to the per-scene
    baseline's PSNR after each step of its curve (with the fit's ms so far), per view count."""
    ps = {r: m for r, m in metrics.items() if isinstance(m, dict) and m.get("model") == "per_scene"}
    nets = {r: m for r, m in _splatnets(metrics).items() if r != "teacher_branch"}
    if not ps or not nets:
        return []
    rows = []
    for r, m in ps.items():
        for n, v in sorted(m["views"].items(), key=lambda kv: int(kv[0])):
            ff = "; ".join(f"{esc(k)} {fmt(x['views'].get(n, {}).get('psnr'), nd=2)} dB in "
                           f"{fmt(x['views'].get(n, {}).get('ms_per_scene'), nd=0)} ms" for k, x in nets.items())
            curve = "; ".join(f"{c['step']} steps: {c['psnr']:.2f} dB in {c['ms']:.0f} ms" for c in v.get("curve", []))
            rows.append([_label(r, m), int(n), Markup(ff), Markup(curve or "-"),
                         Markup(f"{fmt(v.get('psnr'), nd=2)} dB in {fmt(v.get('ms_per_scene'), nd=0)} ms")])
    return ["", "Feed-forward vs per-scene optimisation at equal time (wall time per scene on this machine's CPU, "
                "one process; feed-forward: context views -> Gaussians -> target renders; per-scene: fit on the context "
                "views + target renders; the curve's scoring excluded):", ""] + \
        md_table(["Per-scene run", "Views", "Feed-forward (PSNR, time)", "Per-scene after k steps", "Per-scene final"], rows)


def _ci(v: float | None, ci: list | None, nd: int = 3) -> str:
    if v is None:
        return "n/a"
    return f"{v:.{nd}f} [{ci[0]:.{nd}f}, {ci[1]:.{nd}f}]" if ci else f"{v:.{nd}f}"


def forgetting_verdict(pairs: dict, key: str = "probe_applied") -> list[str]:
    """One line per student pair: the paired difference with its 95% interval, and whether it is measurable
    (interval excludes 0 and is narrower than the difference it reports)."""
    out = []
    for pair, d in pairs.items():
        v, ci = d[key]["diff"], d[key]["ci"]
        width = ci[1] - ci[0]
        measurable = (ci[0] > 0 or ci[1] < 0) and width < abs(v)
        a, b = pair.split("-", 1)
        out.append(f"- {esc(a)} - {esc(b)} ({key.replace('_', ' ')}): {v:+.3f}, 95% interval [{ci[0]:+.3f}, {ci[1]:+.3f}]: "
                   + (f"**{esc(a) if v > 0 else esc(b)} keeps more**" if measurable else "**no difference measurable**") + ".")
    return out


def forgetting_real(metrics: dict) -> list[str]:
    """Forgetting on real frames no model saw (metrics["forgetting_real"], probe_real.py)."""
    fr = metrics.get("forgetting_real")
    if not fr:
        return ["", "Forgetting on real frames: not measured (probe frames missing; see the evaluate log)."]
    info = fr.get("frames", {})
    runs = [r for r in fr if r not in ("frames", "pairs", "source")]
    rows = [[r, Markup(_ci(fr[r]["cka"], fr[r].get("cka_ci"))), Markup(_ci(fr[r]["probe_applied"], fr[r].get("probe_applied_ci"))),
             Markup(_ci(fr[r].get("probe_applied_diff"), fr[r].get("probe_applied_diff_ci"))),
             Markup(_ci(fr[r]["probe_refit"], fr[r].get("probe_refit_ci"))),
             Markup(_ci(fr[r].get("instance_auc"), fr[r].get("instance_auc_ci")))] for r in runs]
    lines = ["", f"Forgetting on real frames no model saw ({esc(fr.get('source', ''))}: {info.get('n')} mOSD tabletop frames, "
             f"{info.get('tokens_per_frame')} tokens each, objects {100 * info.get('object_share', 0):.0f}% of the labelled "
             f"tokens). CKA: linear CKA of each backbone's last-layer tokens with the frozen teacher's. Probe: object vs "
             f"background, a logistic regression fit on the teacher's tokens of {info.get('train')} frames and applied "
             f"unchanged to each run's tokens of the other {info.get('test')} (balanced accuracy; 'refit' = the standard "
             f"probe fit on the run's own tokens). Instance AUC: token cosine similarity separating same-object from "
             f"different-object pairs within a frame. Brackets: 95% intervals, bootstrap over frames "
             f"({info.get('bootstrap')} resamples, paired across runs).", ""]
    lines += md_table(["Run", "CKA to teacher", "Probe (teacher's, applied)", "vs teacher", "Probe (refit)", "Instance AUC"],
                      rows)
    pairs = fr.get("pairs") or {}
    if pairs:
        lines += ["", "Verdict (full vs LoRA vs frozen, paired bootstrap differences):", ""]
        lines += forgetting_verdict(pairs, "probe_applied") + forgetting_verdict(pairs, "cka")
    return lines


def published_lpips(root: Path) -> list[str]:
    """The seed's published novel-view rows that carry LPIPS-VGG (RealEstate10K, 2 context views, 256x256):
    reference values for the scale of the metric, not comparable with our 64x64 tabletops."""
    by_overlap = published(root, "nvs_realestate10k_by_overlap")
    overall = published(root, "nvs_realestate10k_all")
    if not by_overlap.get("rows") and not overall:
        return []
    rows = []
    for name, cells in (by_overlap.get("rows") or {}).items():
        for overlap, (p, q, l) in zip(by_overlap.get("overlaps") or [], cells):
            rows.append([Markup(f"*{esc(name)}*"), overlap, Markup(fmt(p, nd=2)), q, l])
    for name, m in overall.items():
        rows.append([Markup(f"*{esc(name)}*"), "all", Markup(fmt(m.get("psnr"), nd=2)), m.get("ssim"), m.get("lpips")])
    return ["", "Published novel-view synthesis with LPIPS-VGG (RealEstate10K, 2 context views, 256x256, by "
                "context overlap; reference for the metric's scale, not comparable values):", ""] + \
        md_table(["Method (published)", "Overlap", "PSNR", "SSIM", "LPIPS"], rows)


def section(metrics: dict, ctx, fig_dir: Path) -> str:
    """Markdown of the splat section; copies the evaluate stage's figures into `fig_dir`."""
    root = Path(ctx.root)
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    src = Path(ctx.eval) / "figures"
    figs = sorted(src.glob("*.png")) if src.is_dir() else []
    for p in figs:
        shutil.copy2(p, fig_dir / p.name)
    lines = ["## Feed-forward Gaussian splatting (seed 004, DINOv3D at small scale)", "",
             "Stand-ins (the weights of DINOv3, VGGT, LSeg, SAM and CLIP cannot be had here): the teacher is a "
             "small ViT (patch 8, 64x64) pretrained in the pipeline on 2D semantic segmentation + depth of single "
             "tabletop views, then frozen; semantics are supervised by the procedural classes (not LSeg), instances "
             "by the procedural instance masks (not SAM). LPIPS is LPIPS v0.1 with the ImageNet VGG16 (LPIPS-VGG, as "
             "pixelSplat, MVSplat and DepthSplat report it; lower is better). Context views are posed (ground-truth "
             "cameras). Rendering uses this project's pure-PyTorch rasterizer, checked against gsplat's PyTorch "
             "reference. Published rows: ScanNet at 256x256 on GPUs, 2 views: context, not comparable values.", ""]
    runs = [r for r in ORDER if r in metrics] + [r for r in metrics if r not in ORDER and isinstance(metrics[r], dict)
                                                 and "views" in metrics[r]]
    steps = bold_if_unequal({r: metrics[r].get("steps") for r in runs
                             if metrics[r].get("model") not in ("per_scene", "constant")})
    rows = []
    for r in runs:
        for n, m in sorted(metrics[r]["views"].items(), key=lambda kv: int(kv[0])):
            auc = "/".join(fmt(m.get(k), nd=2) for k in ("pose_auc5", "pose_auc10", "pose_auc20")) if "pose_auc5" in m else "n/a"
            budget = steps.get(r, Markup("-" if metrics[r].get("model") == "constant"
                                         else f"{fmt(metrics[r].get('steps'))} opt. steps / scene"))
            rows.append([_label(r, metrics[r]), int(n), Markup(fmt(m.get("psnr"), nd=2)), m.get("ssim"), m.get("lpips"),
                         m.get("abs_rel"), m.get("delta1"), m.get("miou"), m.get("macc"), auc, budget,
                         Markup(fmt(m.get("ms_per_scene"), nd=0))])
    pub = published(root, PUBLISHED).get("rows") or {}
    for name, p in pub.items():
        rows.append([Markup(f"*{esc(name)} (published, ScanNet)*"), 2, Markup(fmt(p[0], nd=2)), p[1], None,
                     None if p[4] is None else p[4] / 100, None if p[5] is None else p[5] / 100, p[2], p[3], "n/a", "n/a",
                     "n/a"])
    lines += md_table(["Method", "Views", "PSNR", "SSIM", "LPIPS", "AbsRel", "δ<1.25", "mIoU", "mAcc", "pose AUC@5/10/20",
                       "steps", "ms / scene"], rows)
    lines += equal_time(metrics)
    lines += published_lpips(root)
    lines += ["", "Fine-tuning strategy (the seed's Table 8 in shape). 2D column: linear-probe mIoU of the backbone on "
              "held-out single views (higher is better), before = the frozen teacher, after = the run's backbone "
              "(LoRA merged). The seed's Table 8 is not in published.yaml, so it has no published rows here.", ""]
    nets = _splatnets(metrics)
    st = bold_if_unequal({r: m.get("steps") for r, m in nets.items()})
    lines += md_table(["Run", "Mode", "Trainable / student params", "PSNR (2 views)", "AbsRel", "probe before",
                       "probe after", "steps", "ms / scene"],
                      [[r, m.get("mode"), Markup(f"{m.get('trainable_params', 0):,} / {m.get('student_params', 0):,} "
                                                 f"({100 * m.get('trainable_share', 0):.1f}%)"),
                        Markup(fmt(m["views"].get("2", {}).get("psnr"), nd=2)), m["views"].get("2", {}).get("abs_rel"),
                        m["probe"]["before"], m["probe"]["after"], st[r], Markup(fmt(m.get("ms_per_scene"), nd=0))]
                       for r, m in nets.items()])
    lines += forgetting_real(metrics)
    if metrics.get("departures"):
        lines += ["", f"Departures from the seed (run {esc(metrics['departures'][0]['run'])}; 'ours' read from the "
                      "config the evaluation ran with):", ""]
        lines += md_table(["Setting", "Ours", "Seed (004)"], [[d["what"], d["ours"], d["seed"]] for d in metrics["departures"]])
    if metrics.get("real"):
        lines += ["", "Cross-dataset (never trained on): rendered real target views, cameras rescaled to the tabletop "
                  "camera spacing.", ""]
        lines += md_table(["Scene", "Run", "Context views", "PSNR", "SSIM", "LPIPS"],
                          [[s, m["run"], m["context_views"], Markup(fmt(m["psnr"], nd=2)), m["ssim"], m.get("lpips")]
                           for s, m in metrics["real"].items()])
    lines += ["", "Claims:", ""] + (claims(metrics) or ["- (not enough runs to test the claims)"])
    bench = root / BENCH
    if bench.is_file():
        b = json.loads(bench.read_text())
        lines += ["", f"Rasterizer benchmark (benchmarks/bench_render.py; pure PyTorch on the CPU, {b['threads']} "
                      "thread(s), one view, random Gaussians in view):", ""]
        lines += md_table(["Image", "Gaussians", "Pass", "ms / view", "Peak RSS (MB)"],
                          [[f"{r['size']}x{r['size']}", r["n"], r["mode"], Markup(fmt(r["ms"], nd=0)),
                            Markup(fmt(r["peak_rss_mb"], nd=0))] for r in b["rows"]])
    for p in figs:
        lines += ["", f"![{esc(p.stem)}](figures/{fig_dir.name}/{p.name})"]
    return "\n".join(lines) + "\n"
