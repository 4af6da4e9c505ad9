"""The report's "Your captures" section: one line per reconstructed source (data/reconstructions/*/manifest.json)."""

from __future__ import annotations

import json
from pathlib import Path

from reconbench.reconstruct.run import MANIFEST, summary_line
from reconbench.report.tables import esc


def section(recon_root: Path) -> str | None:
    """Markdown: per source, what it produced (fused points, mesh, scale) and what is missing and why;
    None when nothing was reconstructed."""
    manifests = sorted(Path(recon_root).glob(f"*/{MANIFEST}"))
    if not manifests:
        return None
    lines = ["## Your captures", "",
             "Per capture source (`reconstruct@<source>`; files and units in data/reconstructions/<source>/"
             "manifest.json; `reconbench export SCENE --format colmap|nerfstudio|ply DIR`):", ""]
    for p in manifests:
        m = json.loads(p.read_text())
        lines.append(f"- {esc(summary_line(m))}")
    return "\n".join(lines) + "\n"
