"""The mono-depth section of the report (seed 001): digits, addition, depth tables, cost, claims."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import yaml

KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "delta1", "delta2", "delta3")
HEAD = "| AbsRel | SqRel | RMSE | RMSE-log | log10 | δ<1.25 | δ<1.25² | δ<1.25³ |"


def _f(v: Any, nd: int = 3) -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{nd}f}"


def _row(label: str, m: dict) -> str:
    return f"| {label} | " + " | ".join(_f(m.get(k)) for k in KEYS) + " |"


def depth_runs(metrics: dict) -> list[str]:
    return sorted(r for r, m in metrics.items() if isinstance(m, dict) and "abs_rel" in m)


def published(root: Path) -> dict:
    p = root.parent / "shared" / "reference" / "published.yaml"
    return (yaml.safe_load(p.read_text()) or {}) if p.is_file() else {}


def claims(metrics: dict) -> list[str]:
    """The issue's claims, each answered with numbers from these metrics."""
    out = []
    dig = metrics.get("digits", {})
    by = {}
    for r, m in sorted(dig.items(), key=lambda kv: (len(kv[0]), kv[0])):  # the plainest run name of each model
        by.setdefault(m["model"], (r, m))
    if "grid_lstm_digits" in by and "lenet" in by:
        (gr, g), (cr, c) = by["grid_lstm_digits"], by["lenet"]
        out.append(f"- Grid LSTM reaches the CNN's digit accuracy: {gr} {g['acc']:.3f} vs {cr} {c['acc']:.3f} "
                   f"({'holds' if g['acc'] >= c['acc'] - 0.005 else 'does not hold'} within 0.5 points).")
        grid_runs = {r: m for r, m in dig.items() if m["model"] == "grid_lstm_digits"}
        if gr in grid_runs:
            for key, what in (("priority", "priority dimensions add nothing"),
                              ("parallel", "sequential beats parallel directions")):
                alt = [r for r in grid_runs if key in r]
                if alt:
                    a = grid_runs[alt[0]]["acc"]
                    base = grid_runs[gr]["acc"]
                    verdict = (abs(a - base) <= 0.01) if key == "priority" else (base > a)
                    out.append(f"- {what} (seed): {gr} {base:.3f} vs {alt[0]} {a:.3f} "
                               f"({'holds' if verdict else 'does not hold'} here).")
        dirs = sorted((r, m["acc"]) for r, m in grid_runs.items() if "dir" in r)
        if dirs:
            out.append("- Directions (digits): " + ", ".join(f"{r} {a:.3f}" for r, a in dirs) + f", {gr} (4) "
                       f"{grid_runs[gr]['acc']:.3f}.")
    runs = depth_runs(metrics)
    grid = [r for r in runs if metrics[r]["model"] == "grid_lstm_depth"]
    cnn = [r for r in runs if metrics[r]["model"] == "eigen"]
    if grid and cnn:
        g, c = metrics[grid[0]], metrics[cnn[0]]
        ratio = g["ms_per_sample"] / c["ms_per_sample"] if c.get("ms_per_sample") else float("nan")
        out.append(f"- Grid LSTM 10x slower than the CNN (seed, GPU): here {ratio:.1f}x on the CPU at "
                   f"{g['bench']['width']}x{g['bench']['height']} (inference, {g['ms_per_sample']:.2f} vs "
                   f"{c['ms_per_sample']:.2f} ms per sample).")
        gm, cm = g["median_scaled"]["abs_rel"], c["median_scaled"]["abs_rel"]
        out.append(f"- Depth, Grid LSTM vs CNN (room test frames, median-scaled AbsRel): {gm:.3f} vs {cm:.3f}: "
                   f"{'the Grid LSTM is better' if gm < cm else 'the CNN is better'}.")
    base = metrics.get("baselines", {}).get("constant_median", {})
    for r in runs:
        real = metrics[r].get("real", {})
        for frame, m in real.items():
            b = base.get("real", {}).get(frame, {}).get("median_scaled", {}).get("abs_rel")
            v = m["median_scaled"]["abs_rel"]
            if b is not None:
                out.append(f"- {r} on the real frame {frame} (median-scaled AbsRel): {v:.3f} vs the constant "
                           f"baseline {b:.3f}: {'beats it' if v < b else 'does not beat it'}.")
    return out


