"""The splat family's networks and geometry: `backbone` (teacher ViT, LoRA, camera tokens,
shifted-window cross-view attention with memory tokens), `heads` (decoder, depth / ray / Gaussian
heads), `model` (SplatNet), `rays` (ray maps, poses from rays), `per_scene` (the optimised baseline)."""
