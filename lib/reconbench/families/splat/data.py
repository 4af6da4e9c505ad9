"""Reading the splat dataset (written by dataset.py) and drawing episodes; shared by train and evaluate.

Split files and fields: see dataset.py. An episode is (context views, target views) of one scene.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SPLITS = ("train", "val", "test", "real")
FIELDS = ("images", "depth", "cls", "inst", "viewmats", "Ks", "scene", "view")
UNLABELLED = 255


@dataclass
class Views:
    """The stored views of one split (fields as in the module docstring) and its scene names."""

    images: np.ndarray
    depth: np.ndarray
    cls: np.ndarray
    inst: np.ndarray
    viewmats: np.ndarray
    Ks: np.ndarray
    scene: np.ndarray
    view: np.ndarray
    names: list[str]

    def scene_views(self, s: int) -> np.ndarray:
        """Row indices of scene s, in view order."""
        return np.nonzero(self.scene == s)[0]


def load_views(dataset: Path, split: str) -> Views:
    """One split's arrays; a clear error when the dataset stage has not run."""
    manifest_path = Path(dataset) / "manifest.json"
    path = Path(dataset) / f"{split}.npz"
    if not manifest_path.is_file() or not path.is_file():
        raise FileNotFoundError(f"{path}: splat dataset missing; run `dvc repro dataset@splat`")
    names = json.loads(manifest_path.read_text())["splits"][split]["scenes"]
    with np.load(path) as z:
        if z["images"].ndim != 4:  # an empty split
            S = json.loads(manifest_path.read_text())["image_size"]
            return Views(np.zeros((0, S, S, 3), np.uint8), np.zeros((0, S, S), np.float32), np.zeros((0, S, S), np.uint8),
                         np.zeros((0, S, S), np.uint8), np.zeros((0, 4, 4), np.float32), np.zeros((0, 3, 3), np.float32),
                         np.zeros(0, np.int32), np.zeros(0, np.int32), [])
        return Views(**{k: z[k] for k in FIELDS}, names=names)


def optical_axes(viewmats: np.ndarray) -> np.ndarray:
    """World-frame viewing directions [N, 3] (third row of R)."""
    return viewmats[:, 2, :3]


def episode_views(viewmats: np.ndarray, n_context: int, n_targets: int, anchor: int) -> tuple[np.ndarray, np.ndarray] | None:
    """Context = the n_context views whose optical axes are closest to view `anchor`'s (it included);
    targets = the next n_targets closest (so targets lie among the context views, as in the seed's
    interpolation protocol). None when the scene has fewer than n_context + n_targets views."""
    n = len(viewmats)
    if n < n_context + n_targets:
        return None
    ax = optical_axes(viewmats)
    centres = -np.einsum("nji,nj->ni", viewmats[:, :3, :3], viewmats[:, :3, 3])
    cos = ax @ ax[anchor]
    dist = np.linalg.norm(centres - centres[anchor], axis=1)
    order = np.lexsort((dist, -np.round(cos, 6)))
    order = np.r_[anchor, order[order != anchor]]
    return order[:n_context], order[n_context:n_context + n_targets]
