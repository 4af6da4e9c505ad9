"""Volumetric family (seed 003): tree skeletons from one view.

- config.py   VolumetricConfig (trees, render, data, models, eval)
- data.py     load_split / grid_meta: the loader the models and the evaluation share
- dataset.py  build(cfg, ctx): D2D / D3D samples from the synthetic tree scenes
- registry.py, models.py, losses.py, train.py: options and registry, M2D / M3D networks, losses, training hooks
- predict.py  predict(model, split): the models' outputs for a split (the family's base.Predict)
- evaluate.py evaluate_all(cfg, ctx): the seed's three studies, baselines, sim-to-real
- report.py   section(metrics, ctx, fig_dir): the report's Markdown section
"""
