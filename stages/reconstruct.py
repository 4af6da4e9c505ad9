"""DVC stage `reconstruct@<source>`: the products of one ingested capture (reconbench.reconstruct.run)."""

import sys

from reconbench.families.runner import family_config
from reconbench.pipeline import stage
from reconbench.reconstruct import ReconstructConfig
from reconbench.reconstruct.run import MonoModels, reconstruct_source, summary_line
from reconbench.reconstruct.splat_views import SplatModels
from reconbench.reconstruct.trees import VolumetricModels

source = sys.argv[1]
with stage(f"reconstruct@{source}") as s:
    import torch

    torch.set_num_threads(1)
    cfg = s.section(ReconstructConfig, "reconstruct")
    mvs_cfg = family_config("mvs", s.params)
    d = s.root / "data"
    # the monocular fallback (a single image, photos SfM cannot pose) uses the mono_depth family's best run
    mono = MonoModels(family_config("mono_depth", s.params) if "mono_depth" in s.params["families"] else None,
                      d / "models" / "mono_depth")
    # a point-cloud tree gets the volumetric family's best sim-to-real completion
    fams = s.params["families"]
    vol = VolumetricModels(family_config("volumetric", s.params) if "volumetric" in fams else None,
                           d / "models" / "volumetric", s.root / "reports" / "metrics" / "volumetric.json")
    # a posed scene gets novel views from the splat family's best feed-forward run
    splat = SplatModels(family_config("splat", s.params) if "splat" in fams else None, d / "models" / "splat",
                        d / "datasets" / "splat" / "train.npz")
    manifest = reconstruct_source(source, cfg, mvs_cfg, d / "scenes", d / "poses", d / "models" / "mvs",
                                  d / "reconstructions" / source, mono=mono, vol=vol, splat=splat)
    print(summary_line(manifest), flush=True)
    s.tracker.log_metrics({f"{n}/fused_points_{k}": v for n, sc in manifest["scenes"].items()
                           for k, v in (sc.get("fused_points") or {}).items()})
