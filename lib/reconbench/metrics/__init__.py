"""Metrics, one implementation each, with the formula in the docstring (docs/design.md, Metrics).

Submodules: `depth` (per-image depth errors), `points` (Chamfer, density-aware Chamfer, F-score,
DTU accuracy / completeness, EMD), `voxels` (IoU / F1 over thresholds), `poses` (rotation /
translation angles, relative-pose AUC, registration rate). A new metric goes into the module of its
data kind, so every family scores with the same implementation.
"""
