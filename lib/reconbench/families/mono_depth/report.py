"""The mono-depth section of the report (seed 001): digits, addition, depth tables, cost, claims."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from reconbench.tables import Markup, bold_if_unequal, esc, fmt, md_table, published

KEYS = ("abs_rel", "sq_rel", "rmse", "rmse_log", "log10", "delta1", "delta2", "delta3")
HEAD = ["AbsRel", "SqRel", "RMSE", "RMSE-log", "log10", "δ<1.25", "δ<1.25²", "δ<1.25³"]


def _vals(m: dict) -> list:
    return [m.get(k) for k in KEYS]


def depth_runs(metrics: dict) -> list[str]:
    return sorted(r for r, m in metrics.items() if isinstance(m, dict) and "abs_rel" in m)


def replicates(metrics: dict) -> dict[str, list[str]]:
    """Depth runs grouped by `replicate_of` (same model, options and loss; other training seeds):
    first run -> every run of the group, for the groups with more than one run."""
    groups: dict[str, list[str]] = {}
    for r in depth_runs(metrics):
        groups.setdefault(metrics[r].get("replicate_of") or r, []).append(r)
    return {g: rs for g, rs in groups.items() if len(rs) > 1}


def _ms_abs_rel(m: dict, frame: str | None = None) -> float | None:
    """Median-scaled AbsRel of a run's (or baseline's) metrics: the room test frames, or one real frame."""
    m = m.get("real", {}).get(frame, {}) if frame is not None else m
    return m.get("median_scaled", {}).get("abs_rel")


def flip_note(metrics: dict, runs: list[str]) -> str:
    """The depth table's sentence on test-time flip averaging: which runs predict with it (eval.flip_average)."""
    on = [r for r in runs if metrics[r].get("flip_average")]
    if not on:
        return " No test-time flip averaging."
    which = "Every depth run" if len(on) == len(runs) else "The runs " + ", ".join(esc(r) for r in on)
    return (f" {which} predicts with flip averaging (`eval.flip_average`): the geometric mean of a frame's depth "
            "and the mirrored depth of its mirror image; the baselines are mirror-symmetric.")


DETAIL_MAX_FRAMES = 3   # a real source with at most this many frames is also listed frame by frame


def detail_frames(m: dict) -> list[str]:
    """The real frames of a run's (or baseline's) metrics listed one by one: those of the small sources
    (every frame when the metrics predate the per-source table)."""
    real = sorted(m.get("real", {}))
    if "sources" not in m:
        return real
    keep = {s for src in m["sources"].values() if src["frames"] <= DETAIL_MAX_FRAMES for s in src["scenes"]}
    return [f for f in real if f in keep]


def source_groups(metrics: dict) -> list[tuple[str, list[str]]]:
    """(label, runs) per depth model group (a replicate group or a single run) and per baseline."""
    reps = replicates(metrics)
    groups = []
    for r in depth_runs(metrics):
        if (metrics[r].get("replicate_of") or r) == r:
            groups.append((r, reps.get(r, [r])))
    return groups


