"""Point-cloud metrics: Chamfer, density-aware Chamfer, F-score, DTU accuracy / completeness, EMD.

All functions take `(N, 3)` arrays in scene units (metres) and use scipy's cKDTree for nearest
neighbours. Distances are Euclidean (not squared) unless a function says otherwise.

Used by the MVS family (fused clouds vs. mesh samples) and the volumetric family (predicted vs.
ground-truth points), so nothing here knows about either.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _check_points(p: np.ndarray, name: str, allow_empty: bool = False) -> np.ndarray:
    p = np.asarray(p, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name}: expected an (N, 3) point array, got shape {p.shape}")
    if not allow_empty and len(p) == 0:
        raise ValueError(f"{name}: point cloud is empty; a metric against an empty cloud is undefined")
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name}: {int((~np.isfinite(p)).any(axis=1).sum())} points are NaN/inf; drop them first")
    return p


def nearest_distances(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Distance from every point of `src` (N, 3) to its nearest neighbour in `dst` (M, 3) -> (N,).

    >>> nearest_distances(np.array([[0., 0., 0.], [3., 0., 0.]]), np.array([[0., 4., 0.], [3., 0., 1.]]))
    array([3.16227766, 1.        ])
    """
    src = _check_points(src, "src", allow_empty=True)
    dst = _check_points(dst, "dst")
    if len(src) == 0:
        return np.zeros(0)
    d, _ = cKDTree(dst).query(src, k=1)
    return d


