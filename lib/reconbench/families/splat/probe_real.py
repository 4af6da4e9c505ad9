"""Forgetting measured on real images no model saw: the mOSD tabletop frames (`../shared/data/rgbd_osd_tabletop`,
read by path at evaluation time; `splat.eval.probe_frames`).

Frames: `rgb/NAME.png` and `labels/NAME.png` (uint16: 0 unlabelled, 1-9 background surfaces, >= 10 objects,
object id = label // 10; the folder's README). Each frame is centre-cropped to a square and resized to the
backbone's input size; features are the backbone's last-layer patch tokens (g x g per frame), and each token
gets the label share of its patch: object when > 50% of its labelled pixels are objects, background otherwise,
ignored when less than half its pixels are labelled; its instance is the majority object id.

Per run (the teacher = the frozen 2D teacher; each student = its backbone as a single-view network, LoRA merged):
- linear CKA (`metrics.features.linear_cka`) between the student's and the teacher's tokens over all frames;
- object-vs-background probe: a logistic regression trained on the *teacher's* tokens of the even-numbered frames
  (sorted by name), applied unchanged to each run's tokens of the odd frames (balanced accuracy); a drop is
  forgetting in the teacher's coordinates. The standard linear probe (refit on the run's own tokens) is reported
  beside it;
- instances: AUC of token cosine similarity for same-object vs different-object token pairs within a frame;
- 95% intervals from a bootstrap over frames (the same resamples for every run, so differences are paired).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from reconbench.metrics.features import linear_cka

log = logging.getLogger("reconbench.splat.probe_real")


@dataclass
class Frames:
    names: list[str]
    images: np.ndarray      # [F, S, S, 3] uint8
    fg: np.ndarray          # [F, g*g] 1 object, 0 background, -1 ignored
    inst: np.ndarray        # [F, g*g] object id (label // 10), -1 none


def read_frames(folder: Path, size: int, grid: int) -> Frames | None:
    """The labelled frames of `folder` (None, with one log line, when it or its rgb/labels folders are missing)."""
    folder = Path(folder)
    rgb_dir, lab_dir = folder / "rgb", folder / "labels"
    if not rgb_dir.is_dir() or not lab_dir.is_dir():
        log.info("splat eval: probe frames %s not found (rgb/ and labels/); the real-image forgetting probe is skipped",
                 folder)
        return None
    names = sorted(p.stem for p in rgb_dir.glob("*.png") if (lab_dir / p.name).is_file())
    if len(names) < 4:
        log.info("splat eval: %s has %d labelled frames (< 4); the real-image forgetting probe is skipped", folder, len(names))
        return None
    imgs, fgs, insts = [], [], []
    for n in names:
        rgb = np.asarray(Image.open(rgb_dir / f"{n}.png").convert("RGB"))
        lab = np.asarray(Image.open(lab_dir / f"{n}.png")).astype(np.int64)
        if lab.shape != rgb.shape[:2]:
            raise ValueError(f"{lab_dir / n}.png: labels {lab.shape} do not match the image {rgb.shape[:2]}")
        H, W = lab.shape
        side = min(H, W) // grid * grid
        y0, x0 = (H - side) // 2, (W - side) // 2
        rgb, lab = rgb[y0:y0 + side, x0:x0 + side], lab[y0:y0 + side, x0:x0 + side]
        imgs.append(np.asarray(Image.fromarray(rgb).resize((size, size), Image.Resampling.BOX)))
        p = side // grid
        cells = lab.reshape(grid, p, grid, p).transpose(0, 2, 1, 3).reshape(grid * grid, p * p)
        labelled = (cells > 0).mean(1)
        obj = ((cells >= 10).sum(1) / np.maximum((cells > 0).sum(1), 1))
        fgs.append(np.where(labelled < 0.5, -1, (obj > 0.5).astype(np.int64)))
        ids = np.where(cells >= 10, cells // 10, 0)
        maj = np.array([np.bincount(c[c > 0]).argmax() if (c > 0).any() else -1 for c in ids])
        insts.append(np.where(fgs[-1] == 1, maj, -1))
    return Frames(names, np.stack(imgs), np.stack(fgs), np.stack(insts))


def tokens(vit, images: np.ndarray) -> np.ndarray:
    """[F, g*g, C]: the backbone's last-layer patch tokens of every frame (no grad)."""
    with torch.no_grad():
        x = torch.as_tensor(images).permute(0, 3, 1, 2).float().div(255)
        f = torch.cat([vit.features(x[i:i + 16]) for i in range(0, len(x), 16)])
    return f.flatten(2).transpose(1, 2).numpy().astype(np.float64)


