#!/usr/bin/env python3
"""Regenerate the marked tables of docs/results/*.md from the committed metrics files.

    python3 scripts/docs_results.py           # rewrite every generated block in place
    python3 scripts/docs_results.py --check   # exit 1 (listing them) if a block is out of date

A generated block sits between two marker comments in a docs/results page:

    <!-- BEGIN generated: <block> (scripts/docs_results.py; do not edit) -->
    ...
    <!-- END generated: <block> -->

Everything outside the markers is hand-written prose and is left byte for byte as it is. Each block
is rendered by one function below from files under `reports/metrics/` and `benchmarks/results/`
only, so a number in a block is never typed by hand. A block's first line names its source files,
each keyed by the commit that last changed it and that commit's date (git log); a file with changes
not yet committed is named "not yet committed": commit the metrics first, then run this script.

Standard library only; the output depends only on the files and the git history (idempotent).
Keys a block does not know (a new metric in a file) are ignored or, where a table lists a
record's metrics generically (splat's per-view metrics), get a column of their own.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "results"

BEGIN = re.compile(r"<!-- BEGIN generated: (?P<name>[\w.]+) \(scripts/docs_results\.py; do not edit\) -->\n")
END = "<!-- END generated: {name} -->"


# ----------------------------------------------------------------------------------------- helpers

def load(rel: str, root: Path = ROOT):
    return json.loads((root / rel).read_text())


def provenance(rels: list[str], root: Path = ROOT) -> str:
    """`path` (commit, date) for each source file: the commit that last changed it, from git log."""
    parts = []
    for rel in rels:
        parts.append(f"`{rel}` ({source_key(rel, root)})")
    return "Source: " + ", ".join(parts) + "."


def source_key(rel: str, root: Path = ROOT) -> str:
    """'commit abc1234, 2026-12-21' for a committed file; 'not yet committed' for one with changes."""
    try:
        dirty = subprocess.run(["git", "status", "--porcelain", "--", rel], cwd=root, capture_output=True,
                               text=True, check=True).stdout.strip()
        log = subprocess.run(["git", "log", "-1", "--format=%H %ad", "--date=short", "--", rel], cwd=root,
                             capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "no git history"
    if dirty or not log:
        return "not yet committed"
    commit, date = log.split()
    return f"commit {commit[:7]}, {date}"


def fmt(x, digits: int = 3) -> str:
    """A number as shown in the docs: fixed decimals; '-' for a missing or non-finite value."""
    if x is None or isinstance(x, (str, bool)):
        return "-" if x is None else str(x)
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        return "-"
    return f"{x:.{digits}f}"


def mm(x, digits: int = 2) -> str:
    """Metres shown in millimetres."""
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        return fmt(x)
    return fmt(1000.0 * x, digits)


def table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(out)


def mean(xs):
    xs = [x for x in xs if isinstance(x, (int, float)) and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else None


def dig(d, *keys):
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return None
        d = d[k]
    return d


# ------------------------------------------------------------------------------------------ poses

def poses_scenes(root):
    src = "reports/metrics/poses.json"
    d = load(src, root)
    rows = []
    for name, s in sorted(d.get("scenes", {}).items()):
        rows.append([name, f"{s.get('num_registered', '-')}/{s.get('num_images', '-')}",
                     fmt(s.get("auc@5")), fmt(s.get("auc@10")), fmt(s.get("auc@20")),
                     mm(s.get("center_err_median_m")), fmt(s.get("reproj_err_px"), 2),
                     fmt(s.get("sec_per_image"), 2), fmt(dig(s, "uncalibrated", "auc@5"))])
    return [src], table(["scene", "registered", "AUC@5", "AUC@10", "AUC@20", "centre error median (mm)",
                         "reprojection (px)", "s / image", "uncalibrated AUC@5"], rows)


def poses_bench(root):
    srcs = sorted(str(p.relative_to(root)) for p in (root / "benchmarks/results/poses").glob("*.json"))
    rows = []
    for rel in srcs:
        for scene, r in sorted(load(rel, root).items()):
            rows.append([scene, fmt(dig(r, "plain", "auc@5")), fmt(dig(r, "ours", "auc@5")),
                         fmt(dig(r, "ours", "uncalibrated", "auc@5")),
                         fmt(dig(r, "time_ratio", "calibrated"), 2) + "x", fmt(dig(r, "time_ratio", "stage"), 2) + "x"])
    return srcs, table(["scene", "bare pycolmap AUC@5", "stage AUC@5 (GT K)", "uncalibrated AUC@5",
                        "stage time / bare (GT K run)", "both runs / bare"], rows)


# ------------------------------------------------------------------------------------- volumetric

VOL = "reports/metrics/volumetric.json"


def volumetric_runs(root):
    d = load(VOL, root)
    rows = []
    for name, r in d.get("runs", {}).items():
        rows.append([name, r.get("model", "-"), r.get("loss", "-"), r.get("input", "-"), r.get("output", "-"),
                     fmt(r.get("steps")), fmt(r.get("f1@calibrated")), fmt(r.get("iou@calibrated")),
                     fmt(r.get("f1@0.5")), fmt(r.get("f1_unknown@calibrated")), fmt(r.get("best_f1_test")),
                     fmt(r.get("seconds"), 0)])
    for group, label in (("baselines", "render"), ("baselines_scan", "scan")):
        for name, r in d.get(group, {}).items():
            rows.append([f"baseline: {name}", "-", "-", label, "voxel", "-", fmt(r.get("f1@calibrated")),
                         fmt(r.get("iou@calibrated")), fmt(r.get("f1@0.5")), fmt(r.get("f1_unknown@calibrated")),
                         fmt(r.get("best_f1_test")), "-"])
    return [VOL], table(["run", "model", "loss", "input", "output", "steps", "F1@calibrated", "IoU@calibrated",
                         "F1@0.5", "F1 unknown@calibrated", "best F1 (test sweep)", "train s"], rows)


def volumetric_points(root):
    d = load(VOL, root)
    rows = []
    for name, r in d.get("runs", {}).items():
        if r.get("output") != "points":
            continue
        dcd = sorted(k for k in r if k.startswith("dcd@"))
        fs = sorted(k for k in r if k.startswith("fscore@"))
        rows.append([name, r.get("loss", "-"), fmt(r.get("steps")), fmt(r.get("chamfer"), 4), fmt(r.get("emd"), 4),
                     ", ".join(f"{k} {fmt(r[k])}" for k in dcd) or "-",
                     ", ".join(f"{k} {fmt(r[k])}" for k in fs) or "-", fmt(r.get("f1@calibrated"))])
    return [VOL], table(["run", "loss", "steps", "Chamfer", "EMD", "DCD", "F-score", "voxel F1"], rows)


def volumetric_real(root):
    d = load(VOL, root)
    rt = d.get("real_trees", {})
    rows = []
    runs = rt.get("runs", {})
    for name in runs:
        r = runs[name] if isinstance(runs, dict) else dig(d, "runs", name) or {}
        rows.append([name, fmt(r.get("f1@calibrated")), fmt(r.get("iou@calibrated")), fmt(r.get("best_f1_test"))])
    for name, r in rt.get("baselines", {}).items():
        rows.append([f"baseline: {name}", fmt(r.get("f1@calibrated")), fmt(r.get("iou@calibrated")),
                     fmt(r.get("best_f1_test"))])
    head = (f"{fmt(rt.get('n_samples'))} samples of {fmt(rt.get('n_scans'))} AdTree scans; threshold from the "
            f"{rt.get('threshold_from', '-')}; share of the target the input shows {fmt(rt.get('skeleton_seen_share'))}.\n\n")
    return [VOL], head + table(["run", "F1@calibrated", "IoU@calibrated", "best F1 (test sweep)"], rows)


def volumetric_occlusion(root):
    d = load(VOL, root)
    oc = d.get("occlusion", {})
    edges = oc.get("edges", [])
    cols = [f"{fmt(edges[i], 2)}-{fmt(edges[i + 1], 2)}" for i in range(len(edges) - 1)]
    rows = [[name] + [fmt(v) for v in vals] for name, vals in oc.get("runs", {}).items()]
    return [VOL], table(["run (F1@calibrated) \\ share of skeleton hidden"] + cols, rows) + \
        f"\n\nSamples per third: {', '.join(fmt(n) for n in oc.get('n', []))}."


def volumetric_difficulty(root):
    d = load(VOL, root).get("difficulty", {})
    keys = ["grid", "n_train", "n_val", "n_test", "skeleton_seen_share", "test_skeleton_seen_share",
            "foliage_share_of_input", "unknown_share", "target_share", "scan_points_mean",
            "scan_occupied_target_voxels_mean", "scan_seen_share"]
    rows = [[k, fmt(d[k], 3 if isinstance(d[k], float) and d[k] < 10 else 0)] for k in keys if k in d]
    for sp, v in sorted((d.get("skeleton_seen_share_by_species") or {}).items()):
        rows.append([f"skeleton_seen_share ({sp})", fmt(v)])
    return [VOL], table(["quantity", "value"], rows)


# -------------------------------------------------------------------------------------------- mvs

MVS = "reports/metrics/mvs.json"


def mvs_main(root):
    d = load(MVS, root)
    rows = []
    for name, r in d.items():
        if not isinstance(r, dict) or "overall" not in r:
            continue
        cuts = r.get("by_cut", {})
        rows.append([name, fmt(dig(r, "train", "steps")), mm(r.get("acc")), mm(r.get("comp")), mm(r.get("overall")),
                     mm(dig(cuts, "20mm", "overall")), mm(dig(cuts, "100mm", "overall")), fmt(r.get("fscore")),
                     mm(r.get("mae"), 1), fmt(r.get("abs_rel")), fmt(r.get("peak_mem_mb"), 0),
                     fmt(r.get("sec_per_view"), 2), fmt(dig(r, "train", "seconds"), 0)])
    return [MVS], table(["run", "steps", "acc (mm)", "comp (mm)", "overall (mm)", "overall @20 mm cut",
                         "overall @100 mm cut", "F-score", "depth MAE (mm)", "AbsRel", "peak mem (MB)",
                         "s / view", "train s"], rows)


def mvs_real(root):
    d = load(MVS, root)
    scenes = sorted({s for r in d.values() if isinstance(r, dict) for s, v in r.get("scenes", {}).items()
                     if isinstance(v, dict) and "pixel_footprint_m" in v})
    rows = []
    for name, r in d.items():
        if not isinstance(r, dict) or "scenes" not in r:
            continue
        row = [name]
        for s in scenes:
            v = r["scenes"].get(s, {})
            row.append(f"{mm(v.get('overall'), 1)} / {fmt(v.get('fscore'), 2)}")
        st = r["scenes"].get("cones", {})
        row.append(f"{fmt(st.get('epe'), 2)} / {fmt(st.get('bad_2'), 2)}")
        rows.append(row)
    return [MVS], table(["run"] + [f"{s} overall (mm) / F" for s in scenes] + ["cones stereo EPE (px) / bad-2"], rows)


def mvs_full_res(root):
    d = load(MVS, root)
    rows = []
    for name, r in d.items():
        if not isinstance(r, dict):
            continue
        if "bench" in r and name in ("mvsnet", "casmvsnet"):
            b = r["bench"]
            rows.append([name, f"{b.get('width')}x{b.get('height')}", fmt(r.get("forward_mem_mb"), 0),
                         fmt(r.get("peak_mem_mb"), 0), fmt(r.get("sec_per_view"), 2)])
        if "full_res_bench" in r:
            f = r["full_res_bench"]
            rows.append([f"{name} (cost volume at full resolution)", "same", fmt(f.get("forward_mem_mb"), 0),
                         fmt(f.get("peak_mem_mb"), 0), fmt(f.get("sec_per_view"), 2)])
    return [MVS], table(["model", "image", "forward mem (MB)", "peak mem (MB)", "s / view"], rows)


def _schedule_row(rel, s, root):
    pts = s.get("points", [])
    last = pts[-1] if pts else {}
    opts = s.get("options_changed") or {}
    return [f"`{Path(rel).stem}`", s.get("run", "-"), fmt(s.get("steps")), fmt(s.get("batch_size")), f"{s.get('lr')}",
            s.get("lr_schedule", "-"), ", ".join(f"{k}={v}" for k, v in opts.items()) or "-",
            " / ".join(mm(p.get("overall")) for p in pts), mm(last.get("overall")),
            mm(dig(s, "baseline", "overall")), fmt(s.get("sec_per_step"), 2), fmt(s.get("threads")),
            source_key(rel, root)]


def mvs_schedule(root):
    srcs = sorted(str(p.relative_to(root)) for p in (root / "benchmarks/results/mvs_schedule").glob("*.json")
                  if p.stem != "refine_ablation")
    rows = [_schedule_row(rel, load(rel, root), root) for rel in srcs]
    return ["benchmarks/results/mvs_schedule/*.json"], table(
            ["file", "run", "steps", "batch", "lr", "schedule", "options changed", "test overall at each point (mm)",
             "final overall (mm)", "plane sweep (mm)", "s / step", "threads", "measured"], rows)


def mvs_steps(root):
    srcs = sorted(str(p.relative_to(root)) for p in (root / "benchmarks/results/mvs_steps").glob("*.json"))
    rows = []
    for rel in srcs:
        s = load(rel, root)
        rows.append([s.get("run", "-"), fmt(s.get("steps")), fmt(s.get("every")), f"{s.get('lr')}", s.get("lr_schedule", "-"),
                     " / ".join(f"{p.get('step')}: {mm(p.get('overall'))}" for p in s.get("points", [])),
                     mm(dig(s, "baseline", "overall")), fmt(s.get("crossing_step")), source_key(rel, root)])
    return ["benchmarks/results/mvs_steps/*.json"], table(
        ["run", "steps", "every", "lr", "schedule", "step: test overall (mm)", "plane sweep (mm)",
         "first step below it", "measured"], rows)


def mvs_refine(root):
    src = "benchmarks/results/mvs_schedule/refine_ablation.json"
    d = load(src, root)
    rows = []
    for name, r in d.get("runs", {}).items():
        rows.append([name, str(r.get("refine")), fmt(r.get("steps")), "exact" if r.get("exact") else "approximate",
                     mm(dig(r, "with", "overall")), mm(dig(r, "without", "overall")),
                     mm(dig(r, "with", "mae"), 1), mm(dig(r, "without", "mae"), 1)])
    return [src], table(["run", "refinement", "steps", "ablation", "overall with (mm)", "overall without (mm)",
                         "depth MAE with (mm)", "depth MAE without (mm)"], rows)


def mvs_memory_d(root):
    srcs = sorted(str(p.relative_to(root)) for p in (root / "benchmarks/results/mvs_memory_d").glob("*.json"))
    rows = []
    for rel in sorted(srcs, key=lambda r: load(r, root).get("width", 0)):
        d = load(rel, root)
        by_model: dict[str, list] = {}
        for r in d.get("rows", []):
            by_model.setdefault(r["model"], []).append(r)
        for model, rs in by_model.items():
            rs.sort(key=lambda r: r["D"])
            rows.append([f"{d.get('width')}x{d.get('height')}", model,
                         " / ".join(str(r["D"]) for r in rs),
                         " / ".join(fmt(r.get("forward_mem_mb"), 0) for r in rs),
                         fmt(rs[-1]["forward_mem_mb"] / rs[0]["forward_mem_mb"], 2) + "x",
                         " / ".join(fmt(r.get("cpu_sec_per_view"), 2) for r in rs)])
    return srcs, table(["image", "model", "D", "forward mem (MB)", "largest / smallest D", "CPU s / view"], rows)


# ------------------------------------------------------------------------------------- mono_depth

MONO = "reports/metrics/mono_depth.json"


def _ms(r, *path):
    return dig(r, *path, "median_scaled", "abs_rel")


def mono_depth_depth(root):
    d = load(MONO, root)
    runs = {k: v for k, v in d.items() if isinstance(v, dict) and "median_scaled" in v and "real" in v}
    real = sorted({f for r in runs.values() for f in r.get("real", {})})
    rows, groups = [], {}
    for name, r in runs.items():
        rows.append([name, fmt(r.get("seed")), fmt(r.get("steps")), r.get("loss", "-"), fmt(_ms(r))]
                    + [fmt(_ms(r, "real", f)) for f in real] + [fmt(_ms(r, "tabletop")), fmt(r.get("abs_rel"))])
        groups.setdefault(r.get("replicate_of", name), []).append(r)
    for base, rs in groups.items():
        if len(rs) > 1:
            rows.append([f"**{base}: mean of {len(rs)} seeds**", "-", "-", "-", fmt(mean([_ms(r) for r in rs]))]
                        + [fmt(mean([_ms(r, "real", f) for r in rs])) for f in real]
                        + [fmt(mean([_ms(r, "tabletop") for r in rs])), fmt(mean([r.get("abs_rel") for r in rs]))])
    for name, r in d.get("baselines", {}).items():
        rows.append([f"baseline: {name}", "-", "-", "-", fmt(_ms(r))] + [fmt(_ms(r, "real", f)) for f in real]
                    + [fmt(_ms(r, "tabletop")), fmt(r.get("abs_rel"))])
    return [MONO], table(["run", "seed", "steps", "loss", "room test (median-scaled AbsRel)"]
                         + [f"{f} (median-scaled)" for f in real] + ["tabletop test (median-scaled)", "room test (raw AbsRel)"], rows)


def mono_depth_cost(root):
    d = load(MONO, root)
    rows = []
    for name, r in d.items():
        if isinstance(r, dict) and "ms_per_sample" in r and "median_scaled" in r:
            rows.append([name, fmt(r.get("parameters")), fmt(r.get("ms_per_sample"), 2), fmt(r.get("peak_mem_mb"), 0)])
    return [MONO], table(["run", "parameters", "ms / sample (inference)", "peak mem (MB)"], rows)


def mono_depth_digits(root):
    d = load(MONO, root)
    rows = [[n, "digits", fmt(r.get("steps")), fmt(r.get("parameters")), fmt(r.get("acc"))]
            for n, r in d.get("digits", {}).items()]
    rows += [[n, "15-digit addition", fmt(r.get("steps")), fmt(r.get("parameters")), fmt(r.get("digit_acc"))]
             for n, r in d.get("addition", {}).items()]
    return [MONO], table(["run", "task", "steps", "parameters", "test accuracy (digit accuracy for addition)"], rows)


def mono_depth_bench(root):
    src = "benchmarks/results/mono_depth.json"
    d = load(src, root)
    st = d.get("settings", {})
    rows = []
    for model, r in d.get("equal_size", {}).items():
        rows.append([model, fmt(dig(r, "inference", "cpu_ms_per_sample_best"), 2), fmt(dig(r, "train", "cpu_ms_per_sample_best"), 2),
                     fmt(dig(r, "inference", "pass_mem_mb"), 0), fmt(dig(r, "train", "pass_mem_mb"), 0)])
    ratios = [[k, fmt(d.get("ratio_inference", {}).get(k), 2) + "x", fmt(d.get("ratio_train", {}).get(k), 2) + "x"]
              for k in d.get("ratio_inference", {})]
    return [src], (f"{st.get('width')}x{st.get('height')}, batch {st.get('batch')}, {st.get('threads')} thread, best of "
                   f"{st.get('runs')} runs, CPU time.\n\n"
                   + table(["model", "inference CPU ms / sample", "training pass CPU ms / sample",
                            "inference pass mem (MB)", "training pass mem (MB)"], rows)
                   + "\n\n" + table(["ratio", "inference", "training pass"], ratios))


# ------------------------------------------------------------------------------------------ splat

SPLAT = "reports/metrics/splat.json"
SPLAT_ORDER = ["psnr", "ssim", "lpips", "lpips_vgg", "lpips_alex", "abs_rel", "delta1", "miou", "macc",
               "pose_auc5", "pose_auc10", "pose_auc20"]
SPLAT_SKIP = {"episodes_views"}


def splat_views(root):
    d = load(SPLAT, root)
    runs = {k: v for k, v in d.items() if isinstance(v, dict) and isinstance(v.get("views"), dict)}
    keys = {k for r in runs.values() for v in r["views"].values() if isinstance(v, dict) for k, x in v.items()
            if isinstance(x, (int, float)) and not isinstance(x, bool) and k not in SPLAT_SKIP}
    cols = [k for k in SPLAT_ORDER if k in keys] + sorted(keys - set(SPLAT_ORDER))
    counts = sorted({int(n) for r in runs.values() for n in r["views"]})
    rows = []
    for n in counts:
        for name, r in runs.items():
            v = r["views"].get(str(n))
            if isinstance(v, dict):
                rows.append([str(n), name] + [fmt(v.get(k), 2 if k == "psnr" else 3) for k in cols])
    return [SPLAT], table(["context views", "run"] + cols, rows)


def splat_runs(root):
    d = load(SPLAT, root)
    rows = []
    for name, r in d.items():
        if not isinstance(r, dict) or "model" not in r:
            continue
        rows.append([name, r.get("model", "-"), fmt(r.get("steps")), fmt(r.get("trainable_share")),
                     fmt(dig(r, "probe", "before")), fmt(dig(r, "probe", "after")), fmt(r.get("ms_per_scene"), 0),
                     fmt(r.get("peak_mem_mb"), 0)])
    return [SPLAT], table(["run", "model", "steps", "trainable share", "probe mIoU before", "probe mIoU after",
                           "ms / scene", "peak mem (MB)"], rows)


def splat_real(root):
    d = load(SPLAT, root)
    real = {k: v for k, v in sorted(d.get("real", {}).items()) if isinstance(v, dict)}
    keys = {k for r in real.values() for k, x in r.items()
            if isinstance(x, (int, float)) and not isinstance(x, bool) and k != "context_views"}
    cols = [k for k in SPLAT_ORDER if k in keys] + sorted(keys - set(SPLAT_ORDER))
    rows = [[s, r.get("run", "-"), fmt(r.get("context_views"))] + [fmt(r.get(k), 2 if k == "psnr" else 3) for k in cols]
            for s, r in real.items()]
    return [SPLAT], table(["scene", "run", "context views"] + cols, rows)


# --------------------------------------------------------------------------------- shared pieces

def render_bench(root):
    src = "benchmarks/results/render.json"
    d = load(src, root)
    rows = [[fmt(r.get("n")), f"{r.get('size')}x{r.get('size')}", r.get("mode", "-"), fmt(r.get("ms"), 0),
             fmt(r.get("peak_rss_mb"), 0), fmt(r.get("coverage"), 2)] for r in d.get("rows", [])]
    return [src], f"{d.get('threads')} thread, {d.get('runs')} runs per row.\n\n" + table(
        ["Gaussians", "image", "pass", "ms / view", "peak RSS (MB)", "pixel coverage"], rows)


def multi_workers(root):
    src = "benchmarks/results/multi_workers.json"
    d = load(src, root)
    rows = [[fmt(r.get("workers")), fmt(r.get("wall_s"), 1)] for r in d.get("runs", [])]
    return [src], (f"Tiny pipeline of {', '.join(d.get('families', []))} on {d.get('cpu_count')} CPU cores "
                   f"(1-minute load average at the end {fmt(d.get('load_avg_1m_at_end'), 1)}).\n\n"
                   + table(["workers", "wall s"], rows))


BLOCKS = {
    "poses.scenes": poses_scenes, "poses.bench": poses_bench,
    "volumetric.runs": volumetric_runs, "volumetric.points": volumetric_points, "volumetric.real": volumetric_real,
    "volumetric.occlusion": volumetric_occlusion, "volumetric.difficulty": volumetric_difficulty,
    "mvs.main": mvs_main, "mvs.real": mvs_real, "mvs.full_res": mvs_full_res, "mvs.schedule": mvs_schedule,
    "mvs.steps": mvs_steps, "mvs.refine": mvs_refine, "mvs.memory_d": mvs_memory_d,
    "mono_depth.depth": mono_depth_depth, "mono_depth.cost": mono_depth_cost,
    "mono_depth.digits": mono_depth_digits, "mono_depth.bench": mono_depth_bench,
    "splat.views": splat_views, "splat.runs": splat_runs, "splat.real": splat_real,
    "pipeline.render": render_bench, "pipeline.multi_workers": multi_workers,
}


def render_block(name: str, root: Path = ROOT) -> str:
    """The text between a block's markers (without them), ending in a newline."""
    srcs, body = BLOCKS[name](root)
    return provenance(srcs, root) + "\n\n" + body + "\n"