def source_rows(metrics: dict) -> list[list]:
    """Per real source and model group: frames, the seed-mean per-image median-scaled AbsRel with its 95%
    bootstrap interval over frames (of the per-frame seed means), the seeds' range, pooled AbsRel, SI-log, δ1."""
    from reconbench.metrics.stats import bootstrap_ci

    bl = metrics.get("baselines", {})
    entries = [(g, [metrics[r] for r in rs]) for g, rs in source_groups(metrics)]
    entries += [(name, [bl[name]]) for name in ("constant_median", "layout_prior") if name in bl]
    sources = sorted({s for _, ms in entries for m in ms for s in m.get("sources", {})})
    rows = []
    for src in sources:
        for label, ms in entries:
            per = [m["sources"][src] for m in ms if src in m.get("sources", {})]
            if not per or len({len(p["frame_median_scaled_abs_rel"]) for p in per}) != 1:
                continue
            frame_means = np.mean([p["frame_median_scaled_abs_rel"] for p in per], axis=0)
            lo, hi = bootstrap_ci(frame_means)
            seed_vals = [p["per_image_median_scaled"]["abs_rel"] for p in per]
            spread = f"{min(seed_vals):.3f}-{max(seed_vals):.3f}" if len(per) > 1 else "-"
            proto = f" (NYU protocol: {per[0]['nyu_protocol_frames']})" if per[0]["nyu_protocol_frames"] else ""
            trained = metrics.get("real_sources_trained_frames", {}).get(src)
            if trained:
                proto += f" (held out; {trained} other frames trained on)"
            rows.append([f"{src}{proto}", label, per[0]["frames"], len(per), float(frame_means.mean()),
                         Markup(f"{lo:.3f}-{hi:.3f}"), Markup(spread),
                         float(np.mean([p["pooled_median_scaled"]["abs_rel"] for p in per])),
                         float(np.mean([p["per_image"]["si_log"] for p in per])),
                         float(np.mean([p["per_image_median_scaled"]["delta1"] for p in per])),
                         float(np.mean([p["per_image"]["abs_rel"] for p in per]))])
    return rows


def source_claims(metrics: dict, min_frames: int = 10) -> list[str]:
    """For each real source of at least `min_frames` frames: does the best model group beat the constant and
    the layout prior by the issue's bar (15% below the constant, below the prior, the interval excluding both)?"""
    from reconbench.metrics.stats import bootstrap_ci

    bl = metrics.get("baselines", {})
    out = []
    for src in sorted({s for r in depth_runs(metrics) for s in metrics[r].get("sources", {})}):
        base = {k: bl.get(k, {}).get("sources", {}).get(src) for k in ("constant_median", "layout_prior")}
        if any(v is None for v in base.values()) or base["constant_median"]["frames"] < min_frames:
            continue
        best = None
        for g, rs in source_groups(metrics):
            per = [metrics[r]["sources"][src] for r in rs if src in metrics[r].get("sources", {})]
            if not per:
                continue
            fm = np.mean([p["frame_median_scaled_abs_rel"] for p in per], axis=0)
            if best is None or fm.mean() < best[1].mean():
                best = (g, fm, len(per), metrics[rs[0]].get("steps"))
        if best is None:
            continue
        g, fm, n_seeds, steps = best
        lo, hi = bootstrap_ci(fm)
        c = base["constant_median"]["per_image_median_scaled"]["abs_rel"]
        p = base["layout_prior"]["per_image_median_scaled"]["abs_rel"]
        below = 1 - fm.mean() / c
        holds = below >= 0.15 and fm.mean() < p and hi < min(c, p)
        trained = metrics.get("real_sources_trained_frames", {}).get(src)
        held = (f"held out of training, {trained} other frames of it trained on" if trained
                else "never trained on")
        out.append(f"- Real source {esc(src)} ({len(fm)} frames, {held}): the best model, {esc(g)} "
                   f"({n_seeds} seed(s), {steps} steps), median-scaled AbsRel {fm.mean():.3f} (95% interval "
                   f"{lo:.3f}-{hi:.3f}) vs the constant {c:.3f} ({100 * below:.0f}% below it) and the layout prior "
                   f"{p:.3f}; at least 15% below the constant, below the prior, interval excluding both: "
                   f"**{'holds' if holds else 'does not hold'}**.")
    return out


def seed_spread(metrics: dict) -> list[list]:
    """Rows [group, split/frame, seeds, mean, min, max, constant, layout prior] of median-scaled AbsRel over
    each replicate group: the room test frames and every real frame (None where a baseline is missing)."""
    bl = metrics.get("baselines", {})
    base, prior = bl.get("constant_median", {}), bl.get("layout_prior", {})
    rows = []
    for g, rs in sorted(replicates(metrics).items()):
        for label, frame in [("room test", None)] + [(f, f) for f in detail_frames(metrics[g])]:
            vals = np.array([_ms_abs_rel(metrics[r], frame) for r in rs], dtype=float)
            seeds = ", ".join(str(metrics[r].get("seed")) for r in rs)
            rows.append([g, label, seeds, vals.mean(), vals.min(), vals.max(), _ms_abs_rel(base, frame),
                         _ms_abs_rel(prior, frame)])
    return rows


