"""The volumetric family's report section (seed 003's three studies, with its numbers).

`section(metrics, ctx, fig_dir)` copies the figures evaluate@volumetric drew (figures.py) into `fig_dir`
and returns the Markdown section, with the seed's published numbers as labelled reference rows. Every
table names each run and prints its training steps (bold where a table's runs differ).
"""

from __future__ import annotations

import shutil
from pathlib import Path

from reconbench.families.volumetric.figures import FIGURES, STUDY2, STUDY3
from reconbench.tables import Markup, bold_if_unequal, esc, esc_code, fmt, md_table, published

SEED_REF = "seed 003 (published, own synthetic trees at 64^3)"


def _fmt(x) -> str:
    return fmt(x, 1.0, 3)


def _rendered(m: dict) -> bool:
    """A run on the seed's rendered inputs (the studies); scan-input runs have another target."""
    return m.get("input", "render") == "render"


def _get(metrics: dict, model: str, loss: str, image: str | None = None) -> dict | None:
    """The metrics of the first rendered-input run (in params order) of `model` trained with `loss` (and `image`)."""
    for m in metrics.get("runs", {}).values():
        if m.get("model") == model and m.get("loss") == loss and (image is None or m.get("image") == image) \
                and _rendered(m):
            return m
    return None


def _runs(metrics: dict, model: str, loss: str | None = None, image: str | None = None) -> list[tuple[str, dict]]:
    return [(n, m) for n, m in metrics.get("runs", {}).items() if m.get("model") == model and _rendered(m)
            and (loss is None or m.get("loss") == loss) and (image is None or m.get("image") == image)]


M2D_DEPARTURES = ("The M2D encoder departs from the seed: a ResNet18 randomly initialised (seed: ImageNet-pretrained), "
                  "at half width (first stage {w} channels, seed 64), on {s} px images (seed 256 px), with fully "
                  "connected decoder layers {h} after the latent (seed: 1024, 2048, 4096, 4096, 8096). All of it is "
                  "for the CPU budget; no pretrained weights ship here.")


def real_trees_lines(rt: dict) -> list[str]:
    """The sim-to-real verdict: the best run on the real scans against the best trivial baseline, with numbers."""
    runs, base = rt.get("runs", {}), rt.get("baselines", {})
    if not runs or not base:
        return []
    best = max(runs, key=lambda n: runs[n]["f1@calibrated"])
    bb = max(base, key=lambda n: base[n]["f1@calibrated"])
    f, b = runs[best]["f1@calibrated"], base[bb]["f1@calibrated"]
    out = [f"Sim to real: best run on the real scans `{best}` (input {runs[best].get('input')}) F1@cal {f:.3f} vs "
           f"{b:.3f} for the better copy baseline ({bb}): {'above' if f > b else 'NOT above'} it ({f - b:+.3f})."]
    render = [n for n in runs if runs[n].get("input") == "render"]
    scan = [n for n in runs if runs[n].get("input") == "scan"]
    if render and scan:
        r, c = render[0], scan[0]
        d = runs[c]["f1@calibrated"] - runs[r]["f1@calibrated"]
        out.append(f"Scan-like training inputs vs rendered ones on the real scans (same model and budget): "
                   f"`{c}` {runs[c]['f1@calibrated']:.3f} vs `{r}` {runs[r]['f1@calibrated']:.3f} ({d:+.3f}): "
                   f"{'the scan-like inputs transfer better' if d > 0 else 'no gain from the scan-like inputs'}.")
    return out


def _cells(m: dict, ts: list[float], baseline: bool = False) -> list:
    cells = []
    for t in ts:
        cells += [m.get(f"f1@{t:g}"), m.get(f"iou@{t:g}")]
    t_cal = "binary" if baseline else m.get("threshold_calibrated")
    return cells + [m.get("f1@calibrated"), t_cal, m.get("f1_unknown@calibrated")]


def _header(ts: list[float]) -> list[str]:
    return ["run", "steps"] + [f"{k}@{t:g}" for t in ts for k in ("F1", "IoU")] + ["F1@cal", "t_cal", "F1 unknown@cal"]