def regenerate(text: str, root: Path = ROOT) -> str:
    """`text` with every generated block re-rendered; prose outside the markers unchanged."""
    out, pos = [], 0
    for m in BEGIN.finditer(text):
        if m.start() < pos:
            continue
        name = m["name"]
        if name not in BLOCKS:
            raise SystemExit(f"unknown generated block {name!r}; known: {', '.join(sorted(BLOCKS))}")
        end = text.find(END.format(name=name), m.end())
        if end < 0:
            raise SystemExit(f"generated block {name!r} has no end marker")
        out.append(text[pos:m.end()])
        out.append(render_block(name, root))
        pos = end
    out.append(text[pos:])
    return "".join(out)


def blocks_in(text: str) -> dict[str, str]:
    """name -> the text now between the markers of each block in `text`."""
    found = {}
    for m in BEGIN.finditer(text):
        end = text.find(END.format(name=m["name"]), m.end())
        found[m["name"]] = text[m.end():end]
    return found


def pages(root: Path = ROOT) -> list[Path]:
    return sorted((root / "docs" / "results").glob("*.md"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a generated block is out of date")
    args = ap.parse_args(argv)
    stale = []
    for page in pages():
        old = page.read_text()
        new = regenerate(old)
        if new != old:
            stale.append(page)
            if not args.check:
                page.write_text(new)
    for rel in sorted({s for page in pages() for n in blocks_in(page.read_text()) for s in BLOCKS[n](ROOT)[0]}):
        if "*" not in rel and source_key(rel) == "not yet committed":
            print(f"note: {rel} is not yet committed; commit it, then rerun to key its tables by commit", file=sys.stderr)
    for page in stale:
        print(f"{'out of date' if args.check else 'updated'}: {page.relative_to(ROOT)}")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
