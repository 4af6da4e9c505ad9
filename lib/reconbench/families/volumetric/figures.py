"""The volumetric family's figures (written by evaluate@volumetric into data/eval/volumetric/figures/):
F1/IoU-vs-threshold curves of the seed's three studies and a qualitative figure of test trees."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reconbench.config import REPO_ROOT
from reconbench.tables import published

FIGURES = ("study1_m2d_vs_m3d.png", "study2_architectures.png", "study3_losses.png", "qualitative.png",
           "threshold_stability.png", "train_vs_val.png")
STUDY2 = (("m3d_s", "M3D-S (skips)"), ("m3d_ns", "M3D-NS (no skips)"), ("m3d_d", "M3D-D (deeper)"))
STUDY3 = (("f1", "F1 loss"), ("wbce", "WBCE"), ("bce", "BCE"), ("hybrid", "hybrid WBCE+F1"))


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
    """Rendered-input runs (the studies) whose curve info matches every key of `match`."""
    match = {"input": "render", **match}
    return [(n, c) for n, c in curves["runs"].items() if all(c.get(k, "render" if k == "input" else None) == v
                                                            for k, v in match.items())]


def threshold_stability_figure(curves: dict, path: Path) -> None:
    """F1 vs threshold of every rendered-input voxel run on one axis: M3D solid, M2D dashed, the seed's
    threshold band [0.3, 0.55] shaded (the stability claims are read off this band)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.axvspan(0.3, 0.55, color="0.9", label="seed thresholds 0.3-0.55")
    for n, c in _runs_where(curves, output="voxel"):
        ax.plot(c["thresholds"], c["f1"], "--" if c.get("model", "").startswith("m2d") else "-",
                label=f"{n} ({c.get('loss')})")
    ax.set_xlabel("threshold t")
    ax.set_ylabel("F1 (test split)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2)
    ax.set_title("Threshold stability per model and loss (M2D dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def train_vs_val_figure(metrics: dict, path: Path) -> None:
    """Best-threshold F1 on a fixed spread of training samples (dashed) and on the validation trees (solid)
    over the training steps, per M3D architecture run that logged both."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, (n, m) in enumerate((n, m) for n, m in metrics.get("runs", {}).items() if m.get("train_vs_val")):
        h = m["train_vs_val"]
        steps = [r["step"] for r in h]
        ax.plot(steps, [r["train_f1_best"] for r in h], "--", color=f"C{k}", label=f"{n} train")
        ax.plot(steps, [r["val_f1_best"] for r in h], "-", color=f"C{k}", label=f"{n} validation")
    ax.set_xlabel("training step")
    ax.set_ylabel("F1 at the best of 6 thresholds")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    if ax.get_lines():
        ax.legend(fontsize=6, ncol=2)
    else:
        ax.text(0.5, 0.5, "no run logged train and validation F1", ha="center", transform=ax.transAxes)
    ax.set_title("Train vs held-out F1 over training")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def make_figures(metrics: dict, curves: dict, test, preds: dict, cfg, fig_dir: Path) -> None:
    """The three studies' F1/IoU-vs-threshold figures and the qualitative figure, into fig_dir."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    pub = published(REPO_ROOT, "tree_reconstruction")
    ts_paper = (pub.get("loss_table") or {}).get("thresholds", [0.3, 0.4, 0.5, 0.55])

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
            a.plot(ts_paper, ref["f1"], "x--", color=color, alpha=0.6, label=f"seed {label}")
            b.plot(ts_paper, ref["iou"], "x--", color=color, alpha=0.6)
    add_baselines(a, b)
    _finish(fig, (a, b), fig_dir / FIGURES[2], "Study 3: loss functions for M3D-S (dashed: seed Table 5.2)")
    plt.close(fig)
    qualitative_figure(metrics, test, preds, cfg, fig_dir / FIGURES[3])
    threshold_stability_figure(curves, fig_dir / FIGURES[4])
    train_vs_val_figure(metrics, fig_dir / FIGURES[5])


def _voxel_scatter(ax, grid: np.ndarray, color, alpha=1.0, size=None) -> None:
    z, y, x = np.nonzero(grid)
    size = size or (180.0 / grid.shape[0]) ** 2 / 4   # about one voxel wide in a 3-inch panel
    ax.scatter(x, y, z, s=size, c=color, alpha=alpha, marker="s", linewidths=0, depthshade=True)


def qualitative_figure(metrics: dict, test, preds: dict, cfg, path: Path) -> None:
    """A few test trees: input view, partial grid, main-run prediction (calibrated t), ground truth."""
    import matplotlib.pyplot as plt

    main = "m3d_s_wbce" if "m3d_s_wbce" in preds else next(iter(preds), None)
    n = min(cfg.eval.n_figure_trees, len(test))
    if main is None or n == 0:
        return
    t = metrics["runs"][main]["threshold_calibrated"]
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
