"""Metrics, one implementation each, with the formula in the docstring (DESIGN.md, Metrics).

Submodules: `poses` (rotation / translation angles, relative-pose AUC, registration rate).
Other engineers add their families' metrics as sibling modules.
"""
