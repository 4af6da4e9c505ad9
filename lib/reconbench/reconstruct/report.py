"""The report's "Your captures" section: one line per reconstructed source (data/reconstructions/*/manifest.json)."""

from __future__ import annotations

import json
from pathlib import Path

from reconbench.reconstruct.run import MANIFEST, summary_line
from reconbench.tables import esc


def section(recon_root: Path, fig_dir: Path | None = None) -> str | None:
    """Markdown: per source, what it produced (fused points, mesh, scale) and what is missing and why;
    None when nothing was reconstructed. With `fig_dir` (reports/figures/scenes), each scene with points or a
    mesh also gets an interactive offline 3D page there (reconstruct.view), linked from its line, and each scene
    with novel views gets its MP4 copied there (linked) and a strip of three of its frames (shown under the line)."""
    manifests = sorted(Path(recon_root).glob(f"*/{MANIFEST}"))
    if not manifests:
        return None
    lines = ["## Your captures", "",
             "Per capture source (`reconstruct@<source>`; files and units in data/reconstructions/<source>/"
             "manifest.json; `reconbench export SCENE --format colmap|nerfstudio|ply|splat DIR`):", ""]
    for p in manifests:
        m = json.loads(p.read_text())
        links, shows = [], []
        if fig_dir is not None:
            from reconbench.reconstruct.view import scene_page

            for name, sc in m.get("scenes", {}).items():
                try:
                    if scene_page(p.parent / sc.get("folder", ""), Path(fig_dir) / f"{name}.html", name):
                        links.append(f"[3D view of {esc(name)}](figures/{Path(fig_dir).name}/{esc(name)}.html)")
                except Exception as e:   # a page that cannot be drawn must not stop the report
                    links.append(f"(no 3D view of {esc(name)}: {esc(type(e).__name__)})")
                try:
                    if novel_views(p.parent / sc.get("folder", ""), Path(fig_dir), name):
                        rel = f"figures/{Path(fig_dir).name}/{esc(name)}_novel_views"
                        links.append(f"[novel views of {esc(name)} (MP4)]({rel}.mp4)")
                        shows.append(f"  ![novel views of {esc(name)}]({rel}.png)")
                except Exception as e:
                    links.append(f"(no novel views of {esc(name)}: {esc(type(e).__name__)})")
        lines.append(f"- {esc(summary_line(m))}" + (" — " + ", ".join(links) if links else ""))
        lines += shows
    return "\n".join(lines) + "\n"


def novel_views(rec_dir: Path, fig_dir: Path, name: str, n_show: int = 3) -> bool:
    """Copy `rec_dir`/novel_views.mp4 to `fig_dir`/<name>_novel_views.mp4 and write <name>_novel_views.png,
    `n_show` frames spread along the path side by side; False (nothing written) without novel views."""
    import shutil

    import numpy as np
    from PIL import Image

    mp4, frames = Path(rec_dir) / "novel_views.mp4", sorted((Path(rec_dir) / "novel_views").glob("*.png"))
    if not mp4.is_file() or not frames:
        return False
    fig_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy2(mp4, fig_dir / f"{name}_novel_views.mp4")
    pick = sorted({round(i) for i in np.linspace(0, len(frames) - 1, min(n_show, len(frames)))})
    ims = [np.asarray(Image.open(frames[i]).convert("RGB")) for i in pick]
    h = min(im.shape[0] for im in ims)
    Image.fromarray(np.concatenate([im[:h] for im in ims], 1)).save(fig_dir / f"{name}_novel_views.png")
    return True
