"""The volumetric family's report section and figures (seed 003's three studies, with its numbers).

`make_figures(...)` is called by evaluate.py and writes ctx.eval/figures/*.png;
`section(metrics, ctx, fig_dir)` copies them into `fig_dir` and returns the Markdown section,
with the seed's published numbers (../shared/reference/published.yaml) as labelled reference rows.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

SEED_REF = "seed 003 (published, own synthetic trees at 64^3)"
FIGURES = ("study1_m2d_vs_m3d.png", "study2_architectures.png", "study3_losses.png", "qualitative.png")
STUDY2 = (("m3d_s", "M3D-S (skips)"), ("m3d_ns", "M3D-NS (no skips)"), ("m3d_d", "M3D-D (deeper)"))
STUDY3 = (("f1", "F1 loss"), ("wbce", "WBCE"), ("bce", "BCE"), ("hybrid", "hybrid WBCE+F1"))


def load_published(root: Path) -> dict:
    """The seed-003 block of ../shared/reference/published.yaml next to `root` (else next to this
    checkout); {} if neither exists."""
    import yaml

    from reconbench.config import REPO_ROOT

    for base in (Path(root), REPO_ROOT):
        p = base.parent / "shared" / "reference" / "published.yaml"
        if p.is_file():
            return (yaml.safe_load(p.read_text()) or {}).get("tree_reconstruction", {})
    return {}


def _fmt(x) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "n/a"
    return f"{x:.3f}" if isinstance(x, float) else str(x)


def _main_run(metrics: dict, cfg_run: str | None = None) -> tuple[str, str] | None:
    for name, info in metrics.get("runs", {}).items():
        if (cfg_run and name == cfg_run) or (not cfg_run and info["model"] == "m3d_s" and info["loss"] == "wbce"):
            return info["model_key"], info["loss"]
    return None


# ----------------------------------------------------------------------------- figures

def _plot_curves(ax_f1, ax_iou, curve: dict, label: str, style: str = "-", color=None) -> None:
    ax_f1.plot(curve["thresholds"], curve["f1"], style, label=label, color=color)
    ax_iou.plot(curve["thresholds"], curve["iou"], style, label=label, color=color)


def _finish(fig, axes, path: Path, title: str) -> None:
    for ax, name in zip(axes, ("F1", "IoU")):
        ax.set_xlabel("threshold t")
        ax.set_ylabel(name)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _runs_where(curves: dict, **match) -> list[tuple[str, dict]]:
    return [(n, c) for n, c in curves["runs"].items() if all(c.get(k) == v for k, v in match.items())]


def make_figures(metrics: dict, curves: dict, test, preds: dict, cfg, fig_dir: Path) -> None:
    """The three studies' F1/IoU-vs-threshold figures and the qualitative figure, into fig_dir."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    pub = load_published(Path(cfg_root(cfg)))
    ts_seed = (pub.get("loss_table") or {}).get("thresholds", [0.3, 0.4, 0.5, 0.55])

    def add_baselines(a, b):
        for (name, c), grey in zip(curves["baselines"].items(), ("0.2", "0.55", "0.75")):
            _plot_curves(a, b, c, f"baseline: {name}", ":", color=grey)

    # study 1: M2D vs M3D
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for n, c in _runs_where(curves, model="m2d_voxel") + _runs_where(curves, model="m3d_s", loss="wbce") \
            + _runs_where(curves, model="m3d_s", loss="bce"):
        _plot_curves(a, b, c, f"{n}")
    add_baselines(a, b)
    ref = pub.get("image_to_3d_vs_3d_to_3d_f1_at_0.3", {})
    if ref:
        a.scatter([0.3], [ref.get("m2d_voxel")], marker="x", color="k", label="seed M2D @0.3")
        a.scatter([0.3], [ref.get("m3d")], marker="*", color="k", label="seed M3D @0.3")
    _finish(fig, (a, b), fig_dir / FIGURES[0], "Study 1: image-to-3D (M2D) vs 3D-to-3D (M3D), test split")
    plt.close(fig)
    # study 2: architectures
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for model, label in STUDY2:
        for n, c in _runs_where(curves, model=model, loss="wbce"):
            _plot_curves(a, b, c, f"{label} [{n}]")
    add_baselines(a, b)
    _finish(fig, (a, b), fig_dir / FIGURES[1], "Study 2: M3D architectures (WBCE), test split")
    plt.close(fig)
    # study 3: losses, with the seed's Table 5.2 as markers
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    table = pub.get("loss_table", {})
    for (loss, label), color in zip(STUDY3, ("C0", "C1", "C2", "C3")):
        for n, c in _runs_where(curves, model="m3d_s", loss=loss):
            a.plot(c["thresholds"], c["f1"], "-", color=color, label=f"{label} [{n}]")
            b.plot(c["thresholds"], c["iou"], "-", color=color, label=f"{label} [{n}]")
        ref = table.get(f"{loss}_loss")
        if ref:
            a.plot(ts_seed, ref["f1"], "x--", color=color, alpha=0.6, label=f"seed {label}")
            b.plot(ts_seed, ref["iou"], "x--", color=color, alpha=0.6)
    add_baselines(a, b)
    _finish(fig, (a, b), fig_dir / FIGURES[2], "Study 3: loss functions for M3D-S (dashed: seed Table 5.2)")
    plt.close(fig)
    qualitative_figure(metrics, test, preds, cfg, fig_dir / FIGURES[3])


