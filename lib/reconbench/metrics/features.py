"""Similarity of two feature sets of the same samples.

Linear CKA (centred kernel alignment; Kornblith et al., ICML 2019, Eq. for the linear kernel): with X [n, p] and
Y [n, q] the features of the same n samples, each column centred (X~ = X - 1 mean(X)),

    CKA(X, Y) = ||Y~^T X~||_F^2 / (||X~^T X~||_F ||Y~^T Y~||_F)   in [0, 1].

It is 1 for Y = c X Q (any orthogonal Q, any c != 0: invariant to rotations and isotropic scaling of either
set), not invariant to non-isotropic scaling, and near 0 for independent features when n >> p, q (the
estimate is biased upward for few samples: n = 20 samples of 50 independent features give about 0.7).

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> X = rng.normal(size=(500, 16))
>>> round(linear_cka(X, X), 6)
1.0
>>> Q, _ = np.linalg.qr(rng.normal(size=(16, 16)))
>>> round(linear_cka(X, 3.0 * X @ Q), 6)
1.0
>>> linear_cka(X, rng.normal(size=(500, 16))) < 0.05
True
"""

from __future__ import annotations

import numpy as np


def linear_cka(x, y) -> float:
    """Linear CKA of features x [n, p] and y [n, q] of the same n samples (formula in the module docstring).

    Raises ValueError for other shapes, fewer than 2 samples, or a constant feature set (CKA undefined).
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if x.ndim != 2 or y.ndim != 2 or len(x) != len(y):
        raise ValueError(f"linear_cka: expected [n, p] and [n, q] with the same n, got {x.shape} and {y.shape}")
    if len(x) < 2:
        raise ValueError(f"linear_cka: need >= 2 samples, got {len(x)}")
    x = x - x.mean(0)
    y = y - y.mean(0)
    # n < p: the n x n Gram form is cheaper and equal (||Y^T X||_F^2 = <X X^T, Y Y^T>)
    if len(x) < max(x.shape[1], y.shape[1]):
        kx, ky = x @ x.T, y @ y.T
        num, dx, dy = (kx * ky).sum(), np.linalg.norm(kx), np.linalg.norm(ky)
    else:
        num = np.linalg.norm(y.T @ x) ** 2
        dx, dy = np.linalg.norm(x.T @ x), np.linalg.norm(y.T @ y)
    if dx == 0 or dy == 0:
        raise ValueError("linear_cka: a feature set is constant over the samples; CKA is undefined")
    return float(num / (dx * dy))
