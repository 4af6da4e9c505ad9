"""Sanity-study data of the mono-depth family: handwritten digits and 15-digit addition.

Digits: scikit-learn's bundled 8x8 handwritten digits (UCI "optdigits" test part, 1797 real
images, 0..16 grey levels, shipped inside the package: no download). It is not MNIST (28x28,
70k images), which cannot be fetched here. The seed shifts its 28x28 digits by 0-4 pixels; the
shift is scaled to the image size: round(4 * 8 / 28) = 1 pixel.

Addition (the seed's 3.2.6, after Kalchbrenner et al. 2015): two random 15-digit numbers in,
their 16-digit sum out. One sequence, least significant digit first (so each sum digit depends
on the digits and the carry already read):

    a_0 .. a_14  '+'  b_0 .. b_14  '='  _ x 16        (inputs, 48 tokens)
    ignored ..........................  s_0 .. s_15    (targets at the 16 output steps)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from reconbench.geometry import resize_nearest

# ----------------------------------------------------------------------------- digits


@dataclass
class DigitsSplit:
    x_train: np.ndarray   # (N, 1, 8, 8) float32 in [0, 1]
    y_train: np.ndarray   # (N,) int64
    x_test: np.ndarray
    y_test: np.ndarray


def load_digits_split(test_fraction: float = 0.2, seed: int = 0) -> DigitsSplit:
    """The bundled digits, split stratified by class with a fixed seed."""
    from sklearn.datasets import load_digits
    from sklearn.model_selection import train_test_split

    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"digits test_fraction must be in (0, 1), got {test_fraction}")
    d = load_digits()
    x = (d.images / 16.0).astype(np.float32)[:, None]
    y = d.target.astype(np.int64)
    xtr, xte, ytr, yte = train_test_split(x, y, test_size=test_fraction, random_state=seed, stratify=y)
    return DigitsSplit(xtr, ytr, xte, yte)


def paper_shift(size: int) -> int:
    """The seed's 0-4 px shift on 28 px digits, scaled to `size` px."""
    return int(round(4 * size / 28))


def shift_images(x: np.ndarray, rng: np.random.Generator, max_shift: int) -> np.ndarray:
    """Shift each image by integers (dy, dx) in [-max_shift, max_shift], zero fill.

    x (N, C, H, W) -> (N, C, H, W).
    """
    if max_shift == 0:
        return x.copy()
    N, C, H, W = x.shape
    s = max_shift
    padded = np.pad(x, ((0, 0), (0, 0), (s, s), (s, s)))
    dy, dx = rng.integers(-s, s + 1, size=(2, N))
    out = np.empty_like(x)
    for i in range(N):
        out[i] = padded[i, :, s - dy[i]: s - dy[i] + H, s - dx[i]: s - dx[i] + W]
    return out


def digits_batch(split: DigitsSplit, rng: np.random.Generator, batch_size: int, max_shift: int):
    """A random augmented training batch -> (images (B,1,8,8) float32 tensor, labels (B,) long)."""
    idx = rng.integers(0, len(split.y_train), batch_size)
    return (torch.from_numpy(shift_images(split.x_train[idx], rng, max_shift)), torch.from_numpy(split.y_train[idx]))


# ----------------------------------------------------------------------------- 15-digit addition

PLUS, EQUALS, BLANK = 10, 11, 12
VOCAB = 13
IGNORE = -100


def addition_sequences(a: np.ndarray, b: np.ndarray, digits: int = 15) -> tuple[np.ndarray, np.ndarray]:
    """Numbers -> (tokens (N, 3*digits+3), targets (N, 3*digits+3)); targets are IGNORE off the output steps.

    a, b (N,) int64 with at most `digits` digits each. Digits are least significant first.
    """
    a, b = np.asarray(a, dtype=object), np.asarray(b, dtype=object)
    N = len(a)
    T = 2 * digits + 2 + digits + 1
    tokens = np.full((N, T), BLANK, dtype=np.int64)
    targets = np.full((N, T), IGNORE, dtype=np.int64)
    for i in range(N):
        da, db = _digits(int(a[i]), digits), _digits(int(b[i]), digits)
        ds = _digits(int(a[i]) + int(b[i]), digits + 1)
        tokens[i, :digits] = da
        tokens[i, digits] = PLUS
        tokens[i, digits + 1: 2 * digits + 1] = db
        tokens[i, 2 * digits + 1] = EQUALS
        targets[i, 2 * digits + 2:] = ds
    return tokens, targets


