"""Model-family registry, as data (the nerfstudio method-registry idea).

A family is a subpackage `reconbench.families.<name>`; its surface (`base.ROLES`, the role files every
family has) and everything the families share (`train_all`, run folders, fingerprints, `load_model`) are in
`families/base.py`. The DVC stages `dataset@<name>`, `train@<name>`, `evaluate@<name>` (dvc.yaml
`foreach`) call it through `stages/family.py` and `families/runner.py`.

FAMILIES is the one list of families: params `families` and dvc.yaml `vars.family_code` are checked
against it (tests/test_stage_deps.py).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType


@dataclass(frozen=True)
class FamilySpec:
    name: str
    summary: str
    config_class: str  # name of the typed config dataclass in `<family>/config.py`


FAMILIES: dict[str, FamilySpec] = {
    "volumetric": FamilySpec("volumetric",
                             "tree skeletons from one view: image-to-3D (M2D) and voxel completion (M3D)",
                             "VolumetricConfig"),
    "mvs": FamilySpec("mvs", "multi-view stereo: plane sweep, MVSNet, R-MVSNet, CasMVSNet, depth fusion", "MVSConfig"),
    "mono_depth": FamilySpec("mono_depth",
                             "monocular depth: multi-directional Grid LSTM (wavefront kernel) vs CNNs; digits and "
                             "15-digit addition sanity studies", "MonoDepthConfig"),
    "splat": FamilySpec("splat",
                        "feed-forward Gaussian splatting from posed views: frozen teacher, LoRA student", "SplatConfig"),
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