def addition_claim(add: dict) -> list[str]:
    """The seed's "the Grid LSTM beats a stacked LSTM at addition", over the training seeds of each model,
    with chance (0.1 per digit) and the spread of the seeds."""
    by: dict[str, list[float]] = {}
    for r, m in sorted(add.items()):
        by.setdefault(m["model"], []).append(m["digit_acc"])
    if "grid_lstm_addition" not in by or "stacked_lstm" not in by:
        return []
    g, s = by["grid_lstm_addition"], by["stacked_lstm"]
    digits = next(iter(add.values())).get("digits")
    gm, sm = float(np.mean(g)), float(np.mean(s))
    apart = min(g) > max(s) or min(s) > max(g)
    verdict = ("the Grid LSTM is better" if gm > sm else "the stacked LSTM is better") + \
        (" (every seed)" if apart else " (the seeds overlap: no clear winner)")
    return [f"- Addition ({digits}-digit sums; the seed: 15), Grid LSTM vs stacked LSTM, digit accuracy over "
            f"{len(g)} and {len(s)} training seeds: {gm:.3f} ({min(g):.3f}-{max(g):.3f}) vs {sm:.3f} "
            f"({min(s):.3f}-{max(s):.3f}), chance 0.100: {verdict}; "
            f"{'at least one model leaves chance by far (> 0.5)' if max(gm, sm) > 0.5 else 'neither model passes 0.5'}."]


def pretrained_context_claim(metrics: dict, runs: list[str], reps: dict[str, list[str]]) -> list[str]:
    """The seed's question on equal features: Grid LSTM vs convolutional context over the same frozen VGG16
    maps (room test frames, median-scaled AbsRel, mean over the training seeds, with each seed's value)."""
    by_ctx: dict[str, list[str]] = {}
    for r in runs:
        m = metrics[r]
        if m["model"] == "pretrained_depth" and (m.get("replicate_of") or r) == r:
            by_ctx.setdefault(m.get("context"), reps.get(r, [r]))
    if "conv" not in by_ctx or "grid_lstm" not in by_ctx:
        return []
    vals = {c: [metrics[r]["median_scaled"]["abs_rel"] for r in rs] for c, rs in by_ctx.items()}
    g, c = float(np.mean(vals["grid_lstm"])), float(np.mean(vals["conv"]))
    steps = sorted({metrics[r]["steps"] for rs in by_ctx.values() for r in rs})
    each = lambda v: ", ".join(f"{x:.3f}" for x in v)  # noqa: E731
    out = [f"- Depth on equal frozen ImageNet VGG16 features, Grid LSTM vs convolutional context (room test "
           f"frames, median-scaled AbsRel, mean over {len(vals['grid_lstm'])} and {len(vals['conv'])} training "
           f"seeds, {'/'.join(map(str, steps))} steps each): {g:.3f} ({each(vals['grid_lstm'])}) vs {c:.3f} "
           f"({each(vals['conv'])}): {'the Grid LSTM context is better' if g < c else 'the convolutional context is better'}."]
    return out + paired_context_claims(metrics, by_ctx)