def section(metrics: dict, ctx, fig_dir: Path) -> str:
    """Markdown of the section; copies the evaluate stage's figures into `fig_dir` (reports/figures/mono_depth)."""
    import shutil

    root = Path(ctx.root)
    src = Path(ctx.eval) / "figures"
    figs = sorted(src.glob("*.png")) if src.is_dir() else []
    if figs:
        Path(fig_dir).mkdir(parents=True, exist_ok=True)
        for p in figs:
            shutil.copy2(p, Path(fig_dir) / p.name)
    L = ["## Monocular depth: Grid LSTM vs CNN (seed 001)", "",
         "The seed's chapter 4 (depth) is empty apart from its NYU / Make3D reference tables, so the depth study "
         "below is this project's own: procedural indoor rooms and tabletops rendered at a CPU-sized resolution, "
         "split by scene, with the real NYU / SUN RGB-D frames as a test set never trained on. The LSTM cell runs "
         "the paper's h' = g_o·tanh(m') unless a run's options say `cell_output: seed` (h' = tanh(g_o·m'), as the "
         "seed writes it). Digits are scikit-learn's bundled 8x8 handwritten digits (1797 real images), not MNIST "
         "(no download here), shifted by up to 1 px (the seed's 0-4 px on 28 px, scaled).", ""]
    dig = metrics.get("digits", {})
    if dig:
        L += ["### Digits (8x8, held-out test split)", "", "| Run | Model | Test accuracy | ms/sample (CPU) | Steps | Parameters |",
              "|---|---|---|---|---|---|"]
        for r, m in sorted(dig.items()):
            L.append(f"| {r} | {m['model']} | {_f(m['acc'])} | {_f(m.get('ms_per_sample'), 2)} | {m['steps']} | "
                     f"{m.get('parameters', 'n/a')} |")
        ref = published(root).get("gridlstm_vs_cnn", {})
        if ref:
            L.append(f"| *published (seed, MNIST 28x28):* Grid LSTM | | {ref['mnist_test_accuracy']['gridlstm']} | "
                     f"{ref['gpu_ms_per_sample']['gridlstm']} (GPU) | | |")
        L.append("")
    add = metrics.get("addition", {})
    if add:
        L += ["### 15-digit addition (100 held-out sums)", "", "| Run | Model | Digit accuracy | Steps |", "|---|---|---|---|"]
        L += [f"| {r} | {m['model']} | {_f(m['digit_acc'])} | {m['steps']} |" for r, m in sorted(add.items())]
        L.append("")
    runs = depth_runs(metrics)
    base = metrics.get("baselines", {}).get("constant_median")
    if runs:
        L += ["### Depth, room test frames", "", "Per image, then the mean over images; metres. `raw` = absolute "
              "depth, `median-scaled` = pred·median(gt)/median(pred) per image. Loss per run in brackets.", "",
              "| Run | " + HEAD[2:], "|---" * 9 + "|"]
        for r in runs:
            m = metrics[r]
            L.append(_row(f"{r} [{m.get('loss')}] raw", m))
            L.append(_row(f"{r} [{m.get('loss')}] median-scaled", m["median_scaled"]))
        if base:
            L.append(_row(f"constant {base['depth_m']:.2f} m (training median) raw", base))
            L.append(_row("constant, median-scaled", base["median_scaled"]))
        for name, ref in published(root).items():
            if name.startswith("mono_depth_") and "rows" in ref:
                for method, vals in ref["rows"].items():
                    v = dict(zip(ref["metrics"], vals))
                    L.append(_row(f"*published, {name[11:]}:* {method}", v))
        L += ["", "### Depth, real RGB-D frames (never trained on; median-scaled)", "", "| Run | Frame | " + HEAD[2:],
              "|---" * 10 + "|"]
        for r in runs + (["constant_median"] if base else []):
            src = metrics[r] if r in metrics else base
            for frame, m in sorted(src.get("real", {}).items()):
                L.append(f"| {r} " + _row(frame, m["median_scaled"]))
        L += ["", "### Tabletop test views: monocular vs multi-view depth", "",
              "The MVS family's tabletop test scenes, every view (mono models at "
              f"{metrics[runs[0]]['bench']['width']}x{metrics[runs[0]]['bench']['height']}, MVS at its own sample "
              "size). AbsRel; MVS depth is metric (it knows the cameras), mono depth is shown raw and median-scaled.", "",
              "| Model | AbsRel raw | AbsRel median-scaled |", "|---|---|---|"]
        for r in runs + (["constant_median"] if base else []):
            t = (metrics[r] if r in metrics else base).get("tabletop", {})
            L.append(f"| mono: {r} | {_f(t.get('abs_rel'))} | {_f(t.get('median_scaled', {}).get('abs_rel'))} |")
        mvs_file = root / "reports" / "metrics" / "mvs.json"
        if mvs_file.is_file():
            for r, m in sorted(json.loads(mvs_file.read_text()).items()):
                if isinstance(m, dict) and "abs_rel" in m:
                    L.append(f"| multi-view: {r} | {_f(m.get('abs_rel'))} | (metric) |")
        L += ["", "### Cost", "", "| Run | ms/sample | Peak memory (MB RSS) | Parameters |", "|---|---|---|---|"]
        for r in runs:
            m = metrics[r]
            L.append(f"| {r} | {_f(m.get('ms_per_sample'), 2)} | {_f(m.get('peak_mem_mb'), 0)} | {m.get('parameters')} |")
        L += ["", "ms/sample: one-thread CPU time of inference at the data size, batch "
              f"{metrics[runs[0]]['bench']['batch']}, best of the runs, in a fresh process (whose peak RSS, torch "
              "included, is the memory column)."]
        bench = root / "benchmarks" / "results" / "mono_depth.json"
        if bench.is_file():
            b = json.loads(bench.read_text())
            L += ["", "From `benchmarks/bench_mono_depth.py` (CPU, 1 thread, best of its runs): "
                  + "; ".join(f"{mode}: wavefront / CNN {b[f'ratio_{mode}']['wavefront_over_cnn']:.1f}x, "
                              f"cell-by-cell / wavefront {b[f'ratio_{mode}']['cell_over_wavefront']:.1f}x"
                              for mode in ("inference", "train") if f"ratio_{mode}" in b) + "."]
            if b.get("time_vs_patches"):
                L += ["", "| Patches | Wavefront steps | Cell-by-cell ms | Wavefront ms | CNN ms |", "|---|---|---|---|---|"]
                L += [f"| {t['patches']} | {t['wavefront_steps']} | {_f(t['grid_lstm_cell'], 2)} | "
                      f"{_f(t['grid_lstm_wavefront'], 2)} | {_f(t['eigen_cnn'], 2)} |" for t in b["time_vs_patches"]]
            if b.get("memory_vs_size"):
                L += ["", "Peak RSS of a training pass (MB; torch included) vs image size:", "",
                      "| Image | Wavefront Grid LSTM | CNN |", "|---|---|---|"]
                L += [f"| {t['width']}x{t['height']} | {_f(t['grid_lstm_wavefront']['peak_mem_mb'], 0)} | "
                      f"{_f(t['eigen_cnn']['peak_mem_mb'], 0)} |" for t in b["memory_vs_size"]]
    for p in figs:
        L += ["", f"![{p.stem}](figures/{Path(fig_dir).name}/{p.name}) *{p.stem.replace('_', ' ')}: RGB, ground "
                  "truth, each depth run median-scaled (one colour scale per row).*"]
    c = claims(metrics)
    if c:
        L += ["", "### Claims", ""] + c
    return "\n".join(L) + "\n"