def cfg_root(cfg) -> Path:
    """Repo root (for ../shared); the config does not carry it, so use the package location."""
    from reconbench.config import REPO_ROOT

    return REPO_ROOT


def _voxel_scatter(ax, grid: np.ndarray, color, alpha=1.0, size=None) -> None:
    z, y, x = np.nonzero(grid)
    size = size or (180.0 / grid.shape[0]) ** 2 / 4   # about one voxel wide in a 3-inch panel
    ax.scatter(x, y, z, s=size, c=color, alpha=alpha, marker="s", linewidths=0, depthshade=True)


def qualitative_figure(metrics: dict, test, preds: dict, cfg, path: Path) -> None:
    """A few test trees: input view, partial grid, main-run prediction (calibrated t), ground truth."""
    import matplotlib.pyplot as plt

    main = cfg.eval.real_trees.run if cfg.eval.real_trees.run in preds else next(iter(preds), None)
    n = min(cfg.eval.n_figure_trees, len(test))
    if main is None or n == 0:
        return
    run = cfg.models[main]
    from reconbench.families.volumetric.evaluate import model_key

    t = metrics[model_key(run)][run.loss]["threshold_calibrated"]
    # one sample per species first, so the figure shows different trees
    order, seen = [], set()
    for i, sp in enumerate(test.species):
        if sp not in seen:
            order.append(i)
            seen.add(sp)
    order = (order + [i for i in range(len(test)) if i not in order])[:n]
    G = test.grid
    fig = plt.figure(figsize=(12, 3 * n))
    for r, i in enumerate(order):
        img = test.image_leafy[i]
        ax = fig.add_subplot(n, 4, 4 * r + 1)
        ax.imshow(np.transpose(img[:3], (1, 2, 0)).clip(0, 1) if img.shape[0] >= 3 else img[0], cmap="gray")
        ax.set_title(f"{test.sample[i]} ({test.species[i]})\nleafy input view", fontsize=8)
        ax.axis("off")
        panels = [("partial input: occupied (green), unknown (grey)", None),
                  (f"{main} prediction (t={t:.2f})", preds[main][i] >= t), ("ground truth", test.target[i] > 0)]
        for c, (title, grid) in enumerate(panels):
            ax = fig.add_subplot(n, 4, 4 * r + 2 + c, projection="3d")
            if grid is None:
                unk = test.unknown_mask[i]
                keep = np.zeros_like(unk)
                keep[::2, ::2, ::2] = True        # every 8th unknown voxel, or the plot is a grey block
                _voxel_scatter(ax, unk & keep, "0.6", alpha=0.12)
                _voxel_scatter(ax, test.partial[i] >= 0.75, "forestgreen")
            else:
                _voxel_scatter(ax, grid, "saddlebrown")
            ax.set_xlim(0, G)
            ax.set_ylim(0, G)
            ax.set_zlim(0, G)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=8, azim=-90)      # looking along +y, as the camera does
            ax.set_axis_off()
            ax.set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ----------------------------------------------------------------------------- Markdown

def _row(label: str, m: dict, ts: list[float], extra: bool = True) -> str:
    cells = [label]
    for t in ts:
        cells += [_fmt(m.get(f"f1@{t:g}")), _fmt(m.get(f"iou@{t:g}"))]
    if extra:
        t_cal = "binary" if label.startswith("baseline") else _fmt(m.get("threshold_calibrated"))
        cells += [_fmt(m.get("f1@calibrated")), t_cal, _fmt(m.get("f1_unknown@calibrated"))]
    return "| " + " | ".join(cells) + " |"


def _header(ts: list[float], extra: bool = True) -> str:
    cols = ["model"] + [f"{k}@{t:g}" for t in ts for k in ("F1", "IoU")]
    if extra:
        cols += ["F1@cal", "t_cal", "F1 unknown@cal"]
    return "| " + " | ".join(cols) + " |\n|" + "---|" * len(cols)