def _digits(n: int, k: int) -> list[int]:
    """n -> its k decimal digits, least significant first."""
    if n < 0 or n >= 10**k:
        raise ValueError(f"{n} does not fit in {k} digits")
    return [(n // 10**j) % 10 for j in range(k)]


def random_numbers(rng: np.random.Generator, n: int, digits: int = 15) -> np.ndarray:
    """n uniform integers in [0, 10^digits) (as Python ints in an object array: 10^15 fits int64, sums too)."""
    return np.array([int("".join(map(str, rng.integers(0, 10, digits)))) for _ in range(n)], dtype=object)


@dataclass
class AdditionData:
    """The held-out sums (fixed by `seed`) and a training sampler that never draws one of them."""

    digits: int = 15
    n_test: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        rng = np.random.default_rng([self.seed, 15015])
        self.test_a, self.test_b = random_numbers(rng, self.n_test, self.digits), random_numbers(rng, self.n_test,
                                                                                                 self.digits)
        self._held = {(int(x), int(y)) for x, y in zip(self.test_a, self.test_b)}
        self.test_tokens, self.test_targets = addition_sequences(self.test_a, self.test_b, self.digits)

    def batch(self, rng: np.random.Generator, batch_size: int) -> tuple[torch.Tensor, torch.Tensor]:
        a, b = random_numbers(rng, batch_size, self.digits), random_numbers(rng, batch_size, self.digits)
        for i in range(batch_size):
            while (int(a[i]), int(b[i])) in self._held:  # (practically never: 10^30 pairs)
                a[i] = random_numbers(rng, 1, self.digits)[0]
        tok, tgt = addition_sequences(a, b, self.digits)
        return torch.from_numpy(tok), torch.from_numpy(tgt)


def digit_accuracy(logits: torch.Tensor, targets: torch.Tensor) -> float:
    """Share of output digits predicted right; logits (N, T, V), targets (N, T) with IGNORE elsewhere."""
    mask = targets != IGNORE
    if not mask.any():
        raise ValueError("digit_accuracy: no output steps in the targets")
    return float((logits.argmax(-1)[mask] == targets[mask]).float().mean())


# ----------------------------------------------------------------------------- depth samples

SPLITS = ("train", "val", "test", "tabletop", "real")


FEATURES = "train_features_vgg16.npz"   # dataset@mono_depth's frozen-VGG16 maps of the train split (data.pretrained_features)

@dataclass
class DepthArrays:
    """One split of depth samples: rgb (N, H, W, 3) uint8, depth (N, H, W) float32 metres (NaN unknown),
    scene (N,) and view (N,) naming each frame."""

    rgb: np.ndarray
    depth: np.ndarray
    scene: np.ndarray
    view: np.ndarray

    def __len__(self) -> int:
        return len(self.depth)

    def names(self) -> list[str]:
        return [f"{s}/{int(v):04d}" for s, v in zip(self.scene, self.view)]


def clean_depth(depth: np.ndarray, max_depth: float) -> np.ndarray:
    """NaN for every unknown pixel: non-finite, <= 0 or > max_depth. (H, W) -> (H, W) float32."""
    d = np.asarray(depth, dtype=np.float32).copy()
    with np.errstate(invalid="ignore"):
        d[~np.isfinite(d) | (d <= 0) | (d > max_depth)] = np.nan
    return d


def resize_sample(rgb: np.ndarray, depth: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """A frame at (height, width): rgb by area averaging, depth by the nearest source pixel (no mixing
    across depth edges, NaN stays NaN). The frame is centre-cropped to the target aspect first.

    rgb (h, w, 3) uint8, depth (h, w) -> ((height, width, 3) uint8, (height, width) float32).
    """
    from PIL import Image

    h, w = depth.shape
    if rgb.shape[:2] != (h, w):
        raise ValueError(f"rgb {rgb.shape[:2]} and depth {depth.shape} sizes differ")
    target = width / height
    if w / h > target + 1e-9:      # too wide: crop the sides
        cw = int(round(h * target))
        x0, y0, cw, ch = (w - cw) // 2, 0, cw, h
    else:
        ch = int(round(w / target))
        x0, y0, cw, ch = 0, (h - ch) // 2, w, ch
    rgb, depth = rgb[y0:y0 + ch, x0:x0 + cw], depth[y0:y0 + ch, x0:x0 + cw]
    out_rgb = np.asarray(Image.fromarray(np.ascontiguousarray(rgb), "RGB").resize((width, height), Image.BOX))
    return out_rgb, resize_nearest(depth, width, height).astype(np.float32)


def save_split(folder, split: str, arrays: DepthArrays) -> None:
    """`<folder>/<split>.npz` (rgb, depth, scene, view)."""
    from pathlib import Path

    from reconbench.atomic import atomic_path

    with atomic_path(Path(folder) / f"{split}.npz") as tmp:
        np.savez(tmp, rgb=arrays.rgb, depth=arrays.depth, scene=arrays.scene.astype(str), view=arrays.view)


def load_split(folder, split: str) -> DepthArrays:
    """A split written by dataset@mono_depth; a clear error when the stage has not run."""
    from pathlib import Path

    p = Path(folder) / f"{split}.npz"
    if not p.is_file():
        raise FileNotFoundError(f"{p}: missing; run `dvc repro dataset@mono_depth` first")
    with np.load(p) as z:
        return DepthArrays(z["rgb"], z["depth"], z["scene"], z["view"])


def rgb_tensor(rgb: np.ndarray, device: Any = "cpu") -> torch.Tensor:
    """(N, H, W, 3) uint8 -> (N, 3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(rgb)).to(device).permute(0, 3, 1, 2).float() / 255.0
