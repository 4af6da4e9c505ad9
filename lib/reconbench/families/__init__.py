"""Model-family registry, as data (the nerfstudio method-registry idea).

A family is a subpackage `reconbench.families.<name>`; its surface and everything the families share
(`train_all`, run folders, fingerprints, `load_model`) are in `families/base.py`. The DVC stages
`dataset@<name>`, `train@<name>`, `evaluate@<name>` (dvc.yaml `foreach`) call it through
`stages/family.py` and `families/runner.py`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType


@dataclass(frozen=True)
class FamilySpec:
    name: str
    seed_doc: str
    summary: str
    config_class: str  # name of the typed config dataclass in `<family>/config.py`
    predict: str       # "module:function" of its `base.Predict`: model, inputs -> outputs


FAMILIES: dict[str, FamilySpec] = {
    "volumetric": FamilySpec("volumetric", "003_9b213a27a4d979c9.txt",
                             "tree skeletons from one view: image-to-3D (M2D) and voxel completion (M3D)",
                             "VolumetricConfig", "reconbench.families.volumetric.train:predict"),
    "mvs": FamilySpec("mvs", "002_8023ac341bbcd73c.txt",
                      "multi-view stereo: plane sweep, MVSNet, R-MVSNet, CasMVSNet, depth fusion", "MVSConfig",
                      "reconbench.families.mvs.models:predict"),
    "mono_depth": FamilySpec("mono_depth", "001_52fa96dc27ad280f.txt",
                             "monocular depth: multi-directional Grid LSTM (wavefront kernel) vs CNNs; digits and "
                             "15-digit addition sanity studies", "MonoDepthConfig",
                             "reconbench.families.mono_depth.train:predict"),
    "splat": FamilySpec("splat", "004_b3901d6d40b1eb8e.txt",
                        "feed-forward Gaussian splatting from posed views: frozen teacher, LoRA student", "SplatConfig",
                        "reconbench.families.splat.evaluate:predict"),
}


@dataclass
class StageContext:
    """Paths a family stage reads and writes (all relative to the repo root by default)."""

    root: Path
    family: str
    seed: int = 0
    poses_source: str = "gt"

    @property
    def scenes(self) -> Path:
        return self.root / "data" / "scenes"

    @property
    def poses(self) -> Path:
        return self.root / "data" / "poses"

    @property
    def dataset(self) -> Path:
        return self.root / "data" / "datasets" / self.family

    @property
    def models(self) -> Path:
        return self.root / "data" / "models" / self.family

    @property
    def eval(self) -> Path:
        return self.root / "data" / "eval" / self.family

    @property
    def metrics_file(self) -> Path:
        return self.root / "reports" / "metrics" / f"{self.family}.json"

    @property
    def shared_data(self) -> Path:
        return self.root.parent / "shared" / "data"


def family_module(name: str, part: str) -> ModuleType:
    """Import `reconbench.families.<name>.<part>`, with a clear error for an unknown family."""
    if name not in FAMILIES:
        raise ValueError(f"unknown family {name!r}; registered families: {sorted(FAMILIES)}")
    return importlib.import_module(f"reconbench.families.{name}.{part}")
