"""Family `splat` (seed 004, DINOv3D at small scale): feed-forward 3D Gaussian splatting from N posed
views with a frozen-teacher feature field and a LoRA-adapted student.

Modules: `backbone` (teacher ViT, LoRA, camera tokens, shifted-window cross-view attention with
memory tokens), `heads` (decoder, depth/ray/Gaussian heads), `rays` (ray maps, poses from rays),
`losses` (the seed's Eq. 8 terms). The rasterizer is `reconbench.render`. The family surface (families/base.py
ROLES) is config, registry, data, dataset, models, losses, train, predict, evaluate and report.
"""
