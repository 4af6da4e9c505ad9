"""Per-capture reconstruction products (`reconstruct@<source>` stages) and standard exports.

See docs/families/reconstruct.md. `run.reconstruct_source` writes data/reconstructions/<source>/;
`export.export_scene` turns it into COLMAP / nerfstudio / PLY files
or the scene's Gaussians (3DGS PLY, written by `gaussians`).
"""

from reconbench.reconstruct.config import ReconstructConfig

__all__ = ["ReconstructConfig"]