def paired_context_claims(metrics: dict, by_ctx: dict[str, list[str]], min_frames: int = 10) -> list[str]:
    """The same question on each real source of at least `min_frames` frames, with intervals: per frame the
    seed-mean median-scaled AbsRel of each context, the 95% bootstrap interval over frames of each mean and of the
    paired difference (Grid LSTM - conv); the verdict is "no difference measurable" when that interval holds 0."""
    from reconbench.metrics.stats import bootstrap_ci

    out = []
    srcs = set.intersection(*({s for r in by_ctx[c] for s in metrics[r].get("sources", {})} for c in ("grid_lstm", "conv")))
    for src in sorted(srcs):
        fm = {c: np.mean([metrics[r]["sources"][src]["frame_median_scaled_abs_rel"] for r in by_ctx[c]
                          if src in metrics[r].get("sources", {})], axis=0) for c in ("grid_lstm", "conv")}
        if len(fm["conv"]) < min_frames or len(fm["conv"]) != len(fm["grid_lstm"]):
            continue
        ci = {c: bootstrap_ci(v) for c, v in fm.items()}
        d = fm["grid_lstm"] - fm["conv"]
        lo, hi = bootstrap_ci(d)
        verdict = ("no difference measurable (the interval holds 0)" if lo <= 0 <= hi else
                   "the Grid LSTM context is better" if hi < 0 else "the convolutional context is better")
        trained = metrics.get("real_sources_trained_frames", {}).get(src)
        held = f"held out of training, {trained} other frames trained on" if trained else "never trained on"
        out.append(f"- The same on the real source {esc(src)} ({len(d)} frames, {held}; 95% bootstrap intervals "
                   f"over frames): Grid LSTM {fm['grid_lstm'].mean():.3f} ({ci['grid_lstm'][0]:.3f}-"
                   f"{ci['grid_lstm'][1]:.3f}) vs conv {fm['conv'].mean():.3f} ({ci['conv'][0]:.3f}-{ci['conv'][1]:.3f}), "
                   f"paired difference {d.mean():+.3f} ({lo:+.3f} to {hi:+.3f}): {verdict}.")
    return out