def study_table(metrics: dict, runs: list[tuple[str, str, dict]], ts: list[float],
                baselines: dict | None = None, seed_rows: list[list] | None = None) -> list[str]:
    """One study's table: trivial baselines, then each (run, label, metrics) with its steps (bold when
    the runs compared here trained for different numbers of steps), then the seed's reference rows."""
    steps = bold_if_unequal({name: m.get("steps") for name, _, m in runs})
    rows = [[f"baseline: {name}", "-", *_cells(m, ts, baseline=True)] for name, m in (baselines or {}).items()]
    rows += [[Markup(f"{esc(label)} [`{esc_code(name)}`]"), steps[name], *_cells(m, ts)] for name, label, m in runs]
    rows += seed_rows or []
    return md_table(_header(ts), rows)


def findings(metrics: dict) -> list[str]:
    """Plain statements of whether the seed's findings and the issue's bar hold, with the numbers."""
    out = []
    f = lambda m: m.get("f1@calibrated") if m else None  # noqa: E731
    base = metrics.get("baselines", {})
    best_base_name = max(base, key=lambda k: base[k]["f1@calibrated"]) if base else None
    main = _get(metrics, "m3d_s", "wbce")
    if main and best_base_name and main.get("f1_unknown@calibrated") is not None:
        b = base[best_base_name]["f1@calibrated"]
        gap = main["f1@calibrated"] - b
        out.append(f"M3D-S + WBCE at its calibrated threshold (t={main['threshold_calibrated']:.3f}): F1 "
                   f"{main['f1@calibrated']:.3f} vs {b:.3f} for the better trivial baseline ({best_base_name}); "
                   f"margin {gap:+.3f} ({'meets' if gap >= 0.15 else 'does NOT meet'} the +0.15 bar). "
                   f"F1 on the unknown voxels alone (true completion): {main['f1_unknown@calibrated']:.3f}.")
    s, ns, d = (_get(metrics, k, "wbce") for k in ("m3d_s", "m3d_ns", "m3d_d"))
    if s and ns and d:
        vals = {"skip": f(s), "no-skip": f(ns), "deep": f(d)}
        holds = vals["skip"] > vals["no-skip"] > vals["deep"]
        out.append(f"Seed: skip > no-skip > deep. Here (F1@cal): skip {vals['skip']:.3f}, no-skip {vals['no-skip']:.3f}, "
                   f"deep {vals['deep']:.3f}: {'holds' if holds else 'does not hold'}.")
    w, f1l, bce = (_get(metrics, "m3d_s", k) for k in ("wbce", "f1", "bce"))
    if w and f1l and bce:
        for label, key in (("F1@0.3", "f1@0.3"), ("F1@cal", "f1@calibrated")):
            vals = (w[key], f1l[key], bce[key])
            holds = vals[0] > vals[1] > vals[2]
            out.append(f"Seed: WBCE > F1 loss > BCE. Here ({label}): WBCE {vals[0]:.3f}, F1 loss {vals[1]:.3f}, "
                       f"BCE {vals[2]:.3f}: {'holds' if holds else 'does not hold'}.")
    m2d = [m for m in metrics.get("runs", {}).values() if m.get("model") == "m2d_voxel"]
    if s and m2d:
        best2d = max(f(m) for m in m2d)
        out.append(f"Seed: M3D > M2D. Here (F1@cal): M3D-S {f(s):.3f} vs best M2D voxel {best2d:.3f}: "
                   f"{'holds' if f(s) > best2d else 'does not hold'}.")
    h = _get(metrics, "m3d_s", "hybrid")
    if h and w:
        wbest = max(w[f"f1@{t:g}"] for t in (0.3, 0.4, 0.5, 0.55) if f"f1@{t:g}" in w)
        out.append(f"Beyond the seed: hybrid WBCE+F1 at its calibrated threshold F1 {h['f1@calibrated']:.3f} vs WBCE's best "
                   f"fixed threshold {wbest:.3f} ({'at least as good' if h['f1@calibrated'] >= wbest else 'worse'}); "
                   f"hybrid F1@0.55 = {h.get('f1@0.55', float('nan')):.3f} "
                   f"({'no collapse' if h.get('f1@0.55', 0) > 0.05 else 'collapses'}; the seed's WBCE fell to 0.00 there).")
    return out


SEED_TS = (0.3, 0.4, 0.5, 0.55)


def f1_range(m: dict) -> float:
    """max - min of F1 over the seed's thresholds 0.3-0.55 (0 = perfectly threshold-stable)."""
    v = [m[f"f1@{t:g}"] for t in SEED_TS]
    return max(v) - min(v)