def fit_logistic(x: np.ndarray, y: np.ndarray, steps: int = 300, lr: float = 0.1, l2: float = 1e-3, seed: int = 0):
    """Logistic regression on standardised x [n, C], y in {0, 1}: (w, b, mu, sd), class-balanced loss."""
    mu, sd = x.mean(0), x.std(0) + 1e-6
    X = torch.as_tensor((x - mu) / sd, dtype=torch.float32)
    Y = torch.as_tensor(y, dtype=torch.float32)
    pos = float(Y.mean().clamp(1e-3, 1 - 1e-3))
    weight = torch.where(Y > 0, 0.5 / pos, 0.5 / (1 - pos))
    torch.manual_seed(seed)
    w = torch.zeros(X.shape[1], requires_grad=True)
    b = torch.zeros((), requires_grad=True)
    opt = torch.optim.Adam([w, b], lr=lr)
    for _ in range(steps):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(X @ w + b, Y, weight=weight) + l2 * (w ** 2).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()
    return w.detach().numpy().astype(np.float64), float(b.detach()), mu, sd


def balanced_accuracy(pred: np.ndarray, y: np.ndarray) -> float:
    """Mean of the per-class recalls over the classes present (object, background)."""
    r = [float((pred[y == c] == c).mean()) for c in (0, 1) if (y == c).any()]
    return float(np.mean(r)) if r else float("nan")


def pair_auc(feat: np.ndarray, inst: np.ndarray) -> float:
    """AUC of cosine similarity separating same-instance from different-instance object-token pairs of one frame
    (NaN without both kinds of pair). Ties count one half (Mann-Whitney)."""
    keep = inst >= 0
    f, ids = feat[keep], inst[keep]
    if len(ids) < 3:
        return float("nan")
    f = f / (np.linalg.norm(f, axis=1, keepdims=True) + 1e-12)
    s = f @ f.T
    iu = np.triu_indices(len(ids), 1)
    sim, same = s[iu], (ids[:, None] == ids[None])[iu]
    if same.all() or not same.any():
        return float("nan")
    _, inv, counts = np.unique(sim, return_inverse=True, return_counts=True)
    ranks = (np.cumsum(counts) - (counts - 1) / 2.0)[inv]        # 1-based ranks, ties averaged
    n1, n0 = same.sum(), (~same).sum()
    return float((ranks[same].sum() - n1 * (n1 + 1) / 2) / (n1 * n0))


