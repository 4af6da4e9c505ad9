"""The poses section of the report: metrics table, published reference rows, camera and error figures."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402
from reconbench.atomic import atomic_path  # noqa: E402
from reconbench.config import REPO_ROOT  # noqa: E402
from reconbench.metrics.poses import pair_errors  # noqa: E402
from reconbench.tables import esc, fmt, md_table, published, published_path  # noqa: E402

FIG_REL = "figures/poses"


def _fmt(v, scale: float = 1.0, digits: int = 3) -> str:
    return fmt(v, scale, digits)


def metrics_table(metrics: dict) -> list[str]:
    rows = []
    for name, m in sorted(metrics.get("scenes", {}).items()):
        reg = f"{m['num_registered']}/{m['num_images']}" if "num_registered" in m else "n/a"
        rows.append([name, m.get("status", "?"), reg, _fmt(m.get("auc@5")), _fmt(m.get("auc@10")),
                     _fmt(m.get("auc@20")), _fmt(m.get("center_err_median_m"), 1000, 1),
                     _fmt(m.get("center_err_max_m"), 1000, 1), _fmt(m.get("center_err_rel"), 1, 5),
                     _fmt(m.get("reproj_err_px"), 1, 2), _fmt(m.get("sec_per_image"), 1, 1),
                     _uncalibrated(m.get("uncalibrated")), m.get("reason", "")])
    return md_table(["scene", "status", "registered", "AUC@5", "AUC@10", "AUC@20", "centre err median (mm)",
                     "max (mm)", "median / extent", "reproj (px)", "s / image",
                     "uncalibrated AUC@5 / centre err (mm)", "note"], rows)


def _uncalibrated(u: dict | None) -> str:
    if not u:
        return "n/a"
    return f"{_fmt(u.get('auc@5'))} / {_fmt(u.get('center_err_median_m'), 1000, 1)}"


def published_rows(root: Path = REPO_ROOT) -> list[str]:
    """Reference rows of relative_pose_auc (two-view pose on other data), or a note if the file is absent."""
    ref = published(root, "relative_pose_auc")
    if not ref:
        return [f"(published reference numbers not found at {esc(published_path(root))})"]
    rows = [[f"{method} (published)", dataset, *vals] for dataset in ("realestate10k", "acid")
            for method, vals in (ref.get(dataset) or {}).items()]
    return md_table(["published, RealEstate10K/ACID, other data", "dataset", "AUC@5", "AUC@10", "AUC@20"], rows)


def _pca_axes(points: np.ndarray) -> np.ndarray:
    """(3, 3) rows = principal axes of (N, 3) points, largest spread first."""
    c = points - points.mean(0)
    _, _, Vt = np.linalg.svd(c, full_matrices=True)
    return Vt


def camera_figure(name: str, centers: dict, path: Path) -> None:
    """Top and side view of GT vs Sim(3)-aligned estimated camera centres, in the GT principal axes."""
    gt, est, views = centers["gt"], centers["est"], centers["view"]
    axes = _pca_axes(gt)
    g, e = (gt - gt.mean(0)) @ axes.T, (est - gt.mean(0)) @ axes.T
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    for a, (u, v), title in ((ax[0], (0, 1), "top view (principal axes 1-2)"), (ax[1], (0, 2), "side view (axes 1-3)")):
        a.scatter(g[:, u], g[:, v], s=50, facecolors="none", edgecolors="k", label="ground truth")
        ok = np.all(np.isfinite(e), axis=1)
        a.scatter(e[ok, u], e[ok, v], s=14, c="tab:red", label="SfM (aligned)")
        for k in range(len(views)):
            a.annotate(str(views[k]), (g[k, u], g[k, v]), fontsize=7, xytext=(3, 3), textcoords="offset points")
            if ok[k]:
                a.plot([g[k, u], e[k, u]], [g[k, v], e[k, v]], "r-", lw=0.8)
        a.set_title(title)
        a.set_aspect("equal", adjustable="datalim")
        a.set_xlabel("m")
    ax[0].legend(fontsize=8)
    fig.suptitle(f"{name}: camera centres")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def error_figure(errors: dict[str, np.ndarray], path: Path) -> None:
    """Cumulative share of view pairs with max(rotation, translation) error below x, per scene."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, err in sorted(errors.items()):
        finite = np.sort(err[np.isfinite(err)])
        recall = np.arange(1, len(finite) + 1) / max(len(err), 1)
        ax.step(np.r_[0.0, np.minimum(finite, 25.0), 25.0], np.r_[0.0, recall, recall[-1] if len(recall) else 0.0],
                where="post", label=f"{name} ({len(err)} pairs)")
    for t in (5, 10, 20):
        ax.axvline(t, color="grey", lw=0.6, ls="--")
    ax.set_xlim(0, 25)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("pair error = max(rotation, translation angle) [deg]")
    ax.set_ylabel("share of pairs")
    ax.legend(fontsize=7)
    ax.set_title("relative pose error, cumulative")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


def _read_centers(path: Path) -> dict | None:
    if not path.is_file():
        return None
    t = pq.read_table(path).to_pydict()
    return {"view": t["view"], "gt": np.array(t["gt"], float).reshape(-1, 3),
            "est": np.array([v if v is not None else [np.nan] * 3 for v in t["est_aligned"]], float).reshape(-1, 3)}


def section(metrics: dict, poses_root: Path, fig_dir: Path, root: Path = REPO_ROOT) -> str:
    """Markdown of the report's poses section; figures are written to fig_dir and linked as figures/poses/."""
    poses_root, fig_dir = Path(poses_root), Path(fig_dir)
    fig_dir.mkdir(parents=True, exist_ok=True)
    out = ["## Camera poses (pycolmap SfM)", "",
           "Relative-pose AUC at 5/10/20 degrees over all view pairs (pair error = max of the rotation angle and "
           "the translation-direction angle; pairs with an unregistered view count as failures); camera-centre "
           "error after a Sim(3) Umeyama alignment of the registered centres onto ground truth (extent = largest "
           "distance between two ground-truth centres); mean reprojection error of the sparse model; wall seconds "
           "of feature extraction, matching and mapping per image. \"uncalibrated\": the same scene run without "
           "ground-truth K (self-calibration with a final bundle adjustment of the shared intrinsics).", "",
           *metrics_table(metrics), "",
           "Reference (two-view relative pose from the seed documents, measured on other data, not a target):", "",
           *published_rows(root), ""]
    pair_errs = {}
    for name in sorted(metrics.get("scenes", {})):
        pairs_path = poses_root / name / "pairs.parquet"
        if pairs_path.is_file():
            t = pq.read_table(pairs_path).to_pydict()
            table = np.stack([t["i"], t["j"], t["rot_err_deg"], t["trans_err_deg"]], axis=1).astype(float)
            pair_errs[name] = pair_errors(table)
        centers = _read_centers(poses_root / name / "centers.parquet")
        if centers is not None and len(centers["view"]) >= 3:
            camera_figure(name, centers, fig_dir / f"cameras_{name}.png")
            out += [f"![{esc(name)} cameras]({FIG_REL}/cameras_{name}.png)", ""]
    if pair_errs:
        error_figure(pair_errs, fig_dir / "pair_errors.png")
        out += [f"![relative pose errors]({FIG_REL}/pair_errors.png)", ""]
    return "\n".join(out)