def _strictly_least(values: dict[str, float], claimed: str) -> str:
    """'most stable: <k>: holds' when `claimed` has the strictly smallest value, else says who / that it ties."""
    others = [v for k, v in values.items() if k != claimed]
    best = min(values, key=values.get)
    if all(values[claimed] < v for v in others):
        return f"most stable: {claimed}: holds"
    if values[claimed] == values[best]:
        return f"{claimed} ties for the most stable ({values[best]:.3f}): does not hold strictly"
    return f"most stable: {best}: does not hold"


def seed_claims(metrics: dict) -> list[str]:
    """A verdict per seed-003 claim of issue 12, each computed from the numbers it quotes."""
    out = []
    runs = metrics.get("runs", {})
    m3d_bce, m2d_bce = _get(metrics, "m3d_s", "bce"), _get(metrics, "m2d_voxel", "bce", "leafy")
    if m3d_bce and m2d_bce:
        a, b = m3d_bce["f1@0.3"], m2d_bce["f1@0.3"]
        out.append(f"Seed study 1 (both with BCE): M3D > M2D. Here F1@0.3 M3D-S BCE {a:.3f} vs M2D voxel BCE {b:.3f} "
                   f"(seed 0.87 vs 0.55 at 0.3): {'holds' if a > b else 'does not hold'}.")
    losses = {lab: _get(metrics, "m3d_s", k) for k, lab in (("f1", "F1 loss"), ("wbce", "WBCE"), ("bce", "BCE"),
                                                             ("hybrid", "hybrid"))}
    losses = {k: v for k, v in losses.items() if v}
    if "F1 loss" in losses and len(losses) > 1:
        rng = {k: f1_range(v) for k, v in losses.items()}
        out.append("Seed: the F1 loss is the most stable across thresholds. Here F1 range over t = 0.3-0.55 (M3D-S): "
                   + ", ".join(f"{k} {v:.3f}" for k, v in rng.items()) + f"; {_strictly_least(rng, 'F1 loss')}.")
    if "WBCE" in losses:
        w = losses["WBCE"]
        out.append(f"Seed: WBCE collapses at t = 0.55 (F1 0.00 there). Here WBCE F1@0.55 {w['f1@0.55']:.3f} vs "
                   f"F1@0.3 {w['f1@0.3']:.3f}: {'holds' if w['f1@0.55'] < 0.1 else 'does not hold'} "
                   f"(collapse = F1 below 0.1).")
    pairs = [(_get(metrics, "m2d_voxel", loss, "leafy"), _get(metrics, "m3d_s", loss), loss) for loss in ("wbce", "bce")]
    for m2, m3, loss in pairs:
        if m2 and m3:
            r2, r3 = f1_range(m2), f1_range(m3)
            out.append(f"Seed: M2D is more threshold-sensitive than M3D. Here ({loss.upper()}) F1 range over t = 0.3-0.55: "
                       f"M2D {r2:.3f} vs M3D-S {r3:.3f}: {'holds' if r2 > r3 else 'does not hold'}.")
    occ = metrics.get("occlusion", {}).get("runs", {})
    loss_occ = {}
    for k, lab in (("f1", "F1 loss"), ("wbce", "WBCE"), ("bce", "BCE"), ("hybrid", "hybrid")):
        found = _runs(metrics, "m3d_s", k)
        if found and occ.get(found[0][0]) and None not in occ[found[0][0]]:
            loss_occ[lab] = occ[found[0][0]][0] - occ[found[0][0]][-1]
    if "F1 loss" in loss_occ and len(loss_occ) > 1:
        out.append("Seed: the F1 loss is the most stable across occlusion levels. Here the F1@cal drop from the least to "
                   "the most occluded third of the test samples (M3D-S): "
                   + ", ".join(f"{k} {v:+.3f}" for k, v in loss_occ.items())
                   + f"; {_strictly_least({k: abs(v) for k, v in loss_occ.items()}, 'F1 loss')}.")
    m2o = next((occ[n] for n, _ in _runs(metrics, "m2d_voxel", "wbce", "leafy") if occ.get(n)), None)
    m3o = next((occ[n] for n, _ in _runs(metrics, "m3d_s", "wbce") if occ.get(n)), None)
    if m2o and m3o and None not in m2o + m3o:
        d2, d3 = m2o[0] - m2o[-1], m3o[0] - m3o[-1]
        out.append(f"Seed: M3D is more robust to occlusion than M2D. Here the F1@cal drop from the least to the most "
                   f"occluded third: M3D-S {d3:+.3f} (F1 {m3o[0]:.3f} -> {m3o[-1]:.3f}) vs M2D {d2:+.3f} "
                   f"({m2o[0]:.3f} -> {m2o[-1]:.3f}): {'holds' if d3 < d2 else 'does not hold'}.")
    gaps = {}
    for model in ("m3d_s", "m3d_d"):
        found = [(n, m) for n, m in _runs(metrics, model, "wbce") if m.get("train_vs_val")]
        if found:
            last = found[0][1]["train_vs_val"][-1]
            gaps[model] = (last["train_f1_best"], last["val_f1_best"])
    if len(gaps) == 2:
        (ts_, vs_), (td, vd) = gaps["m3d_s"], gaps["m3d_d"]
        out.append(f"Seed: the deep model overfits. Here at the last step, train vs validation F1 (best threshold): "
                   f"M3D-D {td:.3f} vs {vd:.3f} (gap {td - vd:+.3f}), M3D-S {ts_:.3f} vs {vs_:.3f} (gap {ts_ - vs_:+.3f}): "
                   f"{'holds (a larger gap than M3D-S)' if td - vd > ts_ - vs_ else 'does not hold (no larger gap than M3D-S)'}.")
    pts = {m.get("loss"): m for m in runs.values() if m.get("model") == "m2d_points"}
    if len(pts) >= 2:
        tau = next((k for k in next(iter(pts.values())) if k.startswith("fscore@")), None)
        if tau:
            by = {k: v[tau] for k, v in pts.items()}
            best, worst = max(by, key=by.get), min(by, key=by.get)
            out.append(f"Seed 5.1: EMD-trained point decoders look best, DCD-trained worst. Here {tau}: "
                       + ", ".join(f"{k} {v:.3f}" for k, v in by.items())
                       + f"; best {best}, worst {worst}: {'holds' if best == 'emd' and worst == 'dcd' else 'does not hold'}.")
        dk = next((k for k in next(iter(pts.values())) if k.startswith("dcd@")), None)
        if dk and "dcd" in pts and "chamfer" in pts:
            a, b = pts["dcd"][dk], pts["chamfer"][dk]
            out.append(f"DCD trains: the DCD-trained decoder's density-aware Chamfer {a:.3f} vs {b:.3f} for the "
                       f"Chamfer-trained one ({'lower: the loss optimises its metric' if a < b else 'not lower'}).")
    return out