def cka_resampled(x: np.ndarray, y: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Linear CKA (`metrics.features.linear_cka`) of frame-grouped features x [F, P, p], y [F, P, q] for many
    resamples of the frames at once: counts [B, F] (how often each frame is drawn) -> [B]. From per-frame
    moments (X_f^T Y_f, X_f^T X_f, Y_f^T Y_f, column sums), so a resample costs a weighted sum, not a pass
    over its tokens; with counts all 1 it equals linear_cka of the stacked tokens."""
    F_, P = x.shape[:2]
    mom = {}
    for k, (a, b) in {"xy": (x, y), "xx": (x, x), "yy": (y, y)}.items():
        mom[k] = np.einsum("fpi,fpj->fij", a, b).reshape(F_, -1)
    sx, sy = x.sum(1), y.sum(1)
    c = counts.astype(np.float64)
    n = c.sum(1) * P

    def centred(k, sa, sb):
        m = (c @ mom[k]).reshape(len(c), sa.shape[1], sb.shape[1])
        ma, mb = c @ sa, c @ sb
        return m - ma[:, :, None] * mb[:, None, :] / n[:, None, None]

    cxy, cxx, cyy = centred("xy", sx, sy), centred("xx", sx, sx), centred("yy", sy, sy)
    return (cxy ** 2).sum((1, 2)) / (np.sqrt((cxx ** 2).sum((1, 2))) * np.sqrt((cyy ** 2).sum((1, 2))))


def _interval(values: np.ndarray) -> list[float]:
    v = values[np.isfinite(values)]
    return [float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5))] if len(v) else [float("nan")] * 2


def forgetting(teacher_vit, students: dict, frames: Frames, n_boot: int = 500, seed: int = 0) -> dict:
    """Per run (the teacher under "teacher"): CKA to the teacher, probe balanced accuracies (teacher's probe
    applied; refit), instance-pair AUC, each with a 95% bootstrap interval over frames, and the paired differences
    to the teacher."""
    Ft = tokens(teacher_vit, frames.images)
    F_, P, C = Ft.shape
    train = np.arange(F_) % 2 == 0
    test = ~train
    fg = frames.fg

    def flat(feat, mask):
        x, y = feat[mask].reshape(-1, feat.shape[-1]), fg[mask].reshape(-1)
        return x[y >= 0], y[y >= 0]

    xt, yt = flat(Ft, train)
    w, b, mu, sd = fit_logistic(xt, yt, seed=seed)
    rng = np.random.default_rng(seed)
    test_idx = np.nonzero(test)[0]
    boots_test = [rng.choice(test_idx, size=len(test_idx), replace=True) for _ in range(n_boot)]
    boots_all = [rng.choice(F_, size=F_, replace=True) for _ in range(n_boot)]
    counts_all = np.stack([np.bincount(i, minlength=F_) for i in boots_all])

    def per_frame_acc(feat, w_, b_, mu_, sd_):
        """[F] balanced accuracy terms per frame: correct counts per class and totals (for pooled resamples)."""
        pred = ((((feat - mu_) / sd_) @ w_ + b_) > 0).astype(np.int64)        # [F, P]
        out = np.zeros((F_, 4))
        for c in (0, 1):
            m = fg == c
            out[:, 2 * c] = ((pred == c) & m).sum(1)
            out[:, 2 * c + 1] = m.sum(1)
        return out

    def pooled_bacc(terms, idx):
        t = terms[idx].sum(0)
        r = [t[2 * c] / t[2 * c + 1] for c in (0, 1) if t[2 * c + 1] > 0]
        return float(np.mean(r)) if r else float("nan")

    results = {}
    runs = {"teacher": teacher_vit, **students}
    t_terms = None
    t_auc = None
    boot: dict[str, dict] = {}
    for name, vit in runs.items():
        Fs = Ft if name == "teacher" else tokens(vit, frames.images)
        applied = per_frame_acc(Fs, w, b, mu, sd)
        xs, ys = flat(Fs, train)
        w2, b2, mu2, sd2 = fit_logistic(xs, ys, seed=seed)
        refit = per_frame_acc(Fs, w2, b2, mu2, sd2)
        auc = np.array([pair_auc(Fs[i], frames.inst[i]) for i in range(F_)])
        cka = linear_cka(Fs.reshape(-1, C), Ft.reshape(-1, C))
        cka_b = cka_resampled(Fs, Ft, counts_all)
        app_b = np.array([pooled_bacc(applied, i) for i in boots_test])
        ref_b = np.array([pooled_bacc(refit, i) for i in boots_test])
        auc_b = np.array([np.nanmean(auc[i]) if np.isfinite(auc[i]).any() else np.nan for i in boots_all])
        row = {"cka": cka, "cka_ci": _interval(cka_b),
               "probe_applied": pooled_bacc(applied, test_idx), "probe_applied_ci": _interval(app_b),
               "probe_refit": pooled_bacc(refit, test_idx), "probe_refit_ci": _interval(ref_b),
               "instance_auc": float(np.nanmean(auc)) if np.isfinite(auc).any() else None,
               "instance_auc_ci": _interval(auc_b)}
        boot[name] = {"cka": cka_b, "probe_applied": app_b, "probe_refit": ref_b}
        if name == "teacher":
            t_terms, t_auc = (app_b, ref_b), auc_b
        else:
            for key, (mine, base) in {"probe_applied": (app_b, t_terms[0]), "probe_refit": (ref_b, t_terms[1]),
                                      "instance_auc": (auc_b, t_auc)}.items():
                row[f"{key}_diff"] = None if row[key] is None or results["teacher"][key] is None else \
                    float(row[key] - results["teacher"][key])
                row[f"{key}_diff_ci"] = _interval(mine - base)
        results[name] = row
    # paired differences between the students (same resamples): "a-b": {metric: {diff, ci}}
    names = list(students)
    results["pairs"] = {f"{a}-{b}": {k: {"diff": float(results[a][k] - results[b][k]),
                                          "ci": _interval(boot[a][k] - boot[b][k])}
                                      for k in ("cka", "probe_applied", "probe_refit")}
                        for i, a in enumerate(names) for b in names[i + 1:]}
    results["frames"] = {"n": int(F_), "train": int(train.sum()), "test": int(test.sum()), "tokens_per_frame": int(P),
                         "object_share": float((fg == 1).sum() / max((fg >= 0).sum(), 1)), "bootstrap": n_boot}
    return results