def _seed_row(label: str, f1: list, iou: list | None, ts: list[float], extra: bool = True) -> str:
    cells = [label]
    for k in range(len(ts)):
        cells += [_fmt(f1[k]) if f1 and k < len(f1) and f1[k] is not None else "n/a",
                  _fmt(iou[k]) if iou and k < len(iou) and iou[k] is not None else "n/a"]
    if extra:
        cells += ["n/a", "n/a", "n/a"]
    return "| " + " | ".join(cells) + " |"


def _get(metrics: dict, model: str, loss: str) -> dict | None:
    return (metrics.get(model) or {}).get(loss)


def findings(metrics: dict) -> list[str]:
    """Plain statements of whether the seed's findings and the issue's bar hold, with the numbers."""
    out = []
    f = lambda m: m.get("f1@calibrated") if m else None  # noqa: E731
    base = metrics.get("baselines", {})
    best_base_name = max(base, key=lambda k: base[k]["f1@calibrated"]) if base else None
    main = _get(metrics, "m3d_s", "wbce")
    if main and best_base_name:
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
    m2d = [_get(metrics, k, l) for k in ("m2d_voxel_leafy", "m2d_voxel_leafless") for l in ("wbce", "bce", "f1", "hybrid")]
    m2d = [m for m in m2d if m]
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