def thin(points: np.ndarray, spacing: float) -> np.ndarray:
    """Grid thinning (the non-DTU option of `prepare_clouds`): thin `points` (N, 3) so that at most one point is kept per cubic cell of edge `spacing` -> (M, 3).

    The kept point in each cell is the one closest to the cell's centroid of points, so the result is
    a subset of the input (no averaging that would smooth a surface) and independent of point order.
    spacing <= 0 returns the points unchanged.
    """
    points = _check_points(points, "points", allow_empty=True)
    if spacing <= 0 or len(points) == 0:
        return points
    cells = np.floor(points / spacing).astype(np.int64)
    _, inverse = np.unique(cells, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    n_cells = int(inverse.max()) + 1
    centroid = np.zeros((n_cells, 3))
    np.add.at(centroid, inverse, points)
    centroid /= np.bincount(inverse, minlength=n_cells)[:, None]
    # rounded so that summation-order noise in the centroid cannot change the winner
    dist = np.round(np.linalg.norm(points - centroid[inverse], axis=1) / spacing, 9)
    # sort by cell, then distance to the cell's centroid, then coordinates (ties); first row per cell wins
    order = np.lexsort((points[:, 2], points[:, 1], points[:, 0], dist, inverse))
    first = np.ones(len(order), dtype=bool)
    first[1:] = inverse[order][1:] != inverse[order][:-1]
    return points[np.sort(order[first])]


def chamfer(pred: np.ndarray, gt: np.ndarray, squared: bool = False) -> float:
    """Symmetric Chamfer distance, the SUM of the two mean nearest-neighbour distances.

    CD = mean_{p in pred} min_{g in gt} d(p, g) + mean_{g in gt} min_{p in pred} d(g, p),
    with d Euclidean, or squared Euclidean when `squared=True` (the PyTorch3D / PSGN convention).

    >>> chamfer(np.zeros((1, 3)), np.array([[0., 0., 2.]]))
    4.0
    >>> chamfer(np.zeros((1, 3)), np.array([[0., 0., 2.]]), squared=True)
    8.0
    """
    a = nearest_distances(pred, gt)
    b = nearest_distances(gt, pred)
    if squared:
        a, b = a**2, b**2
    return float(a.mean() + b.mean())


THINNING = ("radius", "grid")


def thin_radius(points: np.ndarray, radius: float) -> np.ndarray:
    """Greedy radius thinning, as DTU's evaluation code does (jzhangbs/DTUeval-python) -> (M, 3).

    Points are visited in input order; a point still present is kept and every other point within
    `radius` of it (distance <= radius, the boundary included as in a KD-tree ball query) is dropped.
    Kept points are therefore more than `radius` apart, and every input point lies within `radius` of
    a kept one. The result is a subset of the input in input order. DTU shuffles the points first
    without a seed, so its thinning varies between runs; here the order is the caller's (deterministic).
    radius <= 0 returns the points unchanged.

    >>> thin_radius(np.array([[0., 0, 0], [0.5, 0, 0], [1.2, 0, 0], [1.6, 0, 0]]), 0.6)
    array([[0. , 0. , 0. ],
           [1.2, 0. , 0. ]])
    """
    points = _check_points(points, "points", allow_empty=True)
    if radius <= 0 or len(points) == 0:
        return points
    tree = cKDTree(points)
    keep = np.ones(len(points), dtype=bool)
    # only a kept point's ball matters: a dropped point never removes anything (as in DTU's loop)
    for i in range(len(points)):
        if keep[i]:
            keep[tree.query_ball_point(points[i], radius)] = False
            keep[i] = True
    return points[keep]


def prepare_clouds(pred: np.ndarray, gt: np.ndarray, spacing: float | None,
                   thinning: str = "radius") -> tuple[np.ndarray, np.ndarray]:
    """The clouds that accuracy / completeness and the F-score compare -> (pred', gt').

    thinning="radius" (DTU's procedure, the default): the prediction thinned greedily by radius
    `spacing` (`thin_radius`), the ground truth as is. thinning="grid": both clouds thinned to one
    point per cubic cell of edge `spacing` (`thin`). spacing None or 0: neither is thinned.
    """
    if thinning not in THINNING:
        raise ValueError(f"thinning must be one of {THINNING}, got {thinning!r}")
    pred = _check_points(pred, "pred", allow_empty=True)
    gt = _check_points(gt, "gt", allow_empty=True)
    if not spacing:
        return pred, gt
    if thinning == "radius":
        return thin_radius(pred, spacing), gt
    return thin(pred, spacing), thin(gt, spacing)


def fscore(pred: np.ndarray, gt: np.ndarray, tau: float) -> tuple[float, float, float]:
    """F-score at distance threshold `tau` (Tanks and Temples) -> (precision, recall, F).

    P = share of predicted points closer than tau to GT (d < tau, strict, as Tanks and Temples'
    evaluation), R = share of GT points closer than tau to the prediction, F = 2PR / (P + R) (0 when
    P + R = 0). An empty prediction scores (0, 0, 0). No thinning here: see `prepare_clouds`.

    >>> fscore(np.array([[0., 0, 0], [0, 0, 1]]), np.array([[0., 0, 0.5]]), tau=0.5)   # d = 0.5 is not < 0.5
    (0.0, 0.0, 0.0)
    """
    if tau <= 0:
        raise ValueError(f"fscore: tau must be positive, got {tau}")
    gt = _check_points(gt, "gt")
    pred = _check_points(pred, "pred", allow_empty=True)
    if len(pred) == 0:
        return 0.0, 0.0, 0.0
    return fscore_of(nearest_distances(pred, gt), nearest_distances(gt, pred), tau)


def fscore_of(d_acc: np.ndarray, d_comp: np.ndarray, tau: float) -> tuple[float, float, float]:
    """`fscore` from the nearest distances pred -> GT (d_acc) and GT -> pred (d_comp), both non-empty.

    >>> fscore_of(np.array([0.1, 0.9]), np.array([0.2]), tau=0.5)
    (0.5, 1.0, 0.6666666666666666)
    """
    p = float((d_acc < tau).mean())
    r = float((d_comp < tau).mean())
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return p, r, f


def accuracy_completeness(pred: np.ndarray, gt: np.ndarray, spacing: float | None = None,
                          outlier_cut: float | None = None, thinning: str = "radius"
                          ) -> tuple[float, float, float]:
    """DTU accuracy, completeness and overall -> (acc, comp, overall), in input units.

    By DTU's own procedure (jzhangbs/DTUeval-python `eval.py`, without its observation masks):
    1. the prediction is thinned greedily by radius `spacing` and the ground truth is left as is
       (thinning="radius"; "grid" thins both to one point per cell, the older convention here;
       spacing None = no thinning), see `prepare_clouds`;
    2. acc  = mean over the thinned predicted points of the distance d to the nearest GT point,
       comp = mean over GT points of the distance d to the nearest thinned predicted point,
       each mean over the distances d < `outlier_cut` only (strict: d equal to the cut is excluded;
       excluded, not clamped; None = keep all);
    3. overall = (acc + comp) / 2.

    If every distance of one direction is at or beyond the cut, that mean is NaN (nothing to average);
    callers report it as missing. Empty inputs raise ValueError.

    >>> accuracy_completeness(np.array([[0., 0., 0.], [9., 0., 0.]]), np.array([[0., 0., 1.]]), outlier_cut=5.0)
    (1.0, 1.0, 1.0)
    """
    pred = _check_points(pred, "pred")
    gt = _check_points(gt, "gt")
    pred, gt = prepare_clouds(pred, gt, spacing, thinning)
    return cut_means(nearest_distances(pred, gt), nearest_distances(gt, pred), outlier_cut)


def cut_means(d_acc: np.ndarray, d_comp: np.ndarray, outlier_cut: float | None) -> tuple[float, float, float]:
    """(acc, comp, overall) of `accuracy_completeness` from the nearest distances pred -> GT (d_acc) and
    GT -> pred (d_comp): means over the distances < outlier_cut (None: all), NaN where none is.

    >>> cut_means(np.array([0.0, 9.0]), np.array([1.0]), 5.0)
    (0.0, 1.0, 0.5)
    """
    if outlier_cut is not None:
        d_acc = d_acc[d_acc < outlier_cut]
        d_comp = d_comp[d_comp < outlier_cut]
    acc = float(d_acc.mean()) if len(d_acc) else float("nan")
    comp = float(d_comp.mean()) if len(d_comp) else float("nan")
    return acc, comp, 0.5 * (acc + comp)


def density_aware_chamfer(pred: np.ndarray, gt: np.ndarray, alpha: float, squared: bool = False) -> float:
    """Density-aware Chamfer distance (Wu et al. 2021, "Density-aware Chamfer Distance as a
    Comprehensive Metric for Point Cloud Completion"), in [0, 1):

        DCD = 1/2 [ mean_{x in S1} (1 - exp(-alpha d(x, y^)) / n_y^)
                  + mean_{y in S2} (1 - exp(-alpha d(y, x^)) / n_x^) ]

    S1 = pred, S2 = gt, y^ = the nearest neighbour of x in S2, n_y^ = how many points of S1 have y^
    as their nearest neighbour (and symmetrically), so points crowding onto one neighbour score worse
    than the plain Chamfer says. d is Euclidean, or squared Euclidean with `squared=True` (what the
    authors' code feeds to exp); alpha > 0 is in 1 / units of d. Ties between equidistant
    neighbours go to the one scipy's cKDTree returns.

    >>> density_aware_chamfer(np.zeros((1, 3)), np.zeros((1, 3)), alpha=10.0)
    0.0
    >>> density_aware_chamfer(np.zeros((2, 3)), np.zeros((1, 3)), alpha=10.0)   # 2 points share 1 neighbour
    0.25
    """
    if not alpha > 0:
        raise ValueError(f"density_aware_chamfer: alpha must be > 0, got {alpha}")
    pred = _check_points(pred, "pred")
    gt = _check_points(gt, "gt")

    def one_side(query: np.ndarray, ref: np.ndarray) -> float:
        d, idx = cKDTree(ref).query(query, k=1)
        n = np.bincount(idx, minlength=len(ref))[idx]                 # (Q,) >= 1
        return float(np.mean(1.0 - np.exp(-alpha * (d**2 if squared else d)) / n))

    return 0.5 * (one_side(pred, gt) + one_side(gt, pred))


def emd(pred: np.ndarray, gt: np.ndarray) -> float:
    """Exact Earth Mover's distance between two clouds of equal size n (uniform weights):

        EMD = min over bijections phi: pred -> gt of (1/n) sum_x ||x - phi(x)||_2,

    the mean Euclidean distance of the optimal one-to-one matching, solved exactly by POT's network
    simplex (`ot.emd2`, no entropic blur).

    >>> emd(np.zeros((2, 3)), np.array([[0., 0., 1.], [0., 0., 3.]]))
    2.0
    """
    import ot

    pred = _check_points(pred, "pred")
    gt = _check_points(gt, "gt")
    if len(pred) != len(gt):
        raise ValueError(f"emd: clouds must have equal size, got {len(pred)} and {len(gt)}; subsample the larger")
    M = ot.dist(pred, gt, metric="euclidean")
    w = np.full(len(pred), 1.0 / len(pred))
    return float(ot.emd2(w, w, M))