def claims(metrics: dict) -> list[str]:
    """The issue's claims, each answered with numbers from these metrics (run and frame names escaped)."""
    out = []
    dig = metrics.get("digits", {})
    by = {}
    for r, m in sorted(dig.items(), key=lambda kv: (len(kv[0]), kv[0])):  # the plainest run name of each model
        by.setdefault(m["model"], (r, m))
    if "grid_lstm_digits" in by and "lenet" in by:
        (gr, g), (cr, c) = by["grid_lstm_digits"], by["lenet"]
        out.append(f"- Grid LSTM reaches the CNN's digit accuracy: {esc(gr)} {g['acc']:.3f} vs {esc(cr)} "
                   f"{c['acc']:.3f} ({'holds' if g['acc'] >= c['acc'] - 0.005 else 'does not hold'} within 0.5 points).")
        grid_runs = {r: m for r, m in dig.items() if m["model"] == "grid_lstm_digits"}
        for key, what in (("priority", "priority dimensions add nothing"),
                          ("parallel", "sequential beats parallel directions")):
            alt = [r for r in grid_runs if key in r]
            if alt:
                a, base = grid_runs[alt[0]]["acc"], grid_runs[gr]["acc"]
                verdict = (abs(a - base) <= 0.01) if key == "priority" else (base > a)
                pa, pb = grid_runs[gr].get("parameters"), grid_runs[alt[0]].get("parameters")
                params = f"; {pa:,} vs {pb:,} parameters" if pa and pb else ""
                out.append(f"- {what} (seed): {esc(gr)} {base:.3f} vs {esc(alt[0])} {a:.3f} "
                           f"({'holds' if verdict else 'does not hold'} here{params}).")
        dirs = sorted((r, m["acc"]) for r, m in grid_runs.items() if "dir" in r)
        if dirs:
            out.append("- Directions (digits): " + ", ".join(f"{esc(r)} {a:.3f}" for r, a in dirs)
                       + f", {esc(gr)} (4) {grid_runs[gr]['acc']:.3f}.")
    runs = depth_runs(metrics)
    reps = replicates(metrics)
    grid = [r for r in runs if metrics[r]["model"] == "grid_lstm_depth"]
    cnn = [r for r in runs if metrics[r]["model"] == "eigen"]
    if grid and cnn:
        g, c = metrics[grid[0]], metrics[cnn[0]]
        ratio = g["ms_per_sample"] / c["ms_per_sample"] if c.get("ms_per_sample") else float("nan")
        out.append(f"- Grid LSTM 10x slower than the CNN (seed, GPU): here {ratio:.1f}x on the CPU at "
                   f"{g['bench']['width']}x{g['bench']['height']} (inference, {g['ms_per_sample']:.2f} vs "
                   f"{c['ms_per_sample']:.2f} ms per sample).")
        grid_reps, cnn_reps = reps.get(grid[0], [grid[0]]), reps.get(cnn[0], [cnn[0]])
        gm = float(np.mean([metrics[r]["median_scaled"]["abs_rel"] for r in grid_reps]))
        cm = float(np.mean([metrics[r]["median_scaled"]["abs_rel"] for r in cnn_reps]))
        over = (f", mean over {len(grid_reps)} and {len(cnn_reps)} training seeds"
                if len(grid_reps) > 1 or len(cnn_reps) > 1 else "")
        out.append(f"- Depth, Grid LSTM vs CNN (room test frames, median-scaled AbsRel{over}): {gm:.3f} vs "
                   f"{cm:.3f}: {'the Grid LSTM is better' if gm < cm else 'the CNN is better'}.")
    out += addition_claim(metrics.get("addition", {}))
    out += pretrained_context_claim(metrics, runs, reps)
    out += source_claims(metrics)
    base = metrics.get("baselines", {}).get("constant_median", {})
    for g, label, seeds, mean, lo, hi, b, lp in seed_spread(metrics):
        if label != "room test" and b is not None:
            n = len(reps[g])
            k = sum(metrics[r]["real"][label]["median_scaled"]["abs_rel"] < b for r in reps[g])
            prior = (f"; the layout prior scores {lp:.3f}, which the mean "
                     f"{'beats' if mean < lp else 'does not beat'}") if lp is not None else ""
            out.append(f"- {esc(g)} over {n} training seeds on the real frame {esc(label)} "
                       f"(median-scaled AbsRel): mean {mean:.3f} (range {lo:.3f}-{hi:.3f}) vs the constant "
                       f"baseline {b:.3f}: {'beats it' if mean < b else 'does not beat it'} on average "
                       f"({k} of {n} seeds beat it){prior}.")
    for r in runs:
        real = metrics[r].get("real", {})
        wins = []
        for frame, m in sorted((f, real[f]) for f in detail_frames(metrics[r])):
            b = base.get("real", {}).get(frame, {}).get("median_scaled", {}).get("abs_rel")
            v = m["median_scaled"]["abs_rel"]
            if b is not None:
                wins.append(v < b)
                out.append(f"- {esc(r)} on the real frame {esc(frame)} (median-scaled AbsRel): {v:.3f} vs the "
                           f"constant baseline {b:.3f}: {'beats it' if v < b else 'does not beat it'}.")
        if wins:
            out.append(f"- {esc(r)} beats the constant baseline on every real frame: "
                       f"{'holds' if all(wins) else 'does not hold'} ({sum(wins)} of {len(wins)}).")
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
    ref = published(root)
    L = ["## Monocular depth: Grid LSTM vs CNN (seed 001)", "",
         "The seed's chapter 4 (depth) is empty apart from its NYU / Make3D reference tables, so the depth study "
         "below is this project's own: procedural indoor rooms and tabletops rendered at a CPU-sized resolution, "
         "split by scene, with the real NYU / SUN RGB-D frames as a test set never trained on. The LSTM cell runs "
         "the paper's h' = g_o·tanh(m') unless a run's options say `cell_output: seed` (h' = tanh(g_o·m'), as the "
         "seed writes it). Digits are scikit-learn's bundled 8x8 handwritten digits (1797 real images), not MNIST "
         "(no download here), shifted by up to 1 px (the seed's 0-4 px on 28 px, scaled). Steps in bold: the runs "
         "a table compares had unequal budgets.", ""]
    dig = metrics.get("digits", {})
    if dig:
        steps = bold_if_unequal({r: m.get("steps") for r, m in dig.items()})
        rows = [[r, m["model"], m["acc"], fmt(m.get("ms_per_sample"), nd=2), steps[r], m.get("parameters")]
                for r, m in sorted(dig.items())]
        g = ref.get("gridlstm_vs_cnn", {})
        if g:
            rows.append([Markup("*published (seed, MNIST 28x28):* Grid LSTM"), "", g["mnist_test_accuracy"]["gridlstm"],
                         f"{g['gpu_ms_per_sample']['gridlstm']} (GPU)", "", ""])
        L += ["### Digits (8x8, held-out test split)", "",
              *md_table(["Run", "Model", "Test accuracy", "ms/sample (CPU)", "Steps", "Parameters"], rows), ""]
    add = metrics.get("addition", {})
    if add:
        steps = bold_if_unequal({r: m.get("steps") for r, m in add.items()})
        nd = next(iter(add.values())).get("digits", 15)
        L += [f"### {nd}-digit addition (100 held-out sums{'' if nd == 15 else '; the seed: 15 digits'})", "",
              *md_table(["Run", "Model", "Digit accuracy", "Steps"],
                        [[r, m["model"], m["digit_acc"], steps[r]] for r, m in sorted(add.items())]), ""]
    runs = depth_runs(metrics)
    base = metrics.get("baselines", {}).get("constant_median")
    prior = metrics.get("baselines", {}).get("layout_prior")
    # every depth run and then each baseline present, with its metrics (a run may share a baseline's name)
    scored = [(r, metrics[r]) for r in runs] + [(k, v) for k, v in (("constant_median", base),
                                                                     ("layout_prior", prior)) if v]
    if runs:
        steps = bold_if_unequal({r: metrics[r].get("steps") for r in runs})
        rows = []
        for r in runs:
            m = metrics[r]
            rows.append([f"{r} [{m.get('loss')}]", "raw", steps[r], *_vals(m)])
            rows.append([f"{r} [{m.get('loss')}]", "median-scaled", steps[r], *_vals(m["median_scaled"])])
        if base:
            rows.append([f"constant {base['depth_m']:.2f} m (training median)", "raw", "", *_vals(base)])
            rows.append(["constant", "median-scaled", "", *_vals(base["median_scaled"])])
        if prior:
            rows.append(["layout prior (training median layout)", "raw", "", *_vals(prior)])
            rows.append(["layout prior", "median-scaled", "", *_vals(prior["median_scaled"])])
        nyu = ref.get("mono_depth_nyu_v2", {})
        for method, vals in (nyu.get("rows") or {}).items():
            rows.append([Markup(f"*published, NYU v2:* {esc(method)}"), "as published", "",
                         *_vals(dict(zip(nyu["metrics"], vals)))])
        L += ["### Depth, room test frames", "", "Per image, then the mean over images; metres. `raw` = absolute "
              "depth, `median-scaled` = pred·median(gt)/median(pred) per image. Loss per run in brackets. Two "
              "baselines that see no image: the constant (the training median depth everywhere) and the layout "
              "prior (one fixed depth map, the training frames' per-pixel median layout, each frame normalised by "
              "its median): what a model scores from the scene layout alone." + flip_note(metrics, runs), "",
              *md_table(["Run", "Scaling", "Steps", *HEAD], rows)]
        m3 = ref.get("mono_depth_make3d", {})
        if m3.get("rows"):
            L += ["", "Published on Make3D (the seed's second reference table; C1: ground truth below 70 m, C2: all "
                  "pixels). No Make3D data is available here, so no row of ours.", "",
                  *md_table(["Method", "AbsRel C1", "log10 C1", "RMSE C1", "AbsRel C2", "log10 C2", "RMSE C2"],
                            [[k, *v] for k, v in m3["rows"].items()])]
        srows = source_rows(metrics)
        if srows:
            L += ["", "### Depth by real RGB-D source (frames never trained on)", "",
                  "Every ingested RGB-D source, one row per model group (the mean over its training seeds) and "
                  "baseline. Median-scaled AbsRel per image, then the mean over frames, with the 95% percentile-"
                  "bootstrap interval over frames (of each frame's seed mean) and the range of the seeds' means; "
                  "pooled = all valid pixels of the source as one set; SI-log (KITTI / BTS, ×100) and AbsRel raw "
                  "are metric-scale. NYU frames follow NYU's protocol (the Eigen crop scaled to this resolution, "
                  "depth in (1e-3, 10] m, predictions clamped).", "",
                  *md_table(["Source", "Model", "Frames", "Seeds", "AbsRel (ms)", "95% interval", "Seed range",
                             "Pooled AbsRel (ms)", "SI-log", "δ<1.25 (ms)", "AbsRel raw"], srows)]
        rows = []
        for r, src_m in scored:
            for frame in detail_frames(src_m):
                rows.append([r, frame, *_vals(src_m["real"][frame]["median_scaled"])])
        L += ["", "### Depth, real RGB-D frames of the small sources (never trained on; median-scaled)", "",
              *md_table(["Run", "Frame", *HEAD], rows)]
        spread = seed_spread(metrics)
        if spread:
            L += ["", "### Depth across training seeds (median-scaled AbsRel)", "",
                  "Each group: one model, options, loss and step count, trained at each listed `train.seed`. The "
                  "verdicts below use the mean; Min and Max show how far a frame moves with the training seed alone.",
                  "", *md_table(["Group", "Frames", "Seeds", "Mean", "Min", "Max", "Constant baseline",
                                 "Layout prior"], spread)]
        rows = []
        for r, src_m in scored:
            t = src_m.get("tabletop", {})
            rows.append([f"mono: {r}", t.get("abs_rel"), t.get("median_scaled", {}).get("abs_rel")])
        mvs_file = root / "reports" / "metrics" / "mvs.json"
        if mvs_file.is_file():
            for r, m in sorted(json.loads(mvs_file.read_text()).items()):
                if isinstance(m, dict) and "abs_rel" in m:
                    rows.append([f"multi-view: {r}", m.get("abs_rel"), "(metric)"])
        L += ["", "### Tabletop test views: monocular vs multi-view depth", "",
              "The MVS family's tabletop test scenes, every view (mono models at "
              f"{metrics[runs[0]]['bench']['width']}x{metrics[runs[0]]['bench']['height']}, MVS at its own sample "
              "size). AbsRel; MVS depth is metric (it knows the cameras), mono depth is shown raw and median-scaled.", "",
              *md_table(["Model", "AbsRel raw", "AbsRel median-scaled"], rows)]
        L += ["", "### Cost", "",
              *md_table(["Run", "ms/sample", "Peak memory (MB RSS)", "Parameters", "Steps"],
                        [[r, fmt(metrics[r].get("ms_per_sample"), nd=2), fmt(metrics[r].get("peak_mem_mb"), nd=0),
                          metrics[r].get("parameters"), steps[r]] for r in runs]),
              "", "ms/sample: one-thread CPU time of inference at the data size, batch "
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
                L += ["", *md_table(["Patches", "Wavefront steps", "Cell-by-cell ms", "Wavefront ms", "CNN ms"],
                                    [[t["patches"], t["wavefront_steps"], fmt(t["grid_lstm_cell"], nd=2),
                                      fmt(t["grid_lstm_wavefront"], nd=2), fmt(t["eigen_cnn"], nd=2)]
                                     for t in b["time_vs_patches"]])]
            if b.get("memory_vs_size"):
                L += ["", "Peak RSS of a training pass (MB; torch included) vs image size:", "",
                      *md_table(["Image", "Wavefront Grid LSTM", "CNN"],
                                [[f"{t['width']}x{t['height']}", fmt(t["grid_lstm_wavefront"]["peak_mem_mb"], nd=0),
                                  fmt(t["eigen_cnn"]["peak_mem_mb"], nd=0)] for t in b["memory_vs_size"]])]
    for p in figs:
        L += ["", f"![{esc(p.stem)}](figures/{Path(fig_dir).name}/{p.name}) *{esc(p.stem.replace('_', ' '))}: RGB, ground "
                  "truth, each depth run median-scaled (one colour scale per row).*"]
    c = claims(metrics)
    if c:
        L += ["", "### Claims", ""] + c
    return "\n".join(L) + "\n"
