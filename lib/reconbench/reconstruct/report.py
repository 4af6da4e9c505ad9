"""The report's "Your captures" section: one line per reconstructed source (data/reconstructions/*/manifest.json)."""

from __future__ import annotations

import json
from pathlib import Path

from reconbench.reconstruct.run import MANIFEST, summary_line
from reconbench.report.tables import esc


def section(recon_root: Path, fig_dir: Path | None = None) -> str | None:
    """Markdown: per source, what it produced (fused points, mesh, scale) and what is missing and why;
    None when nothing was reconstructed. With `fig_dir` (reports/figures/scenes), each scene with points or a
    mesh also gets an interactive offline 3D page there (reconstruct.view), linked from its line."""
    manifests = sorted(Path(recon_root).glob(f"*/{MANIFEST}"))
    if not manifests:
        return None
    lines = ["## Your captures", "",
             "Per capture source (`reconstruct@<source>`; files and units in data/reconstructions/<source>/"
             "manifest.json; `reconbench export SCENE --format colmap|nerfstudio|ply DIR`):", ""]
    for p in manifests:
        m = json.loads(p.read_text())
        links = []
        if fig_dir is not None:
            from reconbench.reconstruct.view import scene_page

            for name, sc in m.get("scenes", {}).items():
                try:
                    if scene_page(p.parent / sc.get("folder", ""), Path(fig_dir) / f"{name}.html", name):
                        links.append(f"[3D view of {esc(name)}](figures/{Path(fig_dir).name}/{esc(name)}.html)")
                except Exception as e:   # a page that cannot be drawn must not stop the report
                    links.append(f"(no 3D view of {esc(name)}: {esc(type(e).__name__)})")
        lines.append(f"- {esc(summary_line(m))}" + (" — " + ", ".join(links) if links else ""))
    return "\n".join(lines) + "\n"
