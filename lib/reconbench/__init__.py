"""reconbench: a reproducible research pipeline for 3D reconstruction.

Pipeline: ingest -> poses -> dataset@family -> train@family -> evaluate@family -> report.
All logic lives here; `stages/` holds thin DVC entry points.
"""

__version__ = "0.1.0"