def occlusion_table(metrics: dict) -> list[str]:
    occ = metrics.get("occlusion")
    if not occ or not occ.get("runs"):
        return []
    e = occ["edges"]
    header = ["run"] + [f"occlusion {100 * e[k]:.0f}-{100 * e[k + 1]:.0f}% (n={occ['n'][k]})" for k in range(len(e) - 1)]
    return md_table(header, [[n, *v] for n, v in occ["runs"].items()])


def section(metrics: dict, ctx, fig_dir: Path) -> str:
    """Markdown section of the report; copies the figures into `fig_dir` (referenced as figures/volumetric/...)."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    src = Path(ctx.eval) / "figures"
    for name in FIGURES:
        if (src / name).is_file():
            shutil.copy2(src / name, fig_dir / name)
    pub = published(Path(ctx.root), "tree_reconstruction")
    ts = [0.3, 0.4, 0.5, 0.55]
    diff = metrics.get("difficulty", {})
    base = metrics.get("baselines", {})
    L = ["## Volumetric: tree skeletons from one view (seed 003)", ""]
    L.append("Question: from one view of a tree in leaf, can a model recover the branch skeleton behind the foliage, "
             "and is a partial 3D input (M3D) better than an image (M2D)? Procedural trees (olive, maple, walnut, pine, "
             "linden; 3-7 flushes; pruned below 0.4 of the height; scale 0.6), 24 views at 15 degrees, camera 1.5 m, "
             "90 degree FOV. Scores are means over test samples (trees never shared between splits). Every run a "
             "study compares trains for the same number of steps (params are refused otherwise); the steps column "
             "says how many.")
    L.append("")
    L.append(f"Setting used: input **{esc(diff.get('d3d_input'))}** tree, target **{esc(diff.get('target'))}**, grid "
             f"**{esc(diff.get('grid'))}^3**; {esc(diff.get('n_train'))} train / {esc(diff.get('n_val'))} val / "
             f"{esc(diff.get('n_test'))} test samples.")
    L.append("")
    L.append("**How hard the task is** (pooled over the whole dataset): the input shows "
             f"{_pct(diff.get('skeleton_seen_share'))} of the ground-truth skeleton voxels as occupied "
             f"(test split {_pct(diff.get('test_skeleton_seen_share'))}); {_pct(diff.get('foliage_share_of_input'))} "
             f"of the occupied input voxels are foliage only; {_pct(diff.get('target_unknown_share'))} of the skeleton "
             f"lies in the unknown region; {_pct(diff.get('target_carved_share'))} of it was wrongly carved free.")
    by = diff.get("skeleton_seen_share_by_species") or {}
    if by:
        L.append("Skeleton seen in the input, by species: " + ", ".join(f"{esc(k)} {_pct(v)}" for k, v in sorted(by.items()))
                 + ". The prediction of the trivial copy baseline is exactly these seen voxels plus the foliage.")
    L.append("")

    def seed_row(label: str, f1: list) -> list:
        return [label, "-"] + [x for k in range(len(ts)) for x in ((f1[k] if k < len(f1) else None), None)] + \
            [None, None, None]

    # study 1
    L += ["### Study 1: M2D vs M3D (same trees and views, tree in leaf)", ""]
    s1 = [(n, f"M2D voxel, {m.get('image')} input ({m.get('loss')})", m) for n, m in _runs(metrics, "m2d_voxel")]
    s1 += [(n, f"M3D-S ({m.get('loss')})", m) for loss in ("wbce", "bce") for n, m in _runs(metrics, "m3d_s", loss)]
    ref = pub.get("image_to_3d_vs_3d_to_3d_f1_at_0.3", {})
    seeds = [seed_row(f"{SEED_REF}: M2D voxel", [ref.get("m2d_voxel")]), seed_row(f"{SEED_REF}: M3D", [ref.get("m3d")])] \
        if ref else []
    L += study_table(metrics, s1, ts, base, seeds)
    enc = next((m["encoder"] for _, m in _runs(metrics, "m2d_voxel") if m.get("encoder")), None)
    if enc:
        L += ["", M2D_DEPARTURES.format(w=enc["base_width"], s=enc["image_size"],
                                        h=", ".join(str(h) for h in enc["hidden"]))]
    L += ["", f"![study 1](figures/volumetric/{FIGURES[0]})", ""]
    # study 2
    L += ["### Study 2: M3D architectures (WBCE)", ""]
    s2 = [(n, label, m) for k, label in STUDY2 for n, m in _runs(metrics, k, "wbce")]
    v = pub.get("m3d_variants_f1", {})
    seeds = [[f"{SEED_REF}: skip / no-skip / deep F1", "-",
              Markup(f"{fmt(v.get('skip'))} / {fmt(v.get('no_skip'))} / {fmt(v.get('deep'))}")]] if v else []
    L += study_table(metrics, s2, ts, base, seeds)
    L += ["", f"![study 2](figures/volumetric/{FIGURES[1]})", ""]
    # study 3, layout of the seed's Table 5.2
    L += ["### Study 3: loss functions (layout of the seed's Table 5.2), M3D-S", ""]
    s3 = [(n, lab, m) for k, lab in STUDY3 for n, m in _runs(metrics, "m3d_s", k)]
    steps = bold_if_unequal({n: m.get("steps") for n, _, m in s3})
    header = ["threshold"] + [Markup(f"{esc(lab)} [`{esc_code(n)}`] {k}") for n, lab, _ in s3 for k in ("F1", "IoU")]
    rows = [[f"{t:.2f}"] + [x for _, _, m in s3 for x in (m.get(f"f1@{t:g}"), m.get(f"iou@{t:g}"))] for t in ts]
    rows.append(["calibrated (t)"] + [x for _, _, m in s3 for x in (
        Markup(f"{_fmt(m.get('f1@calibrated'))} (t={fmt(m.get('threshold_calibrated'), 1, 2)})"), m.get("iou@calibrated"))])
    rows.append(["steps"] + [x for n, _, _ in s3 for x in (steps[n], "")])
    L += md_table(header, rows)
    table = pub.get("loss_table", {})
    if table:
        L += ["", f"Seed Table 5.2 ({SEED_REF}):", ""]
        L += md_table(["threshold", "F1 loss F1", "F1 loss IoU", "WBCE F1", "WBCE IoU", "BCE F1", "BCE IoU"],
                      [[f"{t:.2f}"] + [table[k][q][j] for k in ("f1_loss", "wbce_loss", "bce_loss") for q in ("f1", "iou")]
                       for j, t in enumerate(table.get("thresholds", []))])
    L += ["", f"![study 3](figures/volumetric/{FIGURES[2]})", ""]
    # point / mesh decoders
    pts = [(n, m) for n, m in metrics.get("runs", {}).items() if m.get("output") in ("points", "mesh")]
    if pts:
        tau = next((k for k in pts[0][1] if k.startswith("fscore@")), "fscore")
        steps = bold_if_unequal({n: m.get("steps") for n, m in pts})
        L += ["### M2D point and mesh decoders (leafless input)", ""]
        dcd = next((k for k in pts[0][1] if k.startswith("dcd@")), "dcd")
        L += md_table(["run", "steps", "loss", "Chamfer (L2, sum of both directions, grid-cube units)", tau, "EMD",
                       f"density-aware Chamfer ({dcd})", "voxelised F1"],
                      [[n, steps[n], m.get("loss"), m.get("chamfer"), m.get(tau), m.get("emd"), m.get(dcd),
                        m.get("f1@0.5")] for n, m in pts])
        L.append("")
    # real trees
    rt = metrics.get("real_trees")
    if rt and rt.get("runs"):
        names = ", ".join(f"`{esc_code(n)}`" for n in rt["runs"])
        L += ["### Sim to real: laser-scanned trees", "",
              f"{esc(rt.get('n_scans'))} AdTree scans (Du et al., Remote Sensing 2019, GPL-3.0), normalised into the unit cube, "
              f"seen from {rt.get('n_samples', 0) // max(1, rt.get('n_scans', 1))} ring views each (open3d hidden-point removal), "
              f"turned into partial grids the same way as the synthetic inputs and completed by {names}, trained on "
              f"synthetic trees only (thresholds calibrated on the synthetic validation split). The target is the "
              f"voxelised full scan, which is itself incomplete: a scanner misses self-occluded parts, so some correct "
              f"completions count as false positives. The input shows {_pct(rt.get('skeleton_seen_share'))} of the scan's voxels.", "",
              "Input kinds: *render* = today's synthetic input (carved from the rendered depth image of the leafy tree, "
              "target = bark voxels); *scan* = a simulated laser scan of the leafy tree (2-4 scanners at random azimuths, "
              "an angular ray grid, range noise, 7k-29k points kept, a random share of the beams passing the foliage; "
              "data.scan) seen from the view exactly as a real scan is, target = the voxelised full simulated scan.", ""]
        rows = [(n, f"sim-to-real, input {m.get('input', 'render')}", m) for n, m in rt["runs"].items()]
        L += study_table(metrics, rows, ts, rt.get("baselines", {}))
        L.append("")
        scan_runs = [(n, "synthetic test, scan-like input", m) for n, m in metrics.get("runs", {}).items()
                     if not _rendered(m)]
        if scan_runs:
            L += ["On the synthetic test split the scan-input runs are scored against their own target (the voxelised "
                  "full simulated scan), beside the copy baselines of the same inputs:", ""]
            L += study_table(metrics, scan_runs, ts, metrics.get("baselines_scan", {}))
            L.append("")
        L += [f"- {s}" for s in real_trees_lines(rt)] + [""]
    L += ["### Seed claims: thresholds, occlusion, overfitting, point losses", "",
          "F1 at the calibrated threshold by occlusion level (share of the skeleton the input does not show; "
          "thirds of the test samples):", ""]
    L += occlusion_table(metrics)
    L += ["", f"![threshold stability](figures/volumetric/{FIGURES[4]})", "",
          f"![train vs held-out](figures/volumetric/{FIGURES[5]})", "",
          "Train vs held-out: the training-time check scores a fixed spread of up to 16 training samples and the "
          "validation trees (held out like the test trees) at the best of 6 thresholds.", ""]
    L += [f"- {s}" for s in seed_claims(metrics)] + [""]
    L += ["### Findings", ""] + [f"- {s}" for s in findings(metrics)] + [""]
    L += [f"![qualitative](figures/volumetric/{FIGURES[3]})", "",
          "Qualitative test trees: the leafy input view, the partial grid (green occupied, grey a sample of the unknown "
          "voxels), the main run's prediction at its calibrated threshold and the ground truth.", ""]
    return "\n".join(L)


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"