def section(metrics: dict, ctx, fig_dir: Path) -> str:
    """Markdown section of the report; copies the figures into `fig_dir` (referenced as figures/volumetric/...)."""
    fig_dir = Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    src = Path(ctx.eval) / "figures"
    for name in FIGURES:
        if (src / name).is_file():
            shutil.copy2(src / name, fig_dir / name)
    pub = load_published(Path(ctx.root))
    ts = [0.3, 0.4, 0.5, 0.55]
    diff = metrics.get("difficulty", {})
    base = metrics.get("baselines", {})
    L = ["## Volumetric: tree skeletons from one view (seed 003)", ""]
    L.append("Question: from one view of a tree in leaf, can a model recover the branch skeleton behind the foliage, "
             "and is a partial 3D input (M3D) better than an image (M2D)? Procedural trees (olive, maple, walnut, pine, "
             "linden; 3-7 flushes; pruned below 0.4 of the height; scale 0.6), 24 views at 15 degrees, camera 1.5 m, "
             "90 degree FOV. Scores are means over test samples (trees never shared between splits).")
    L.append("")
    L.append(f"Setting used: input **{diff.get('d3d_input')}** tree, target **{diff.get('target')}**, grid "
             f"**{diff.get('grid')}^3**; {diff.get('n_train')} train / {diff.get('n_val')} val / {diff.get('n_test')} test samples.")
    L.append("")
    L.append("**How hard the task is** (pooled over the whole dataset): the input shows "
             f"{_pct(diff.get('skeleton_seen_share'))} of the ground-truth skeleton voxels as occupied "
             f"(test split {_pct(diff.get('test_skeleton_seen_share'))}); {_pct(diff.get('foliage_share_of_input'))} "
             f"of the occupied input voxels are foliage only; {_pct(diff.get('target_unknown_share'))} of the skeleton "
             f"lies in the unknown region; {_pct(diff.get('target_carved_share'))} of it was wrongly carved free.")
    by = diff.get("skeleton_seen_share_by_species") or {}
    if by:
        L.append("Skeleton seen in the input, by species: " + ", ".join(f"{k} {_pct(v)}" for k, v in sorted(by.items()))
                 + ". The prediction of the trivial copy baseline is exactly these seen voxels plus the foliage.")
    L.append("")

    def rows_for(models: list[tuple[str, str, str]]) -> list[str]:
        out = [_header(ts)]
        for name in base:
            out.append(_row(f"baseline: {name}", base[name], ts))
        for key, loss, label in models:
            m = _get(metrics, key, loss)
            if m:
                out.append(_row(label, m, ts))
        return out

    # study 1
    L += ["### Study 1: M2D vs M3D (same trees and views, tree in leaf)", ""]
    L += rows_for([("m2d_voxel_leafless", l, f"M2D voxel, leafless input ({l})") for l in ("wbce", "bce")]
                  + [("m2d_voxel_leafy", l, f"M2D voxel, leafy input ({l})") for l in ("wbce", "bce")]
                  + [("m3d_s", "wbce", "M3D-S (WBCE)"), ("m3d_s", "bce", "M3D-S (BCE, the seed's study-1 loss)")])
    ref = pub.get("image_to_3d_vs_3d_to_3d_f1_at_0.3", {})
    if ref:
        L.append(_seed_row(f"{SEED_REF}: M2D voxel", [ref.get("m2d_voxel")], None, ts))
        L.append(_seed_row(f"{SEED_REF}: M3D", [ref.get("m3d")], None, ts))
    L += ["", f"![study 1](figures/volumetric/{FIGURES[0]})", ""]
    # study 2
    L += ["### Study 2: M3D architectures (WBCE)", ""]
    L += rows_for([(k, "wbce", label) for k, label in STUDY2])
    v = pub.get("m3d_variants_f1", {})
    if v:
        L.append(f"| {SEED_REF} | F1 skip {v.get('skip')}, no-skip {v.get('no_skip')}, deep {v.get('deep')} |" + " |" * 10)
    L += ["", f"![study 2](figures/volumetric/{FIGURES[1]})", ""]
    # study 3, layout of the seed's Table 5.2
    L += ["### Study 3: loss functions (layout of the seed's Table 5.2), M3D-S", ""]
    losses = [(k, lab) for k, lab in STUDY3 if _get(metrics, "m3d_s", k)]
    cols = ["threshold"] + [f"{lab} {m}" for _, lab in losses for m in ("F1", "IoU")]
    L.append("| " + " | ".join(cols) + " |")
    L.append("|" + "---|" * len(cols))
    for t in ts:
        cells = [f"{t:.2f}"]
        for k, _ in losses:
            m = _get(metrics, "m3d_s", k)
            cells += [_fmt(m.get(f"f1@{t:g}")), _fmt(m.get(f"iou@{t:g}"))]
        L.append("| " + " | ".join(cells) + " |")
    cells = ["calibrated (t)"]
    for k, _ in losses:
        m = _get(metrics, "m3d_s", k)
        cells += [f"{_fmt(m.get('f1@calibrated'))} (t={m.get('threshold_calibrated', 0):.2f})", _fmt(m.get("iou@calibrated"))]
    L.append("| " + " | ".join(cells) + " |")
    table = pub.get("loss_table", {})
    if table:
        L += ["", f"Seed Table 5.2 ({SEED_REF}):", "",
              "| threshold | F1 loss F1 | F1 loss IoU | WBCE F1 | WBCE IoU | BCE F1 | BCE IoU |", "|---|---|---|---|---|---|---|"]
        for j, t in enumerate(table.get("thresholds", [])):
            cells = [f"{t:.2f}"]
            for k in ("f1_loss", "wbce_loss", "bce_loss"):
                cells += [_fmt(table[k]["f1"][j]), _fmt(table[k]["iou"][j])]
            L.append("| " + " | ".join(cells) + " |")
    L += ["", f"![study 3](figures/volumetric/{FIGURES[2]})", ""]
    # point / mesh decoders
    pts = [(n, i) for n, i in metrics.get("runs", {}).items() if i.get("output") in ("points", "mesh")]
    if pts:
        tau = next((k for k in _get(metrics, pts[0][1]["model_key"], pts[0][1]["loss"]) if k.startswith("fscore@")), "fscore")
        L += ["### M2D point and mesh decoders (leafless input)", "",
              f"| run | loss | Chamfer (L2, sum of both directions, grid-cube units) | {tau} | EMD | voxelised F1 |",
              "|---|---|---|---|---|---|"]
        for n, i in pts:
            m = _get(metrics, i["model_key"], i["loss"])
            L.append(f"| {n} | {i['loss']} | {_fmt(m.get('chamfer'))} | {_fmt(m.get(tau))} | {_fmt(m.get('emd'))} | "
                     f"{_fmt(m.get('f1@0.5'))} |")
        L.append("")
    # real trees
    rt = metrics.get("real_trees")
    if rt:
        L += ["### Sim to real: laser-scanned trees", "",
              f"{rt.get('n_scans')} AdTree scans (Du et al., Remote Sensing 2019, GPL-3.0), normalised into the unit cube, "
              f"seen from {rt.get('n_samples') // max(1, rt.get('n_scans', 1))} ring views each (open3d hidden-point removal), "
              f"turned into partial grids the same way as the synthetic inputs and completed by `{rt.get('run')}` trained "
              f"on synthetic trees only (threshold calibrated on the synthetic validation split). The target is the "
              f"voxelised full scan, which is itself incomplete: a scanner misses self-occluded parts, so some correct "
              f"completions count as false positives. The input shows {_pct(rt.get('skeleton_seen_share'))} of the scan's voxels.", "",
              _header(ts)]
        for name, m in rt.get("baselines", {}).items():
            L.append(_row(f"baseline: {name}", m, ts))
        L.append(_row(f"{rt.get('run')} (sim-to-real)", rt, ts))
        L.append("")
    L += ["### Findings", ""] + [f"- {s}" for s in findings(metrics)] + [""]
    L += [f"![qualitative](figures/volumetric/{FIGURES[3]})", "",
          "Qualitative test trees: the leafy input view, the partial grid (green occupied, grey a sample of the unknown "
          "voxels), the main run's prediction at its calibrated threshold and the ground truth.", ""]
    return "\n".join(L)


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"
